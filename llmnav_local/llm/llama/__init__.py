"""The llama.cpp adapter (llama-cpp-python 0.3.36): the only package that imports llama_cpp.

Everything else sees the `Model` protocol and `Completion` of `llmnav_local.llm.base`, so
tests can use a queued fake model. One job a module, each with the llama-cpp-python traps it
guards against in its docstring:

- `logs`: the llama_cpp import guard, llama.cpp's log lines and stderr;
- `vocab`: `Vocab`, `GrammarCursor`, `check_grammar`, `grammar_allows` (vocab-only GGUFs work);
- `chat`: chat templates; `decode`: greedy decoding that skips forced text;
- `scoring`: option log-likelihoods; `model`: `LlamaModel`, loading and generation;
- `contexts`: the scoring context and a second context on the same weights; `aside`: that
  second context for short prompts beside the conversation;
- `prefix`: the shared prompt prefix kept, loaded or evaluated, and content-free scores kept;
- `kvcache`: `PromptCache`, the system prompt's KV state on disk (llama.cpp's state files);
  `kvfiles`: its files (the model's identity, entries, file-system helpers).
"""
from llmnav_local.llm.llama.model import LlamaModel
from llmnav_local.llm.llama.vocab import GrammarCursor, Vocab, check_grammar, grammar_allows

__all__ = ["GrammarCursor", "LlamaModel", "Vocab", "check_grammar", "grammar_allows"]
