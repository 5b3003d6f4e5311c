"""Scoring fixed continuations of a prompt by their log-likelihood (`ScoringModel` on llama.cpp)."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from llmnav_local.errors import ModelError
from llmnav_local.llm.llama.logs import Llama, llama_cpp


def _log_softmax(logits: np.ndarray) -> np.ndarray:
    x = logits.astype(np.float64)
    top = x.max(axis=1, keepdims=True)
    return x - (np.log(np.exp(x - top).sum(axis=1, keepdims=True)) + top)


class OptionScoring:
    """`score_options` and `best_option` for `LlamaModel`, which provides `_llama` (a
    llama_cpp.Llama), `vocab`, `n_ctx`, `tokenize_prompt` and `parallel` (how many sequences its
    context holds: options are scored side by side, each in its own sequence)."""

    parallel = 1

    def _decode_logits(self, tokens: Sequence[int], n_past: int) -> np.ndarray:
        """Evaluate `tokens` at positions n_past.. and return their logits, one row per token."""
        llama = self._llama
        rows = []
        for i in range(0, len(tokens), llama.n_batch):
            chunk = list(tokens[i : i + llama.n_batch])
            llama._batch.set_batch(batch=chunk, n_past=n_past + i, logits_all=True)
            llama._ctx.decode(llama._batch)
            logits = np.ctypeslib.as_array(llama._ctx.get_logits(), shape=(len(chunk), llama.n_vocab()))
            rows.append(logits.copy())
        return np.concatenate(rows)

    def _option_tokens(self, prompt_tokens: list[int], prompt: str, option: str) -> list[int]:
        joint = self.tokenize_prompt(prompt + option)
        if joint[: len(prompt_tokens)] == prompt_tokens:
            return joint[len(prompt_tokens) :]
        return self.vocab.tokenize(option)  # the option's first token merged with the prompt's end

    def score_options(self, prompt: str, options: list[str]) -> list[float]:
        """Log-likelihood (natural log, summed over tokens) of each option continuing `prompt`.

        The prompt is evaluated once (reusing the KV cache from earlier calls) and its last
        token once more for the first-token distribution shared by every option; an option
        of k tokens then costs k - 1. Longer options score lower: end each option with the
        text that must follow it (a closing tag) to compare complete choices.
        """
        return self._score(prompt, options, best_only=False)[1]

    def best_option(self, prompt: str, options: list[str]) -> tuple[int, list[float | None]]:
        """The index of the most likely option (the argmax of `score_options`), found lazily.

        An option's log-likelihood is at most that of its first token, so options are scored
        best first-token first and the search stops when no first token can beat the best
        complete option (branch and bound; exact). Scores of options never scored are None.
        """
        return self._score(prompt, options, best_only=True)

    def _score(self, prompt: str, options: list[str], best_only: bool) -> tuple[int, list[float | None]]:
        if not options:
            raise ValueError("no options to score")
        llama = self._llama
        prompt_tokens = self.tokenize_prompt(prompt)
        if not prompt_tokens:
            raise ValueError("empty prompt")
        option_tokens = [self._option_tokens(prompt_tokens, prompt, option) for option in options]
        needed = len(prompt_tokens) + max(len(tokens) for tokens in option_tokens)
        if needed > self.n_ctx:
            raise ModelError(f"prompt and options need {needed} tokens, context is {self.n_ctx}")
        # keep the cached prefix, evaluate the rest of the prompt except its last token
        last = len(prompt_tokens) - 1
        keep = min(Llama.longest_token_prefix(llama._input_ids.tolist(), prompt_tokens), last)
        _forget(llama, keep)
        llama.n_tokens = keep
        if keep < last:
            llama.eval(prompt_tokens[keep:last])
        try:
            first = _log_softmax(self._decode_logits([prompt_tokens[-1]], n_past=last))[0]
            bound = [float(first[tokens[0]]) if tokens else 0.0 for tokens in option_tokens]
            order = sorted(range(len(options)), key=lambda i: -bound[i]) if best_only else list(range(len(options)))
            scores: list[float | None] = [None] * len(options)
            best = -1
            group = max(1, self.parallel - 1)  # sequence 0 holds the prompt
            while order:
                if best_only and best >= 0:
                    order = [i for i in order if bound[i] >= scores[best]]  # nothing else can win
                batch, order = order[:group], order[group:]
                for i, rest in zip(batch, self._continue(last, [option_tokens[i] for i in batch])):
                    scores[i] = bound[i] + rest
                for i in batch:
                    if best < 0 or scores[i] > scores[best] or (scores[i] == scores[best] and i < best):
                        best = i
        finally:
            # leave Llama's bookkeeping consistent: the KV cache holds exactly the prompt minus its last token
            _forget(llama, last)
            llama.n_tokens = last
            llama._requires_eval = True
        return best, scores

    def _continue(self, last: int, options: list[list[int]]) -> list[float]:
        """Log-likelihood of each option's tokens after its first, given the prompt through
        position `last`: every option in its own sequence sharing the prompt's KV cells, all in
        as few decode calls as the batch size allows (one, usually)."""
        llama = self._llama
        out = [0.0] * len(options)
        todo = [k for k, tokens in enumerate(options) if len(tokens) > 1]
        while todo:
            chunk, size = [], 0
            while todo and (not chunk or size + len(options[todo[0]]) - 1 <= llama.n_batch):
                size += len(options[todo[0]]) - 1
                chunk.append(todo.pop(0))
            entries = []
            for seq, k in enumerate(chunk, start=1):
                llama._ctx.kv_cache_seq_cp(0, seq, 0, last + 1)
                entries += [(t, last + 1 + j, seq) for j, t in enumerate(options[k][:-1])]
            try:
                rows = _log_softmax(self._decode_entries(entries))
            finally:
                for seq in range(1, len(chunk) + 1):
                    llama_cpp.llama_memory_seq_rm(llama._ctx.memory, seq, -1, -1)
            at = 0
            for k in chunk:
                following = options[k][1:]
                out[k] = float(sum(rows[at + j, t] for j, t in enumerate(following)))
                at += len(following)
        return out

    def _decode_entries(self, entries: list[tuple[int, int, int]]) -> np.ndarray:
        """One decode of (token, position, sequence) entries; the logits of every entry."""
        llama = self._llama
        batch = llama._batch.batch
        batch.n_tokens = len(entries)
        for i, (token, pos, seq) in enumerate(entries):
            batch.token[i], batch.pos[i] = token, pos
            batch.seq_id[i][0], batch.n_seq_id[i], batch.logits[i] = seq, 1, True
        llama._ctx.decode(llama._batch)
        return np.ctypeslib.as_array(llama._ctx.get_logits(), shape=(len(entries), llama.n_vocab())).copy()


def _forget(llama, p0: int) -> None:
    """Drop every sequence's KV cells from position p0 on."""
    llama_cpp.llama_memory_seq_rm(llama._ctx.memory, -1, p0, -1)
