"""Chat prompts: the GGUF's Jinja chat template, ChatML when it has none, or a chat format
registered by name in llama-cpp-python ("llama-2", ...)."""
from __future__ import annotations

import functools

from llmnav_local.errors import ModelError
from llmnav_local.llm.llama.logs import llama_chat_format, need_llama_cpp

# ChatML, as Hugging Face writes it; used when a GGUF carries no chat template.
CHATML_TEMPLATE = (
    "{% for message in messages %}"
    "{{ '<|im_start|>' + message['role'] + '\n' + message['content'] + '<|im_end|>' + '\n' }}"
    "{% endfor %}"
    "{% if add_generation_prompt %}{{ '<|im_start|>assistant\n' }}{% endif %}"
)


def named_chat_formatter(name: str):
    """llama-cpp-python's registered formatter function for a chat_format name."""
    need_llama_cpp()
    handlers = llama_chat_format.LlamaChatCompletionHandlerRegistry()._chat_handlers
    handler = handlers.get(name)
    code = getattr(handler, "__code__", None)
    if handler is None or code is None or "chat_formatter" not in code.co_freevars:
        known = {n for n, h in handlers.items() if "chat_formatter" in getattr(getattr(h, "__code__", None), "co_freevars", ())}
        raise ModelError(f"unknown chat format {name!r}; known: {', '.join(sorted(known | {'chatml'}))}")
    return handler.__closure__[code.co_freevars.index("chat_formatter")].cell_contents


def chat_template(chat_format: str | None, metadata: dict) -> str | None:
    """The Jinja template for `chat_format` (None: the GGUF's own, else ChatML); None for a named format."""
    if chat_format == "chatml":
        return CHATML_TEMPLATE
    if chat_format is None:
        return metadata.get("tokenizer.chat_template") or CHATML_TEMPLATE
    return None  # a named llama-cpp-python format


@functools.lru_cache(maxsize=32)
def _jinja_formatter(template: str, bos_token: str, eos_token: str, add_generation_prompt: bool):
    return llama_chat_format.Jinja2ChatFormatter(
        template=template,
        eos_token=eos_token,
        bos_token=bos_token,
        add_generation_prompt=add_generation_prompt,
    )


def render_chat(
    messages: list[dict],
    add_generation_prompt: bool,
    *,
    chat_format: str | None,
    template: str | None,
    bos_token: str,
    eos_token: str,
) -> str:
    """Render messages with `template`, or with the named `chat_format` when `template` is None.

    A named format always ends with the assistant prompt.
    """
    if template is None:
        if not add_generation_prompt:
            raise ValueError(f"chat format {chat_format!r} always ends with the assistant prompt")
        return named_chat_formatter(chat_format)(messages=messages).prompt
    formatter = _jinja_formatter(template, bos_token, eos_token, add_generation_prompt)
    return formatter(messages=messages).prompt
