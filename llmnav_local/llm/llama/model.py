"""`LlamaModel`: a GGUF model through llama-cpp-python, implementing `ScoringModel`.

Traps in llama-cpp-python 0.3.36 guarded against here (the grammar traps: see `vocab`):

- `seed=0` passed to `Llama` becomes `LLAMA_DEFAULT_SEED` (random); we always call
  `set_seed` with an explicit value before generating.
- Logits depend on how the prompt was split into batches (up to ~0.5 logit on SmolLM2), so a
  reused KV prefix can change a sampled (or near-tie greedy) continuation; same seed and same
  cache history give the same text.
"""
from __future__ import annotations

import os
import time
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Sequence

from llmnav_local.errors import ModelError
from llmnav_local.llm.config import THREADS_ENV, threads_from_env  # noqa: F401 - THREADS_ENV: tests patch it here
from llmnav_local.llm.base import Completion
from llmnav_local.llm.gguf import check_gguf
from llmnav_local.llm.llama.aside import ASIDE_CTX, AsideContext  # noqa: F401 - ASIDE_CTX: read here by tests
from llmnav_local.llm.llama.chat import chat_template, named_chat_formatter, render_chat
from llmnav_local.llm.llama.contexts import empty_context, parallel_context, side_llama
from llmnav_local.llm.llama.decode import MIN_P, TOP_K, TOP_P, ForcedTextDecoder, TextStream  # llama.cpp's sampling defaults
from llmnav_local.llm.llama.kvcache import PromptCache
from llmnav_local.llm.llama.logs import LOG_TAIL, Llama, LlamaGrammar, llama_cpp, log_errors, need_llama_cpp, set_verbose
from llmnav_local.llm.memory import MemoryNotes
from llmnav_local.llm.llama.prefix import PrefixCaching
from llmnav_local.llm.llama.scoring import OptionScoring
from llmnav_local.llm.llama.vocab import Vocab, check_grammar

GRAMMAR_CACHE = 64  # compiled grammars kept per model
PARALLEL_SEQUENCES = 64  # the context's sequences: the prompt + 63 options scored in one decode


class LlamaModel(OptionScoring, PrefixCaching, AsideContext):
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
        self.memory = MemoryNotes()  # the resident size after each step of loading (`load` replaces it)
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
        memory = MemoryNotes()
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
            memory.note("weights and first context")
            parallel = parallel_context(llama, PARALLEL_SEQUENCES)
            memory.note("scoring context")
        except (ValueError, RuntimeError, OSError, AssertionError) as err:
            raise ModelError(f"cannot load model {path}: {err}{log_errors()}") from err
        model = cls(llama, path, chat_format=chat_format, seed=seed, verbose=verbose)
        model.parallel = parallel
        model.prompt_cache = cache
        model.memory = memory
        return model

    def _new_aside(self, n_ctx: int) -> LlamaModel:
        """A model on a second context of these weights (see `AsideContext`)."""
        llama = side_llama(self._llama, n_ctx, PARALLEL_SEQUENCES)
        side = LlamaModel(llama, self.path, chat_format=self.chat_format, seed=self.seed, verbose=self.verbose)
        side.parallel = int(llama.context_params.n_seq_max)
        side._cost = self.cost  # what it scores counts in this model's decision cost (--profile)
        self.memory.note("aside context")
        return side

    def close(self) -> None:
        self.close_aside()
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
        generation one token at a time (tokens/s), and where the memory went (the resident size
        after each loading step, and now, with the peak). Empties the context."""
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
                "n_threads": llama.context_params.n_threads, "n_threads_batch": llama.context_params.n_threads_batch,
                "memory": self.memory.notes}  # the live list: steps after this one (an aside context) join it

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
