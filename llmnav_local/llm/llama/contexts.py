"""llama.cpp contexts on one set of weights: the multi-sequence context option scoring needs, and
a second context for short prompts beside the conversation (`side_llama`).

Memory (measured with `bench memory`): a context is its KV cells (n_ctx x layers x KV width), a
compute buffer that grows with n_ctx and n_ubatch, and an output buffer of one row of n_vocab
floats for every position whose logits a decode keeps (it never shrinks; 152k floats a row on
Qwen2.5, so option scoring keeps at most MAX_LOGIT_ROWS). A second `Llama` loaded from the same
file would also map and repack the weights again (about twice the file on Qwen2.5-1.5B); a
second context on the first one's `llama_model` shares them.
"""
from __future__ import annotations

import contextlib
import ctypes

import numpy as np

from llmnav_local.llm.llama.logs import llama_cpp, llama_internals

MIN_PARALLEL_CTX = 512  # below this, one sequence (scored one option at a time)


def keep_first(llama, n: int) -> None:
    """Keep the first `n` tokens of the context (every sequence's later cells dropped)."""
    llama_cpp.llama_memory_seq_rm(llama._ctx.memory, -1, n, -1)
    llama.n_tokens = n
    llama._requires_eval = True


def empty_context(llama) -> None:
    llama._ctx.kv_cache_clear()
    llama.n_tokens = 0
    llama._requires_eval = True


def parallel_context(llama, n_seq: int) -> int:
    """Give `llama` a context of `n_seq` sequences over one unified KV cache (the same cells and
    memory as one sequence; llama-cpp-python creates a one-sequence context for generation).
    Sequences 1.. share the prompt's cells, so options are scored side by side. Returns n_seq."""
    n_seq = max(1, min(n_seq, int(llama_cpp.llama_max_parallel_sequences())))
    if n_seq == 1 or llama.n_ctx() < MIN_PARALLEL_CTX:  # llama.cpp asserts on tiny multi-sequence contexts
        return 1
    params = llama.context_params
    params.n_seq_max = n_seq
    params.kv_unified = True
    ctx = llama_internals.LlamaContext(model=llama._model, params=params, verbose=llama.verbose)
    old, llama._ctx = llama._ctx, llama._stack.enter_context(contextlib.closing(ctx))
    old.close()
    return n_seq


def side_llama(llama, n_ctx: int, n_seq: int):
    """A `Llama` that shares `llama`'s weights (its `llama_model`) but has a context of its own:
    `n_ctx` tokens, `n_seq` sequences over a unified KV cache (as `parallel_context` gives), the
    same threads and batch size; what it evaluates leaves `llama`'s KV state alone. The same
    numbers as a `Llama` loaded from the same file with these settings. Closing it frees only its
    own context and batch; close it before `llama`."""
    # the weights, vocabulary, tokenizer and metadata shared; not copy.copy: Llama's __setstate__
    # loads the model again from its file (a second copy of the weights)
    side = object.__new__(type(llama))
    side.__dict__.update(llama.__dict__)
    side._stack = contextlib.ExitStack()
    side._weights_of = llama  # the first Llama frees the weights: it must outlive this one
    params = llama_cpp.llama_context_params()
    ctypes.pointer(params)[0] = llama.context_params  # a copy: the first context's own is not changed
    params.n_ctx = n_ctx
    params.n_batch = params.n_ubatch = min(n_ctx, llama.n_batch)
    n_seq = max(1, min(n_seq, int(llama_cpp.llama_max_parallel_sequences())))
    params.n_seq_max, params.kv_unified = (n_seq, True) if n_seq > 1 and n_ctx >= MIN_PARALLEL_CTX else (1, False)
    side.context_params, side.n_batch = params, int(params.n_batch)
    side._ctx = side._stack.enter_context(contextlib.closing(
        llama_internals.LlamaContext(model=llama._model, params=params, verbose=llama.verbose)))
    side._batch = side._stack.enter_context(contextlib.closing(
        llama_internals.LlamaBatch(n_tokens=side.n_batch, embd=0, n_seq_max=n_ctx, verbose=llama.verbose)))
    side._n_ctx = side._ctx.n_ctx()
    side._candidates = llama_internals.LlamaTokenDataArray(n_vocab=side._n_vocab)
    side.input_ids = np.ndarray((n_ctx,), dtype=np.intc)
    side.scores = np.ndarray((side.n_batch, side._n_vocab), dtype=np.single)  # untouched: logits_all is off
    side.n_tokens, side._requires_eval = 0, True
    return side
