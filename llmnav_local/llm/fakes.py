"""Models without weights: a queued fake (for loop tests) and a transcript replayer (offline runs).

Both implement the `llm.base.Model` protocol, so the agent loop cannot tell them from llama.cpp.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import ClassVar

from llmnav_local.llm.base import Completion


@dataclass
class QueuedModel:
    """Returns queued outputs in order (`enqueue`), recording every prompt and grammar it saw."""

    outputs: deque = field(default_factory=deque)
    name: str = "queued"
    supports_scoring: ClassVar[bool] = False  # it cannot rank options; a subclass may
    n_ctx: int = 8192
    prompts: list[str] = field(default_factory=list)
    grammars: list[str | None] = field(default_factory=list)

    def enqueue(self, *texts: str) -> "QueuedModel":
        self.outputs.extend(texts)
        return self

    def format_chat(self, messages: list[dict], add_generation_prompt: bool = True) -> str:
        text = "".join(f"<|{m['role']}|>\n{m['content']}\n" for m in messages)
        return text + ("<|assistant|>\n" if add_generation_prompt else "")

    def count_tokens(self, text: str) -> int:
        return len(text) // 4 + 1  # about 4 characters a token

    def complete(self, prompt: str, grammar: str | None = None, *, max_tokens: int = 256,
                 temperature: float = 0.0, seed: int | None = None, on_text=None) -> Completion:
        if not self.outputs:
            raise AssertionError("QueuedModel: no output left in the queue")
        cached = 0
        if self.prompts:
            prev = self.prompts[-1]
            while cached < min(len(prev), len(prompt)) and prev[cached] == prompt[cached]:
                cached += 1
        self.prompts.append(prompt)
        self.grammars.append(grammar)
        text = self.outputs.popleft()
        if on_text:
            on_text(text)
        return Completion(text=text, prompt_tokens=self.count_tokens(prompt), completion_tokens=self.count_tokens(text),
                          cached_tokens=cached // 4)


class ReplayModel(QueuedModel):
    """Replays the raw outputs of a saved transcript, so a run can be re-executed offline."""

    @classmethod
    def of_outputs(cls, outputs: list[str], name: str = "replay") -> "ReplayModel":
        return cls(name=name).enqueue(*outputs)
