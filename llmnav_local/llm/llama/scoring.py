"""Scoring fixed continuations of a prompt by their log-likelihood (`ScoringModel` on llama.cpp)."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from llmnav_local.errors import ModelError
from llmnav_local.llm.llama.logs import Llama


def _log_softmax(logits: np.ndarray) -> np.ndarray:
    x = logits.astype(np.float64)
    top = x.max(axis=1, keepdims=True)
    return x - (np.log(np.exp(x - top).sum(axis=1, keepdims=True)) + top)


class OptionScoring:
    """`score_options` and `best_option` for `LlamaModel`, which provides `_llama` (a
    llama_cpp.Llama), `vocab`, `n_ctx` and `tokenize_prompt`."""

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
        llama._ctx.kv_cache_seq_rm(-1, keep, -1)
        llama.n_tokens = keep
        if keep < last:
            llama.eval(prompt_tokens[keep:last])
        try:
            first = _log_softmax(self._decode_logits([prompt_tokens[-1]], n_past=last))[0]
            bound = [float(first[tokens[0]]) if tokens else 0.0 for tokens in option_tokens]
            order = sorted(range(len(options)), key=lambda i: -bound[i]) if best_only else range(len(options))
            scores: list[float | None] = [None] * len(options)
            best = -1
            for i in order:
                if best_only and best >= 0 and bound[i] < scores[best]:
                    break
                tokens = option_tokens[i]
                score = bound[i]
                if len(tokens) > 1:
                    llama._ctx.kv_cache_seq_rm(-1, last + 1, -1)
                    rows = _log_softmax(self._decode_logits(tokens[:-1], n_past=last + 1))
                    score += float(sum(rows[k, t] for k, t in enumerate(tokens[1:])))
                scores[i] = score
                if best < 0 or score > scores[best] or (score == scores[best] and i < best):
                    best = i
        finally:
            # leave Llama's bookkeeping consistent: the KV cache holds exactly the prompt minus its last token
            llama._ctx.kv_cache_seq_rm(-1, last, -1)
            llama.n_tokens = last
            llama._requires_eval = True
        return best, scores
