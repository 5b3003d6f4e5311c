"""Scoring fixed continuations of a prompt by their log-likelihood (`ScoringModel` on llama.cpp)."""
from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from llmnav_local.errors import ModelError
from llmnav_local.llm.llama.logs import Llama, llama_cpp, llama_internals


def _log_norms(logits: np.ndarray) -> np.ndarray:
    """Per row, log sum exp of the logits (float64), so that a token's log-probability is its
    logit less its row's norm. The exponentials are float32 and summed in float64: 4.5x faster
    than a float64 log-softmax of whole rows (151,936 tokens a row for Qwen2.5), within 1e-6."""
    top = logits.max(axis=1, keepdims=True)
    return np.log(np.exp(logits - top).sum(axis=1, dtype=np.float64)) + top[:, 0].astype(np.float64)


@dataclass
class ScoringCost:
    """What scoring has cost a model so far (subtract two snapshots for one decision)."""

    calls: int = 0  # score_options / best_option calls
    options: int = 0  # options offered
    scored: int = 0  # options scored to the end (best_option stops early)
    tokens: int = 0  # tokens evaluated: the prompt's new part and the options' trie nodes
    decodes: int = 0  # llama_decode calls
    seconds: float = 0.0

    def snapshot(self) -> ScoringCost:
        return ScoringCost(**{f.name: getattr(self, f.name) for f in fields(self)})

    def since(self, before: ScoringCost) -> dict:
        out = {f.name: getattr(self, f.name) - getattr(before, f.name) for f in fields(self)}
        out["seconds"] = round(out["seconds"], 4)
        return out


class OptionScoring:
    """`score_options` and `best_option` for `LlamaModel`, which provides `_llama` (a
    llama_cpp.Llama), `vocab`, `n_ctx`, `tokenize_prompt` and `parallel` (how many sequences its
    context holds: options are scored side by side, each in its own sequence)."""

    parallel = 1

    @property
    def cost(self) -> ScoringCost:
        """The running total of what scoring cost this model (see ScoringCost)."""
        if "_cost" not in self.__dict__:
            self._cost = ScoringCost()
        return self._cost

    def _decode_logits(self, tokens: Sequence[int], n_past: int) -> np.ndarray:
        """Evaluate `tokens` at positions n_past.. and return their logits, one row per token."""
        llama = self._llama
        rows = []
        for i in range(0, len(tokens), llama.n_batch):
            chunk = list(tokens[i : i + llama.n_batch])
            llama._batch.set_batch(batch=chunk, n_past=n_past + i, logits_all=True)
            llama._ctx.decode(llama._batch)
            self.cost.decodes += 1
            self.cost.tokens += len(chunk)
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
        t0, cost = time.perf_counter(), self.cost
        cost.calls += 1
        cost.options += len(options)
        try:
            return self._score_timed(prompt, options, best_only)
        finally:
            cost.seconds += time.perf_counter() - t0

    def _score_timed(self, prompt: str, options: list[str], best_only: bool) -> tuple[int, list[float | None]]:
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
            self.cost.tokens += last - keep
            self.cost.decodes += -(-(last - keep) // llama.n_batch)
        try:
            logits = self._decode_logits([prompt_tokens[-1]], n_past=last)
            norm = float(_log_norms(logits)[0])
            bound = [float(logits[0, tokens[0]]) - norm if tokens else 0.0 for tokens in option_tokens]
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
                self.cost.scored += len(batch)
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
        as few decode calls as the batch size allows (one, usually). The options are a trie: a
        prefix that several share ("kitchen island." / "kitchen counter.") is one batch entry that
        belongs to all their sequences, evaluated once."""
        llama = self._llama
        out = [0.0] * len(options)
        todo = [k for k, tokens in enumerate(options) if len(tokens) > 1]
        while todo:
            chunk, size = [], 0
            while todo and (not chunk or size + len(options[todo[0]]) - 1 <= llama.n_batch):
                size += len(options[todo[0]]) - 1
                chunk.append(todo.pop(0))
            nodes: dict[tuple[int, ...], int] = {}  # an option's prefix -> its entry
            entries: list[tuple[int, int, list[int]]] = []  # (token, position, sequences)
            for seq, k in enumerate(chunk, start=1):
                llama._ctx.kv_cache_seq_cp(0, seq, 0, last + 1)
                tokens = options[k]
                for j in range(len(tokens) - 1):
                    at = nodes.setdefault(tuple(tokens[: j + 1]), len(entries))
                    if at == len(entries):
                        entries.append((tokens[j], last + 1 + j, [seq]))
                    else:
                        entries[at][2].append(seq)
            try:
                rows = self._decode_entries(entries)
                norms = _log_norms(rows)
            finally:
                for seq in range(1, len(chunk) + 1):
                    llama_cpp.llama_memory_seq_rm(llama._ctx.memory, seq, -1, -1)
            for k in chunk:
                tokens = options[k]
                at = [nodes[tuple(tokens[:j])] for j in range(1, len(tokens))]
                out[k] = float(sum(float(rows[n, t]) - norms[n] for n, t in zip(at, tokens[1:])))
        return out

    def _decode_entries(self, entries: list[tuple[int, int, list[int]]]) -> np.ndarray:
        """One decode of (token, position, sequences) entries; the logits of every entry. A
        token of several sequences is one KV cell that all of them see (the context's KV cache
        is unified); llama.cpp masks its attention by its first sequence, whose cells are
        exactly the token's prefix in the trie."""
        llama = self._llama
        batch = self._trie_batch()
        batch.n_tokens = len(entries)
        for i, (token, pos, seqs) in enumerate(entries):
            batch.token[i], batch.pos[i], batch.logits[i] = token, pos, True
            batch.n_seq_id[i] = len(seqs)
            for n, seq in enumerate(seqs):
                batch.seq_id[i][n] = seq
        llama._ctx.decode(self._trie_batch_owner)
        self.cost.decodes += 1
        self.cost.tokens += len(entries)
        return np.ctypeslib.as_array(llama._ctx.get_logits(), shape=(len(entries), llama.n_vocab())).copy()

    def _trie_batch(self):
        """A batch whose tokens may each belong to every sequence of the context (llama-cpp-python's
        own batch holds one sequence per token)."""
        if "_trie_batch_owner" not in self.__dict__:
            llama = self._llama
            self._trie_batch_owner = llama._stack.enter_context(contextlib.closing(llama_internals.LlamaBatch(
                n_tokens=llama.n_batch, embd=0, n_seq_max=max(1, self.parallel), verbose=False)))
        return self._trie_batch_owner.batch


def _forget(llama, p0: int) -> None:
    """Drop every sequence's KV cells from position p0 on."""
    llama_cpp.llama_memory_seq_rm(llama._ctx.memory, -1, p0, -1)
