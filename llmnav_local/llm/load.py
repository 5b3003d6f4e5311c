"""Load the model of a models.toml entry through llama.cpp (the one way in from the layers above)."""
from __future__ import annotations

from llmnav_local.llm.config import ModelSpec


def load_model(spec: ModelSpec, *, verbose: bool = False, n_ctx: int | None = None):
    """Load the GGUF of a spec (a clear ModelError for any missing or broken file)."""
    from llmnav_local.llm.llama import LlamaModel

    path = spec.require_path()
    return LlamaModel.load(path, n_ctx=n_ctx or spec.n_ctx, n_threads=spec.n_threads or None,
                           use_mmap=spec.use_mmap, chat_format=spec.chat_format or None, verbose=verbose)
