"""`LlamaModel`: a GGUF model through llama-cpp-python, implementing `ScoringModel`.

Traps in llama-cpp-python 0.3.36 guarded against here (the grammar traps: see `vocab`):

- `seed=0` passed to `Llama` becomes `LLAMA_DEFAULT_SEED` (random); we always call
  `set_seed` with an explicit value before generating.
- Logits depend on how the prompt was split into batches (up to ~0.5 logit on SmolLM2), so a
  reused KV prefix can change a sampled (or near-tie greedy) continuation; same seed and same
  cache history give the same text.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Sequence

from llmnav_local.errors import ModelError
from llmnav_local.llm.config import THREADS_ENV, threads_from_env  # noqa: F401 - THREADS_ENV: tests patch it here
from llmnav_local.llm.base import Completion
from llmnav_local.llm.gguf import check_gguf
from llmnav_local.llm.llama.chat import chat_template, named_chat_formatter, render_chat
from llmnav_local.llm.llama.decode import MIN_P, TOP_K, TOP_P, ForcedTextDecoder, TextStream  # llama.cpp's sampling defaults
from llmnav_local.llm.llama.kvcache import PromptCache, empty_context, model_identity
from llmnav_local.llm.llama.logs import (LOG_TAIL, Llama, LlamaGrammar, llama_cpp, llama_internals, log_errors,
                                         need_llama_cpp,
                                         set_verbose)
from llmnav_local.llm.llama.scoring import OptionScoring
from llmnav_local.llm.llama.vocab import Vocab, check_grammar

GRAMMAR_CACHE = 64  # compiled grammars kept per model
SCORE_MEMO = 64  # calibration scores kept per model (score_options_cached)
MIN_PRIME_TOKENS = 32  # shorter prefixes are not worth a cache file
ASIDE_CTX = 1024  # the context of `aside()`: short prompts outside the agent's conversation
PARALLEL_SEQUENCES = 64  # the context's sequences: the prompt + 63 options scored in one decode
MIN_PARALLEL_CTX = 512  # below this, one sequence (scored one option at a time)


class LlamaModel(OptionScoring):
    """A GGUF model through llama-cpp-python: a `Model` that also scores options (`ScoringModel`)."""

    supports_scoring = True

    def __init__(self, llama, path: Path, *, chat_format: str | None, seed: int, verbose: bool):
        self._llama = llama
        self.path = path
        self.name = path.stem
        self.n_ctx = llama.n_ctx()
        self.seed = seed
        self.verbose = verbose
        self.vocab = Vocab(llama._model, path)
        self._add_bos = bool(llama_cpp.llama_vocab_get_add_bos(self.vocab.ptr))
        bos, eos = llama.token_bos(), llama.token_eos()
        self._bos_text = self.vocab.text_of(bos) if bos >= 0 else ""
        self._eos_text = self.vocab.text_of(eos) if eos >= 0 else ""
        self.chat_format = chat_format
        self.chat_template = chat_template(chat_format, llama.metadata)
        self._grammars: OrderedDict[str, LlamaGrammar] = OrderedDict()
        # with a grammar: our decoder that skips forced text, greedy or sampled (False: llama.cpp's
        # grammar sampler on every token; kept as the reference for tests and benchmarks)
        self.skip_forced = True
        self.decoder = ForcedTextDecoder(self.vocab, llama)
        self.prompt_cache: PromptCache | None = None  # set by `load(cache=...)`; None: prime() only evaluates
        self._identity: dict | None = None

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        *,
        n_ctx: int = 4096,
        n_threads: int | None = None,
        use_mmap: bool = True,
        chat_format: str | None = None,
        seed: int = 0,
        verbose: bool = False,
        cache: PromptCache | None = None,
    ) -> LlamaModel:
        """Load a GGUF model; every failure is a ModelError naming the file. `cache`: where
        `prime` keeps prefix states across processes (None: no disk cache)."""
        need_llama_cpp()
        path = check_gguf(path)
        set_verbose(verbose)
        if chat_format not in (None, "chatml"):
            named_chat_formatter(chat_format)  # fail before loading anything
        threads = n_threads if n_threads else auto_threads()
        LOG_TAIL.clear()
        try:
            llama = Llama(
                model_path=str(path),
                n_ctx=n_ctx,
                n_threads=threads,
                n_threads_batch=threads,
                use_mmap=use_mmap,
                seed=seed,
                verbose=verbose,
            )
            parallel = _parallel_context(llama, PARALLEL_SEQUENCES)
        except (ValueError, RuntimeError, OSError, AssertionError) as err:
            raise ModelError(f"cannot load model {path}: {err}{log_errors()}") from err
        model = cls(llama, path, chat_format=chat_format, seed=seed, verbose=verbose)
        model.parallel = parallel
        model.prompt_cache = cache
        return model

    def aside(self) -> LlamaModel:
        """A second context on the same weights (the GGUF mapped again: its pages are shared) for a
        short prompt outside the agent's conversation, so that scoring it does not evict the
        conversation's KV state. Loaded on first use, or by `aside_soon`'s thread (then this waits
        for it); small (ASIDE_CTX), no disk cache."""
        side = self.__dict__.get("_aside")
        if side is None:
            side = self._aside = self._pending_aside() or self._load_aside()
        return side

    def aside_soon(self) -> None:
        """Start loading the aside context in a background thread (llama.cpp loads outside the GIL),
        so that it is ready when the meaning step asks its question: about 2.5 s of the 1.5B model's
        first meaning decision in a process overlap the model's own work before it. What is loaded
        and computed is the same as on first use. A no-op once loaded or loading."""
        if self.__dict__.get("_aside") is not None or self.__dict__.get("_aside_thread") is not None:
            return
        box: dict = {}

        def load() -> None:
            try:
                box["side"] = self._load_aside()
            except BaseException as exc:  # handed to aside(), which raises it where it is needed
                box["error"] = exc

        thread = threading.Thread(target=load, name="llmnav-aside-load", daemon=True)
        self._aside_thread = (thread, box)
        thread.start()

    def _pending_aside(self) -> LlamaModel | None:
        """The context `aside_soon` is loading, once loaded (its error raised here); None: none started."""
        pending = self.__dict__.pop("_aside_thread", None)
        if pending is None:
            return None
        thread, box = pending
        thread.join()
        if "error" in box:
            raise box["error"]
        return box["side"]

    def _load_aside(self) -> LlamaModel:
        params = self._llama.context_params
        side = LlamaModel.load(self.path, n_ctx=ASIDE_CTX, n_threads=params.n_threads,
                               chat_format=self.chat_format, seed=self.seed, verbose=self.verbose)
        side._cost = self.cost  # what it scores counts in this model's decision cost (--profile)
        return side

    def close(self) -> None:
        side = self.__dict__.pop("_aside", None)
        with contextlib.suppress(Exception):  # a load still running: wait for it, then free it too
            side = side or self._pending_aside()
        if side is not None:
            side.close()
        self._llama.close()

    def format_chat(self, messages: list[dict], add_generation_prompt: bool = True) -> str:
        """Render messages with the GGUF's chat template (ChatML when it has none).

        With a named llama-cpp-python chat_format the assistant prompt is always added.
        """
        return render_chat(messages, add_generation_prompt, chat_format=self.chat_format,
                           template=self.chat_template, bos_token=self._bos_text, eos_token=self._eos_text)

    # -- tokens -------------------------------------------------------------------------------

    def tokenize_prompt(self, prompt: str) -> list[int]:
        """Prompt tokens as `complete` feeds them: special tokens parsed, BOS added if the
        model wants one and the text does not already start with it."""
        add_bos = self._add_bos and not (self._bos_text and prompt.startswith(self._bos_text))
        return self.vocab.tokenize(prompt, add_special=add_bos, parse_special=True)

    def count_tokens(self, text: str) -> int:
        return len(self.tokenize_prompt(text))

    def _reused_prefix(self, tokens: Sequence[int]) -> int:
        """How many of `tokens` Llama.generate will take from the KV cache (mirrors its logic)."""
        llama = self._llama
        if llama.n_tokens == 0:
            return 0
        prefix = Llama.longest_token_prefix(llama._input_ids.tolist(), tokens)
        if prefix == len(tokens):
            if llama.n_tokens == len(tokens) and not llama._requires_eval:
                return prefix
            return prefix - 1  # one token is replayed to refresh the logits
        return prefix

    # -- the prefix every turn shares ----------------------------------------------------------

    def prefix_tokens(self, messages: list[dict]) -> list[int]:
        """The tokens every prompt that starts with `messages` (then a user turn) begins with,
        whatever the template: the common token prefix of two such prompts, less one token
        (the boundary token may merge with what follows)."""
        a = self.tokenize_prompt(self.format_chat(messages + [{"role": "user", "content": "x"}]))
        b = self.tokenize_prompt(self.format_chat(messages + [{"role": "user", "content": "Go on."}]))
        return a[: max(0, Llama.longest_token_prefix(a, b) - 1)]

    def shared_cut(self, messages: list[dict], tokens: Sequence[int], shared: str | None) -> int:
        """How many of `tokens` (the prefix of `messages`) are the text `shared` that the system
        message starts with: where the tokens of two prompts that differ right after `shared`
        part from these, less one token (the boundary token may merge with what follows). 0 when
        `shared` is empty or not where the system message starts."""
        if not shared or not messages or not str(messages[0].get("content", "")).startswith(shared):
            return 0
        cut = len(tokens)
        for tail in ("A", "Z"):
            other = [dict(messages[0], content=shared + tail), {"role": "user", "content": "x"}]
            cut = min(cut, Llama.longest_token_prefix(tokens, self.tokenize_prompt(self.format_chat(other))))
        return max(0, cut - 1)

    def prime(self, messages: list[dict], shared: str | None = None) -> dict:
        """Make the KV cache hold the shared prefix of prompts starting with `messages`:
        kept when it is already there, else loaded from the disk cache, else evaluated from
        position 0 (and saved). Always the same state as a fresh context evaluating it, so a
        warm start gives the same greedy output as a cold one.

        `shared`: the text the system message starts with that other prompts share (the rules
        and tools, before the room). It is a cache level of its own: a prompt whose whole prefix
        is not cached evaluates only what follows the shared part when that part is in the
        context or on disk. The shared part is always evaluated on its own (then the rest), so
        the state does not depend on which level was found.
        Returns {"tokens", "source": kept|disk|computed|short, "seconds", "saved", "shared_tokens",
        "shared_source": kept|disk|computed|None, "evaluated": tokens evaluated here}."""
        start = time.perf_counter()
        tokens = self.prefix_tokens(messages)
        info = {"tokens": len(tokens), "source": "short", "seconds": 0.0, "saved": False, "shared_tokens": 0,
                "shared_source": None, "evaluated": 0}
        if len(tokens) < MIN_PRIME_TOKENS or len(tokens) >= self.n_ctx:
            return info
        llama = self._llama
        cut = self.shared_cut(messages, tokens, shared)
        if cut < MIN_PRIME_TOKENS or cut >= len(tokens):
            cut = 0
        info["shared_tokens"] = cut
        if self._holds(tokens):
            info["source"] = "kept"
        elif self._from_disk(tokens):
            info["source"] = "disk"
        else:
            info["source"] = "computed"
            if cut:
                if self._holds(tokens[:cut]):
                    _keep_first(llama, cut)
                    info["shared_source"] = "kept"
                elif self._from_disk(tokens[:cut]):
                    info["shared_source"] = "disk"
                else:
                    empty_context(llama)
                    llama.eval(tokens[:cut])
                    info["evaluated"] += cut
                    info["shared_source"] = "computed"
                    self._save(tokens[:cut])
            else:
                empty_context(llama)
            llama.eval(tokens[cut:])
            info["evaluated"] += len(tokens) - cut
            info["saved"] = self._save(tokens)
        info["seconds"] = time.perf_counter() - start
        return info

    def score_options_cached(self, prompt: str, options: list[str]) -> list[float]:
        """`score_options` of a prompt that depends on no instruction (the meaning step's
        content-free calibration): kept in this process and, with a prompt cache, on disk under
        the same key as a KV entry (model identity, context, tokens) plus the options, so a fresh
        process does not score it again."""
        key = (prompt, tuple(options))
        memo = self.__dict__.setdefault("_score_memo", OrderedDict())
        if key in memo:
            memo.move_to_end(key)
            return list(memo[key])
        fields = self._cache_fields(self.tokenize_prompt(prompt))
        if fields is not None:
            fields = dict(fields, kind="scores",
                          options_sha256=hashlib.sha256(json.dumps(options).encode()).hexdigest())
        scores = self.prompt_cache.load_scores(fields, len(options)) if fields is not None else None
        if scores is None:
            scores = self.score_options(prompt, options)
            if fields is not None:
                self.prompt_cache.save_scores(fields, scores)
        memo[key] = list(scores)
        if len(memo) > SCORE_MEMO:
            memo.popitem(last=False)
        return list(scores)

    def _holds(self, tokens: Sequence[int]) -> bool:
        llama = self._llama
        return llama.n_tokens >= len(tokens) and llama._input_ids[: len(tokens)].tolist() == list(tokens)

    def _cache_fields(self, tokens: Sequence[int]) -> dict | None:
        if self.prompt_cache is None:
            return None
        if self._identity is None:
            self._identity = model_identity(self.path)
        return self.prompt_cache.key_fields(self._identity, self._llama, tokens)

    def _from_disk(self, tokens: Sequence[int]) -> bool:
        """Load the saved state of `tokens` into the emptied context; False on a miss (the
        context untouched when there is no entry at all, else empty)."""
        fields = self._cache_fields(tokens)
        if fields is None or not self.prompt_cache.has(fields):
            return False
        empty_context(self._llama)
        return self.prompt_cache.load(self._llama, fields, tokens)

    def _save(self, tokens: Sequence[int]) -> bool:
        fields = self._cache_fields(tokens)
        return fields is not None and self.prompt_cache.save(self._llama, fields, tokens) is not None

    # -- generation ---------------------------------------------------------------------------

    def _grammar(self, grammar: str) -> LlamaGrammar:
        cached = self._grammars.get(grammar)
        if cached is None:
            check_grammar(self.vocab, grammar)  # GrammarError instead of a NULL sampler
            cached = LlamaGrammar.from_string(grammar, verbose=self.verbose)
            self._grammars[grammar] = cached
            if len(self._grammars) > GRAMMAR_CACHE:
                self._grammars.popitem(last=False)
        else:
            self._grammars.move_to_end(grammar)
        return cached

    def complete(self, prompt: str, grammar: str | None = None, *, max_tokens: int = 256, temperature: float = 0.0,
                 seed: int | None = None, on_text: Callable[[str], None] | None = None) -> Completion:
        """Continue `prompt` (constrained by the GBNF `grammar` if given), streaming to `on_text`."""
        start = time.perf_counter()
        if temperature < 0:
            raise ValueError(f"temperature must be >= 0, got {temperature}")
        tokens = self.tokenize_prompt(prompt)
        if not tokens:
            raise ValueError("empty prompt")
        if len(tokens) >= self.n_ctx:
            raise ModelError(f"prompt of {len(tokens)} tokens does not fit the context of {self.n_ctx} tokens")
        max_tokens = min(max_tokens, self.n_ctx - len(tokens))
        compiled = self._grammar(grammar) if grammar is not None else None
        cached = self._reused_prefix(tokens)
        seed = self.seed if seed is None else seed
        self._llama.set_seed(seed)
        stream = TextStream(on_text)
        n_out, stop_reason, forced = 0, "length", 0
        if max_tokens > 0 and compiled is not None and self.skip_forced:
            n_out, stop_reason = self.decoder.decode(tokens, grammar, max_tokens, stream, temperature, seed)
            forced = self.decoder.last_forced
        elif max_tokens > 0:
            n_out, stop_reason = self._sample(tokens, compiled, max_tokens, temperature, stream)
        return Completion(
            text=stream.close(),
            prompt_tokens=len(tokens),
            completion_tokens=n_out,
            cached_tokens=cached,
            seconds=time.perf_counter() - start,
            forced_tokens=forced,
            stop_reason=stop_reason,
        )

    def measure_rates(self, n_prompt: int = 256, n_gen: int = 32) -> dict:
        """The raw speed of this model in this process: prompt evaluation in batches and
        generation one token at a time (tokens/s). Empties the context."""
        llama = self._llama
        text = "The robot drives from one end of the room to the other and back, past the walls and the door. "
        tokens = self.vocab.tokenize(text * (1 + n_prompt // 8))[:n_prompt]
        empty_context(llama)
        t0 = time.perf_counter()
        llama.eval(tokens)
        prompt_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for token in tokens[:n_gen]:
            llama.eval([token])
        gen_s = time.perf_counter() - t0
        empty_context(llama)
        return {"prompt_tok_s": len(tokens) / prompt_s, "gen_tok_s": min(n_gen, len(tokens)) / gen_s,
                "n_threads": llama.context_params.n_threads, "n_threads_batch": llama.context_params.n_threads_batch}

    def _sample(self, tokens: list[int], grammar: LlamaGrammar | None, max_tokens: int, temperature: float,
                stream: TextStream) -> tuple[int, str]:
        """llama.cpp's sampler chain (its grammar sampler on every token); (tokens produced, stop reason)."""
        generator = self._llama.generate(
            tokens,
            temp=temperature,
            top_k=TOP_K,
            top_p=TOP_P,
            min_p=MIN_P,
            repeat_penalty=1.0,
            grammar=grammar,
        )
        n_out = 0
        try:
            for token in generator:
                if self.vocab.is_eog(token):
                    return n_out, "stop"
                n_out += 1
                stream.write(self.vocab.piece(token, special=True))  # the text the grammar matched
                if n_out >= max_tokens:
                    break
        finally:
            generator.close()
        return n_out, "length"


def _keep_first(llama, n: int) -> None:
    """Keep the first `n` tokens of the context (every sequence's later cells dropped)."""
    llama_cpp.llama_memory_seq_rm(llama._ctx.memory, -1, n, -1)
    llama.n_tokens = n
    llama._requires_eval = True


def _parallel_context(llama, n_seq: int) -> int:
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




def auto_threads() -> int:
    """Threads for both phases when neither the entry nor the user chose: $LLMNAV_LOCAL_THREADS,
    else the cores other processes leave free (cores minus the 1-minute load average, at least
    one). Measured on 2 cores, smollm2: idle, 2 threads evaluate prompts at 110-128 tok/s against
    64 with one and generate at 34-40 tok/s against 30; with another job on the cores, 2 threads
    fell to 4-7 tok/s generation against 12-18 with one (llama.cpp's threads wait on each other)."""
    chosen = threads_from_env()
    if chosen is not None:
        return chosen
    cores = os.cpu_count() or 1
    return max(1, min(cores, int(cores - busy_cores() + 0.5)))


def busy_cores() -> float:
    """Cores other processes keep busy: the 1-minute load average, capped by the processes
    runnable right now besides this one (the average still counts work that just ended, and
    this process itself)."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # not available on this platform
        return 0.0
    try:
        running = int(Path("/proc/loadavg").read_text().split()[3].split("/")[0]) - 1
    except (OSError, ValueError, IndexError):
        return load
    return max(0.0, min(load, float(running)))
