"""Tokenizer vocabularies and safe grammar checking on them (vocab-only GGUFs work: no weights).

Traps in llama-cpp-python 0.3.36 / its llama.cpp guarded against here:

- `LlamaGrammar.from_string` checks nothing. A grammar llama.cpp cannot parse (an underscore in
  a rule name, an undefined rule) makes `llama_sampler_init_grammar` return NULL, which
  `Llama` adds to its sampler chain anyway: segfault. We run `gbnf.validate_gbnf` and then
  compile the grammar once against the model's vocab ourselves (`check_grammar`); NULL →
  `GrammarError` with llama.cpp's own message.
- The grammar sampler aborts the process (`GGML_ABORT`, or an uncaught C++
  "Unexpected empty grammar stack after accepting piece" → std::terminate) when it is made to
  *accept* a token the grammar does not allow, an end-of-generation token before the grammar
  is complete included. `Llama.generate` applies the grammar before sampling, and the apply
  step masks EOG tokens until some grammar stack is empty (grammar complete), so sampling
  cannot pick them; a max_tokens cut-off only stops accepting. The one way in through
  `generate` is a grammar state where *no* token is allowed (a required NUL, a class that
  matches nothing, a character the vocab cannot spell): every logit is -inf, greedy takes
  token 0 (often an EOG token) and the accept aborts. `validate_gbnf` rejects the first two.
  Our own walker (`GrammarCursor`) checks every token against the apply mask before accepting.
- `_internals.LlamaModel.token_to_piece` pads to 32 NUL bytes and `detokenize` mangles pieces
  longer than 32 bytes; we decode pieces ourselves (`Vocab.piece`).
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Protocol

import numpy as np

from llmnav_local.errors import ModelError
from llmnav_local.llm.gbnf import GrammarError, validate_gbnf
from llmnav_local.llm.gguf import check_gguf
from llmnav_local.llm.llama.logs import (LOG_TAIL, capture_stderr, llama_cpp, llama_internals, log_errors,
                                         need_llama_cpp, set_verbose)

class HasVocab(Protocol):
    """Anything that holds a Vocab (llm.llama.model.LlamaModel): what the grammar checks accept
    besides a Vocab itself, without this module importing the model's."""

    vocab: "Vocab"


class Vocab:
    """A model's tokenizer vocabulary: from a loaded model, or `Vocab.load` of a vocab-only GGUF."""

    def __init__(self, handle, path: Path, owned: bool = False):
        self._handle = handle  # llama_cpp._internals.LlamaModel; keeps the C model alive
        self._owned = owned  # a vocab-only load we free; a full model's vocab belongs to Llama
        self.ptr = handle.vocab
        self.path = path
        self.n_tokens = llama_cpp.llama_vocab_n_tokens(self.ptr)
        self._pieces: list[bytes] | None = None
        self._eog: frozenset[int] | None = None
        self._buf = ctypes.create_string_buffer(64)

    @classmethod
    def load(cls, path: str | os.PathLike, verbose: bool = False) -> Vocab:
        """Load only the vocabulary of a GGUF (fast; any GGUF works, weights or not)."""
        need_llama_cpp()
        path = check_gguf(path)
        set_verbose(verbose)
        params = llama_cpp.llama_model_default_params()
        params.vocab_only = True
        LOG_TAIL.clear()
        try:
            handle = llama_internals.LlamaModel(path_model=str(path), params=params, verbose=verbose)
        except (ValueError, RuntimeError, OSError) as err:
            raise ModelError(f"cannot load vocabulary from {path}: {err}{log_errors()}") from err
        return cls(handle, path, owned=True)

    def close(self) -> None:
        if self._owned and self._handle is not None:
            self._handle.close()
        self._handle = None

    def __enter__(self) -> Vocab:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def tokenize(self, text: str, *, add_special: bool = False, parse_special: bool = False) -> list[int]:
        data = text.encode("utf-8")
        n_max = len(data) + 8
        tokens = (llama_cpp.llama_token * n_max)()
        n = llama_cpp.llama_tokenize(self.ptr, data, len(data), tokens, n_max, add_special, parse_special)
        if n < 0:  # the buffer was too small; -n is the size needed
            n_max = -n
            tokens = (llama_cpp.llama_token * n_max)()
            n = llama_cpp.llama_tokenize(self.ptr, data, len(data), tokens, n_max, add_special, parse_special)
        return list(tokens[:n])

    def piece(self, token: int, special: bool = False) -> bytes:
        """The bytes a token stands for (a special token gives b"" unless `special`)."""
        n = llama_cpp.llama_token_to_piece(self.ptr, token, self._buf, len(self._buf), 0, special)
        if n < 0:
            self._buf = ctypes.create_string_buffer(-n)
            n = llama_cpp.llama_token_to_piece(self.ptr, token, self._buf, len(self._buf), 0, special)
        return self._buf.raw[:n]

    def pieces(self) -> list[bytes]:
        if self._pieces is None:
            self._pieces = [self.piece(t, special=True) for t in range(self.n_tokens)]  # as the grammar sees them
        return self._pieces

    def is_eog(self, token: int) -> bool:
        return bool(llama_cpp.llama_vocab_is_eog(self.ptr, token))

    def eog_tokens(self) -> frozenset[int]:
        """Every end-of-generation token (EOS, EOT, <|im_end|>, ...)."""
        if self._eog is None:
            self._eog = frozenset(t for t in range(self.n_tokens) if self.is_eog(t))
        return self._eog

    def text_of(self, token: int) -> str:
        """The vocabulary entry's text (special tokens included, e.g. ``<|im_end|>``)."""
        return self.piece(token, special=True).decode("utf-8", "replace")


def _as_vocab(vocab_model: Vocab | HasVocab) -> Vocab:
    return vocab_model if isinstance(vocab_model, Vocab) else vocab_model.vocab


def new_grammar_sampler(vocab: Vocab, grammar: str, verbose: bool = False):
    """A llama.cpp grammar sampler for `grammar`, or GrammarError (never a NULL pointer)."""
    validate_gbnf(grammar)
    with capture_stderr(verbose) as captured:
        sampler = llama_cpp.llama_sampler_init_grammar(vocab.ptr, grammar.encode("utf-8"), b"root")
    if not sampler:
        detail = captured[0].strip().splitlines()[0] if captured and captured[0].strip() else "no details"
        raise GrammarError(f"llama.cpp rejected the grammar: {detail}")
    return sampler


def check_grammar(vocab_model: Vocab | HasVocab, grammar: str) -> None:
    """Raise GrammarError unless `grammar` passes `validate_gbnf` and compiles on this vocab."""
    sampler = new_grammar_sampler(_as_vocab(vocab_model), grammar)
    llama_cpp.llama_sampler_free(sampler)


_TOKEN_DATA = np.dtype([("id", np.int32), ("logit", np.float32), ("p", np.float32)])


class GrammarCursor:
    """A grammar's state on a vocab, stepped one token at a time, safely.

    `allowed()` is what llama.cpp's grammar sampler lets through next (it masks the whole
    vocab); `accept()` refuses a token outside that set instead of letting llama.cpp abort.

        >>> with GrammarCursor(vocab, 'root ::= "<a>" ("yes" | "no") "</a>"') as cur:
        ...     cur.allows(vocab.tokenize("<")[0])
        True
    """

    def __init__(self, vocab_model: Vocab | HasVocab, grammar: str):
        self.vocab = _as_vocab(vocab_model)
        self._sampler = new_grammar_sampler(self.vocab, grammar)
        self._data = np.zeros(self.vocab.n_tokens, dtype=_TOKEN_DATA)
        self._ids = np.arange(self.vocab.n_tokens, dtype=np.int32)
        self._allowed: np.ndarray | None = None

    def __enter__(self) -> GrammarCursor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._sampler:
            llama_cpp.llama_sampler_free(self._sampler)
        self._sampler = None

    def _passing(self, data: np.ndarray) -> np.ndarray:
        """Run the grammar over the candidates in `data` (ids set, logits 0); the ids it lets through."""
        if self._sampler is None:
            raise ValueError("the grammar cursor is closed")
        arr = llama_cpp.llama_token_data_array(
            data=data.ctypes.data_as(ctypes.POINTER(llama_cpp.llama_token_data)),
            size=len(data),
            selected=-1,
            sorted=False,
        )
        llama_cpp.llama_sampler_apply(self._sampler, ctypes.byref(arr))
        kept = data[: arr.size]
        return kept["id"][np.isfinite(kept["logit"])]

    def _passing_mask(self, data: np.ndarray) -> np.ndarray | None:
        """Like `_passing`, as a mask over `data` in its order (llama.cpp's grammar sampler sets a
        rejected candidate's logit to -inf in place); None if it reordered or resized `data`."""
        ids = data["id"].copy()
        passing = self._passing(data)
        mask = np.isfinite(data["logit"])
        if not np.array_equal(data["id"], ids) or int(mask.sum()) != len(passing):
            return None
        return mask

    def allowed_mask(self) -> np.ndarray:
        """Boolean mask over the vocab: True where the grammar allows the token next."""
        if self._allowed is None:
            data = self._data
            data["id"] = self._ids
            data["logit"] = 0.0
            data["p"] = 0.0
            mask = np.zeros(len(data), dtype=bool)
            mask[self._passing(data)] = True
            self._allowed = mask
        return self._allowed

    def allowed(self) -> list[int]:
        return np.flatnonzero(self.allowed_mask()).tolist()

    def allowed_among(self, tokens: np.ndarray) -> np.ndarray:
        """The subset of `tokens` the grammar allows next, in the given order.

        Costs a grammar check of len(tokens) candidates, not of the whole vocab: this is what
        makes the greedy decoder (`decode.ForcedTextDecoder`) cheap per token.
        """
        if self._sampler is None:
            raise ValueError("the grammar cursor is closed")
        if self._allowed is not None:
            return tokens[self._allowed[tokens]]
        data = np.zeros(len(tokens), dtype=_TOKEN_DATA)
        data["id"] = tokens
        mask = self._passing_mask(data)
        return tokens[mask] if mask is not None else tokens[np.isin(tokens, self._passing(data))]

    def allows(self, token: int) -> bool:
        return bool(self.allowed_mask()[token])

    def can_end(self) -> bool:
        """True when the grammar is complete here (llama.cpp lets an end-of-generation token through)."""
        mask = self.allowed_mask()
        return any(mask[t] for t in self.vocab.eog_tokens())

    def accept(self, token: int) -> None:
        if not len(self.allowed_among(np.array([token], dtype=np.int32))):
            what = "end-of-generation token" if self.vocab.is_eog(token) else "token"
            raise GrammarError(
                f"{what} {token} ({self.vocab.text_of(token)!r}) is not allowed by the grammar here"
            )
        llama_cpp.llama_sampler_accept(self._sampler, token)
        self._allowed = None


def grammar_allows(vocab_model: Vocab | HasVocab, grammar: str, text: str, *, complete: bool = True) -> bool:
    """Whether llama.cpp's compiled `grammar` lets a model spell `text` on this vocab.

    Walks `text` token by token, at each step taking the longest allowed token whose piece
    starts the rest of the text. The grammar works on characters, so its state after a
    prefix does not depend on how the prefix was split into tokens: the greedy walk finds a
    path whenever one exists. With `complete`, the grammar must also allow ending after `text`.
    """
    vocab = _as_vocab(vocab_model)
    pieces = vocab.pieces()
    rest = text.encode("utf-8")
    with GrammarCursor(vocab, grammar) as cursor:
        while rest:
            best, best_len = -1, 0
            for token in np.flatnonzero(cursor.allowed_mask()):
                piece = pieces[token]
                if len(piece) > best_len and rest.startswith(piece):
                    best, best_len = int(token), len(piece)
            if best < 0:
                return False
            cursor.accept(best)
            rest = rest[best_len:]
        return cursor.can_end() if complete else True
