"""The prefix every turn shares, for `LlamaModel`: the system prompt's KV state kept in the
context, loaded from the disk cache (`kvcache.PromptCache`) or evaluated once, and the meaning
step's content-free scores kept the same way."""
from __future__ import annotations

import hashlib
import json
import time
from collections import OrderedDict
from typing import Sequence

from llmnav_local.llm.llama.contexts import empty_context, keep_first
from llmnav_local.llm.llama.kvcache import model_identity
from llmnav_local.llm.llama.logs import Llama

SCORE_MEMO = 64  # calibration scores kept per model (score_options_cached)
MIN_PRIME_TOKENS = 32  # shorter prefixes are not worth a cache file


class PrefixCaching:
    """`prefix_tokens`, `shared_cut`, `prime` and `score_options_cached` for `LlamaModel`, which
    provides `_llama`, `n_ctx`, `path`, `prompt_cache`, `_identity`, `tokenize_prompt`,
    `format_chat` and `score_options`."""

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
                    keep_first(llama, cut)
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
        process does not score it again. In this process each option's score is also kept on its
        own, so another set of options after the same prompt (another shortlist of a large room)
        scores only the options not seen yet."""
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
            scores = self._scores_of_unseen(prompt, options)
            if fields is not None:
                self.prompt_cache.save_scores(fields, scores)
        memo[key] = list(scores)
        self._option_memo(prompt).update(zip(options, scores))
        if len(memo) > SCORE_MEMO:
            memo.popitem(last=False)
        return list(scores)

    def _option_memo(self, prompt: str) -> dict:
        """option -> score after `prompt`, for the SCORE_MEMO prompts used last."""
        per = self.__dict__.setdefault("_option_scores", OrderedDict())
        per.setdefault(prompt, {})
        per.move_to_end(prompt)
        if len(per) > SCORE_MEMO:
            per.popitem(last=False)
        return per[prompt]

    def _scores_of_unseen(self, prompt: str, options: list[str]) -> list[float]:
        """The options' scores, scoring (together, as one call) only those not kept yet."""
        known = self._option_memo(prompt)
        unseen = list(dict.fromkeys(o for o in options if o not in known))
        if len(unseen) == len(options):  # nothing kept: exactly the call made without a memo
            return list(self.score_options(prompt, options))
        if unseen:
            known.update(zip(unseen, self.score_options(prompt, unseen)))
        return [known[o] for o in options]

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
