"""Load the model of a models.toml entry through llama.cpp (the one way in from the layers above)."""
from __future__ import annotations

from pathlib import Path

from llmnav_local.errors import ModelError
from llmnav_local.llm.config import MIN_N_CTX, ModelSpec


def load_model(spec: ModelSpec, *, verbose: bool = False, n_ctx: int | None = None,
               cache_dir: Path | str | None = None, cache: bool = True):
    """Load the GGUF of a spec (a clear ModelError for any missing or broken file).

    `cache`: keep the KV state of the system prompt on disk (`cache_dir`, else $LLMNAV_LOCAL_KV_DIR,
    else ~/.cache/llmnav-local/kv) so later processes start warm.
    """
    from llmnav_local.llm.llama import LlamaModel
    from llmnav_local.llm.llama.kvcache import PromptCache

    path = spec.require_path()
    want = spec.n_ctx if n_ctx is None else n_ctx
    if not MIN_N_CTX <= want:  # llama.cpp aborts the process (not an exception) on a smaller one
        raise ModelError(f"model '{spec.name}': n_ctx must be at least {MIN_N_CTX} tokens, got {want}")
    return LlamaModel.load(path, n_ctx=spec.n_ctx if n_ctx is None else n_ctx, n_threads=spec.n_threads or None,
                           use_mmap=spec.use_mmap, chat_format=spec.chat_format or None, verbose=verbose,
                           cache=PromptCache(cache_dir, verbose=verbose) if cache else None)
