"""Grammar-constrained decoding that writes the text a grammar forces without the model.

At temperature 0 it makes the choices llama.cpp's grammar sampler makes (the most likely
allowed token); at temperature > 0 it samples with llama.cpp's default chain (top-k, top-p,
min-p, temperature) and checks the sampled token against the grammar first, masking
candidates only when it is rejected (sample-then-check: one grammar check per token, not one
per vocab entry). Either way, where the grammar allows only one next byte it appends that
byte unasked.
Forced text is spelled the way the tokenizer splits it: llama.cpp's sampler spells it with
whatever allowed token is likeliest, often one character at a time, so later choices can
differ from the sampler's.
"""
from __future__ import annotations

import codecs
from typing import Callable

import numpy as np

from llmnav_local.llm.gbnf import GrammarError
from llmnav_local.llm.llama.logs import Llama
from llmnav_local.llm.llama.vocab import GrammarCursor, Vocab

TOP_CANDIDATES = 64  # the model's best tokens checked against the grammar first
TOP_K, TOP_P, MIN_P = 40, 0.95, 0.05  # llama.cpp's sampling defaults
QUICK_BYTES = b" etaoinshrdlucmfwypvbgkqjxz0123456789,."  # two of these allowed: nothing is forced
RANKING_CHUNK = 1024  # then the rest of its ranking, this many at a time


class TextStream:
    """UTF-8 bytes in, text out: collects the text and hands each complete chunk to `on_text`."""

    def __init__(self, on_text: Callable[[str], None] | None = None):
        self._decoder = codecs.getincrementaldecoder("utf-8")("replace")
        self._parts: list[str] = []
        self._on_text = on_text

    def write(self, data: bytes) -> None:
        self._emit(self._decoder.decode(data))

    def close(self) -> str:
        """Flush an unfinished UTF-8 tail (as U+FFFD) and return all the text."""
        self._emit(self._decoder.decode(b"", final=True))
        return "".join(self._parts)

    def _emit(self, chunk: str) -> None:
        if chunk:
            self._parts.append(chunk)
            if self._on_text is not None:
                self._on_text(chunk)


class ForcedTextDecoder:
    """Greedy decoding under a grammar on one `Llama`; `spell` needs only the vocab.

        >>> [vocab.piece(t) for t in ForcedTextDecoder(vocab).spell(b"<goal>")]  # SmolLM2's vocab
        [b'<', b'goal', b'>']
    """

    def __init__(self, vocab: Vocab, llama=None):
        self.vocab = vocab
        self._llama = llama  # llama_cpp.Llama; None for a decoder that only spells
        self._probe: np.ndarray | None = None  # see _byte_tokens
        self._quick: np.ndarray | None = None  # the QUICK_BYTES tokens
        self._byte_of: dict[int, int] = {}  # single-byte token -> its byte
        self._by_piece: dict[bytes, int] | None = None  # see spell
        self.last_forced = 0  # tokens of forced text in the last `decode`

    def _byte_tokens(self) -> np.ndarray:
        """One single-byte token per byte value the vocab can spell, then every EOG token:
        the candidates that tell which next bytes a grammar allows and whether it can end."""
        if self._probe is None:
            by_byte: dict[int, int] = {}
            for token, piece in enumerate(self.vocab.pieces()):
                if len(piece) == 1 and not self.vocab.is_eog(token):
                    by_byte.setdefault(piece[0], token)
            self._byte_of = {token: byte for byte, token in by_byte.items()}
            self._probe = np.array(sorted(by_byte.values()) + sorted(self.vocab.eog_tokens()), dtype=np.int32)
        return self._probe

    def forced(self, cursor: GrammarCursor) -> tuple[bytes, bool]:
        """Advance `cursor` over the bytes the grammar forces; (those bytes, grammar finished).

        A byte is forced when it is the only byte the grammar allows next and the grammar
        cannot end there; the grammar works on bytes, so this does not depend on tokens.
        """
        probe = self._byte_tokens()
        if self._quick is None:
            by_byte = {byte: token for token, byte in self._byte_of.items()}
            self._quick = np.array([by_byte[b] for b in QUICK_BYTES if b in by_byte], dtype=np.int32)
        eog = self.vocab.eog_tokens()
        out = bytearray()
        while True:
            if len(cursor.allowed_among(self._quick)) >= 2:  # free text: skip the full probe
                return bytes(out), False
            allowed = cursor.allowed_among(probe)
            can_end = any(int(t) in eog for t in allowed)
            next_bytes = [int(t) for t in allowed if int(t) not in eog]
            if can_end and not next_bytes:
                return bytes(out), True
            if can_end or len(next_bytes) != 1:
                return bytes(out), False
            cursor.accept(next_bytes[0])
            out.append(self._byte_of[next_bytes[0]])

    def spell(self, data: bytes) -> list[int]:
        """Tokens for forced bytes: the tokenizer's split when it spells exactly these bytes;
        otherwise (a SentencePiece tokenizer adds a leading space, an unfinished UTF-8 tail)
        the longest vocab piece at each position."""
        try:
            tokens = self.vocab.tokenize(data.decode("utf-8"))
            if b"".join(self.vocab.piece(t) for t in tokens) == data:
                return tokens
        except UnicodeDecodeError:
            pass
        if self._by_piece is None:
            self._by_piece = {}
            for token, piece in enumerate(self.vocab.pieces()):
                if piece and len(piece) <= 32 and not self.vocab.is_eog(token):
                    self._by_piece.setdefault(piece, token)
        out, i = [], 0
        while i < len(data):
            for n in range(min(32, len(data) - i), 0, -1):
                token = self._by_piece.get(data[i : i + n])
                if token is not None:
                    out.append(token)
                    i += n
                    break
            else:  # every byte value has a single-byte token (see _byte_tokens)
                raise GrammarError(f"the vocab cannot spell byte {data[i]:#x}")
        return out

    def sync(self, tokens: list[int]) -> np.ndarray:
        """Make the KV cache hold `tokens` (reusing its longest cached prefix); logits after it."""
        llama = self._llama
        keep = min(Llama.longest_token_prefix(llama._input_ids[: llama.n_tokens].tolist(), tokens), len(tokens) - 1)
        llama.n_tokens = keep  # Llama's own evaluation drops the KV cells after n_tokens
        llama.eval(tokens[keep:])
        return np.ctypeslib.as_array(llama._ctx.get_logits(), shape=(llama.n_vocab(),))

    @staticmethod
    def _best_allowed(cursor: GrammarCursor, logits: np.ndarray) -> int:
        """The most likely token the grammar allows (ties: lower id), checked best-first in chunks."""
        top = np.argpartition(-logits, TOP_CANDIDATES)[:TOP_CANDIDATES]
        allowed = cursor.allowed_among(top[np.argsort(-logits[top], kind="stable")].astype(np.int32))
        if len(allowed):
            return int(allowed[0])
        order = np.argsort(-logits, kind="stable").astype(np.int32)  # the grammar wants something unlikely
        for i in range(TOP_CANDIDATES, len(order), RANKING_CHUNK):
            allowed = cursor.allowed_among(order[i : i + RANKING_CHUNK])
            if len(allowed):
                return int(allowed[0])
        # cannot happen with a validated grammar; never accept blindly
        raise GrammarError("no token of the vocab continues the grammar here")

    @staticmethod
    def _chain(tokens: np.ndarray, logits: np.ndarray, temperature: float) -> tuple[np.ndarray, np.ndarray]:
        """llama.cpp's default chain on candidates sorted by logit: top-k, top-p, min-p, then
        temperature; (candidates kept, their probabilities)."""
        tokens, x = tokens[:TOP_K], logits[:TOP_K].astype(np.float64)
        p = np.exp(x - x[0])
        p /= p.sum()
        keep = max(1, int(np.searchsorted(np.cumsum(p), TOP_P) + 1))  # smallest set reaching TOP_P
        keep = min(keep, max(1, int((p >= MIN_P * p[0]).sum())))
        tokens, x = tokens[:keep], x[:keep] / temperature
        q = np.exp(x - x[0])
        return tokens, q / q.sum()

    def _sample_allowed(self, cursor: GrammarCursor, logits: np.ndarray, temperature: float,
                        rng: np.random.Generator) -> int:
        """Sample from the model's chain; keep the token if the grammar allows it, else sample
        again from the chain over the allowed tokens only."""
        top = np.argpartition(-logits, TOP_K)[:TOP_K]
        top = top[np.argsort(-logits[top], kind="stable")].astype(np.int32)
        tokens, probs = self._chain(top, logits[top], temperature)
        token = int(tokens[rng.choice(len(tokens), p=probs)])
        if len(cursor.allowed_among(np.array([token], dtype=np.int32))):
            return token
        wide = np.argpartition(-logits, RANKING_CHUNK)[:RANKING_CHUNK]  # the best 1024, sorted: no full sort
        candidates = cursor.allowed_among(wide[np.argsort(-logits[wide], kind="stable")].astype(np.int32))
        if len(candidates) < TOP_K:  # the grammar wants unlikely tokens: the whole ranking, in chunks
            order = np.argsort(-logits, kind="stable").astype(np.int32)
            allowed: list[np.ndarray] = []
            for i in range(0, len(order), RANKING_CHUNK):  # the allowed tokens, best first, until TOP_K of them
                allowed.append(cursor.allowed_among(order[i : i + RANKING_CHUNK]))
                if sum(map(len, allowed)) >= TOP_K:
                    break
            candidates = np.concatenate(allowed)
        if not len(candidates):
            raise GrammarError("no token of the vocab continues the grammar here")
        tokens, probs = self._chain(candidates, logits[candidates], temperature)
        return int(tokens[rng.choice(len(tokens), p=probs)])

    def decode(self, prompt_tokens: list[int], grammar: str, max_tokens: int, stream: TextStream,
               temperature: float = 0.0, seed: int = 0) -> tuple[int, str]:
        """Decoding under `grammar` (greedy at temperature 0, else sampled with `seed`), writing
        to `stream`; (tokens produced, stop reason).

        e.g. 'root ::= "<a>" ("yes" | "no") "</a>"': "<a>" unasked, one model call for yes/no, "</a>" unasked, "stop".
        """
        rng = np.random.default_rng(seed) if temperature > 0 else None
        seq = list(prompt_tokens)
        n_ctx = self._llama.n_ctx()
        self.last_forced = 0

        def produced() -> int:
            return len(seq) - len(prompt_tokens)

        with GrammarCursor(self.vocab, grammar) as cursor:
            while produced() < max_tokens:
                forced, finished = self.forced(cursor)
                if forced:
                    spelled = self.spell(forced)
                    room = max_tokens - produced()
                    if len(spelled) > room:  # cut off inside forced text, on a token boundary
                        seq += spelled[:room]
                        stream.write(b"".join(self.vocab.piece(t, special=True) for t in spelled[:room]))
                        break
                    stream.write(forced)
                    seq += spelled
                    self.last_forced += len(spelled)
                if finished:
                    return produced(), "stop"
                if produced() >= max_tokens or len(seq) >= n_ctx:
                    break
                logits = self.sync(seq)
                token = (self._best_allowed(cursor, logits) if rng is None
                         else self._sample_allowed(cursor, logits, temperature, rng))
                if self.vocab.is_eog(token):
                    return produced(), "stop"
                cursor.accept(token)
                seq.append(token)
                stream.write(self.vocab.piece(token, special=True))
        return produced(), "length"
