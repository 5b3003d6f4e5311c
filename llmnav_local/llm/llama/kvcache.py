"""A persistent prompt cache: the KV state of a prompt prefix (the system prompt), saved to disk
with llama.cpp's own `llama_state_save_file` and loaded in later processes with
`llama_state_load_file`, so a fresh process skips evaluating text an earlier one already did.

One entry = `<key>.kv` (llama.cpp's state file: its magic, the tokens, the state) and
`<key>.json` (what the key was made of, the file's size and sha256). The key covers everything
that changes the state: the model file's identity (real path, size, modification time, hashes of
its first and last MiB), n_ctx, n_batch, the context's sequences, the llama-cpp-python version and the exact tokens.

A corrupt, truncated or mismatched entry is deleted and recomputed (said with --verbose), never
loaded; a failed load leaves the context empty, never half-filled. Entries are evicted least
recently used first once the folder outgrows its bound.

Folder: `--cache-dir`, else $LLMNAV_LOCAL_KV_DIR, else ~/.cache/llmnav-local/kv.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from llmnav_local.llm.llama.logs import llama_cpp

ENV_DIR = "LLMNAV_LOCAL_KV_DIR"
ENV_MAX = "LLMNAV_LOCAL_KV_MAX_MB"
DEFAULT_MAX_BYTES = 2 * 1024**3
FORMAT = 1  # of the .json side file
_EDGE = 1024 * 1024  # bytes hashed at each end of the model file


def default_dir() -> Path:
    return Path(os.environ.get(ENV_DIR) or Path.home() / ".cache" / "llmnav-local" / "kv").expanduser()


def default_max_bytes() -> int:
    try:
        return int(float(os.environ[ENV_MAX]) * 1024**2) if os.environ.get(ENV_MAX) else DEFAULT_MAX_BYTES
    except ValueError:
        return DEFAULT_MAX_BYTES


def model_identity(path: Path) -> dict:
    """Cheap but specific: a changed or replaced file gets another identity."""
    real = Path(path).resolve()
    st = real.stat()
    edges = hashlib.sha256()
    with open(real, "rb") as fh:
        edges.update(fh.read(_EDGE))
        if st.st_size > 2 * _EDGE:
            fh.seek(-_EDGE, os.SEEK_END)
            edges.update(fh.read(_EDGE))
    return {"model": str(real), "size": st.st_size, "mtime_ns": st.st_mtime_ns, "edges": edges.hexdigest()[:32]}


@dataclass
class Entry:
    key: str
    meta: dict
    bytes: int
    last_used: float

    @property
    def model(self) -> str:
        return Path(self.meta.get("identity", {}).get("model", "?")).name

    @property
    def n_tokens(self) -> int:
        return int(self.meta.get("n_tokens", 0))


class PromptCache:
    """Save and load the KV state of token prefixes for one llama_cpp.Llama."""

    def __init__(self, directory: Path | str | None = None, max_bytes: int | None = None, verbose: bool = False):
        self.dir = Path(directory).expanduser() if directory else default_dir()
        self.max_bytes = default_max_bytes() if max_bytes is None else max_bytes
        self.verbose = verbose
        self.notes: list[str] = []  # what happened, for --verbose and --profile

    def _note(self, text: str) -> None:
        self.notes.append(text)
        if self.verbose:
            print(f"[kv-cache] {text}", file=sys.stderr)

    # -- keys ---------------------------------------------------------------------------------

    @staticmethod
    def key_fields(identity: dict, llama, tokens: Sequence[int]) -> dict:
        return {
            "format": FORMAT,
            "identity": identity,
            "n_ctx": llama.n_ctx(),
            "n_batch": llama.n_batch,
            "n_seq_max": int(llama.context_params.n_seq_max),
            "llama_cpp_python": getattr(llama_cpp, "__version__", "?"),
            "tokens_sha256": hashlib.sha256(",".join(map(str, tokens)).encode()).hexdigest(),
            "n_tokens": len(tokens),
        }

    @staticmethod
    def key_of(fields: dict) -> str:
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:40]

    def _paths(self, key: str) -> tuple[Path, Path]:
        return self.dir / f"{key}.kv", self.dir / f"{key}.json"

    # -- load / save --------------------------------------------------------------------------

    def load(self, llama, fields: dict, tokens: Sequence[int]) -> bool:
        """Fill the (empty) context with the saved state of `tokens`; False (and an empty
        context) when there is no valid entry."""
        key = self.key_of(fields)
        kv, side = self._paths(key)
        if not kv.exists() and not side.exists():
            self._note(f"miss: no entry for {len(tokens)} tokens ({key[:12]})")
            return False
        problem = self._check(kv, side, fields)
        if problem is None:
            problem = self._load_state(llama, kv, tokens)
        if problem is not None:
            self._note(f"entry {key[:12]} unusable ({problem}); recomputing it")
            self._drop(key)
            empty_context(llama)
            return False
        now = time.time()
        os.utime(kv, (now, now))  # least recently used goes first
        self._note(f"hit: loaded {len(tokens)} tokens from {kv}")
        return True

    def _check(self, kv: Path, side: Path, fields: dict) -> str | None:
        try:
            meta = json.loads(side.read_text())
        except (OSError, ValueError) as exc:
            return f"side file unreadable: {exc}"
        if not isinstance(meta, dict) or {k: meta.get(k) for k in fields} != fields:
            return "made for another model, context or prompt"
        try:
            size = kv.stat().st_size
        except OSError as exc:
            return f"state file missing: {exc}"
        if size != meta.get("bytes"):
            return f"state file has {size} bytes, {meta.get('bytes')} were written"
        if _sha256(kv) != meta.get("sha256"):
            return "state file checksum differs"
        return None

    @staticmethod
    def _load_state(llama, kv: Path, tokens: Sequence[int]) -> str | None:
        n = len(tokens)
        out = (llama_cpp.llama_token * max(n, 1))()
        n_out = ctypes.c_size_t(0)
        ok = llama_cpp.llama_state_load_file(llama._ctx.ctx, str(kv).encode(), out, n, ctypes.byref(n_out))
        if not ok:
            return "llama.cpp refused the state file"
        if n_out.value != n or list(out[:n]) != list(tokens):
            return "state file holds other tokens"
        llama.input_ids[:n] = tokens
        llama.n_tokens = n
        llama._requires_eval = True  # logits of the last token are not trusted: it is evaluated again if needed
        return None

    def save(self, llama, fields: dict, tokens: Sequence[int]) -> Path | None:
        """Save the context's state, which must hold exactly `tokens`; None when it cannot be written."""
        key = self.key_of(fields)
        kv, side = self._paths(key)
        tmp = kv.with_suffix(f".tmp{os.getpid()}")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            arr = (llama_cpp.llama_token * len(tokens))(*tokens)
            if not llama_cpp.llama_state_save_file(llama._ctx.ctx, str(tmp).encode(), arr, len(tokens)):
                raise OSError("llama_state_save_file failed")
            meta = dict(fields, bytes=tmp.stat().st_size, sha256=_sha256(tmp), created=time.time())
            os.replace(tmp, kv)
            side.write_text(json.dumps(meta, indent=1))
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            self._note(f"cannot save to {self.dir}: {exc}")
            return None
        self._note(f"saved {len(tokens)} tokens to {kv} ({meta['bytes'] / 1e6:.1f} MB)")
        self.evict(keep=key)
        return kv

    # -- housekeeping -------------------------------------------------------------------------

    def entries(self) -> list[Entry]:
        """Every entry, most recently used first (unreadable side files count with empty meta)."""
        if not self.dir.is_dir():
            return []
        out = []
        for kv in self.dir.glob("*.kv"):
            side = kv.with_suffix(".json")
            try:
                meta = json.loads(side.read_text())
                meta = meta if isinstance(meta, dict) else {}
            except (OSError, ValueError):
                meta = {}
            try:
                st = kv.stat()
                extra = side.stat().st_size if side.exists() else 0
            except OSError:
                continue
            out.append(Entry(kv.stem, meta, st.st_size + extra, st.st_mtime))
        return sorted(out, key=lambda e: -e.last_used)

    def evict(self, keep: str | None = None) -> list[str]:
        """Drop least recently used entries until the folder fits `max_bytes`."""
        dropped, total = [], 0
        for entry in self.entries():
            total += entry.bytes
            if total > self.max_bytes and entry.key != keep:
                self._drop(entry.key)
                dropped.append(entry.key)
                total -= entry.bytes
        if dropped:
            self._note(f"evicted {len(dropped)} entries (bound {self.max_bytes / 1e6:.0f} MB)")
        return dropped

    def clear(self) -> int:
        entries = self.entries()
        for entry in entries:
            self._drop(entry.key)
        for stray in self.dir.glob("*.tmp*") if self.dir.is_dir() else []:
            stray.unlink(missing_ok=True)
        return len(entries)

    def _drop(self, key: str) -> None:
        for path in self._paths(key):
            try:
                path.unlink(missing_ok=True)
            except OSError:
                pass


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def empty_context(llama) -> None:
    llama._ctx.kv_cache_clear()
    llama.n_tokens = 0
    llama._requires_eval = True
