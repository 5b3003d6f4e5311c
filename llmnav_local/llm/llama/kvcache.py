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
from pathlib import Path
from typing import Sequence

from llmnav_local.llm.llama.contexts import empty_context  # noqa: F401 - also imported from here
from llmnav_local.llm.llama.kvfiles import Entry, model_identity, on_read_only, raise_from_disk, sha256, unlink  # noqa: F401 - model_identity: imported from here
from llmnav_local.llm.llama.logs import llama_cpp

from llmnav_local.llm.config import KV_DIR_ENV as ENV_DIR, KV_MAX_ENV as ENV_MAX, DEFAULT_KV_MAX_BYTES as DEFAULT_MAX_BYTES
from llmnav_local.llm.config import kv_max_bytes_from_env
from llmnav_local.fileio import FileLock, fs_cause, pid_alive, warn, write_atomic

LOCK_WAIT_S = 30.0  # a load waits this long for another process saving the same entry, then computes it
FORMAT = 1  # of the .json side file
SCORES_DIR = "scores"  # calibration scores (a few hundred bytes each), beside the entries


def default_dir() -> Path:
    return Path(os.environ.get(ENV_DIR) or Path.home() / ".cache" / "llmnav-local" / "kv").expanduser()


def default_max_bytes() -> int:
    """$LLMNAV_LOCAL_KV_MAX_MB in bytes (unset: 2048 MB); a value that is not a number >= 0 is a
    UserError (cli.env checks it before anything starts)."""
    return kv_max_bytes_from_env()


class PromptCache:
    """Save and load the KV state of token prefixes for one llama_cpp.Llama."""

    def __init__(self, directory: Path | str | None = None, max_bytes: int | None = None, verbose: bool = False):
        self.dir = Path(directory).expanduser() if directory else default_dir()
        self.max_bytes = default_max_bytes() if max_bytes is None else max_bytes
        self.verbose = verbose
        self.notes: list[str] = []  # what happened, for --verbose and --profile
        self.off: str | None = None  # why the cache is not used (said once, as a warning); None: in use
        self.read_only = False  # entries are loaded, none saved (a read-only or full folder)
        self._check_folder()

    def _check_folder(self) -> None:
        """A folder that is a file, or cannot be made: the cache is off for this process, said once."""
        try:
            if self.dir.exists() and not self.dir.is_dir():
                return self._disable(f"{self.dir} is a file, not a folder")
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return self._disable(fs_cause(exc, self.dir) or f"{self.dir}: {exc.strerror or exc}")
        if not os.access(self.dir, os.W_OK | os.X_OK):
            self._read_only(f"{self.dir} is on a read-only file system" if on_read_only(self.dir)
                            else f"no permission to write in {self.dir}")

    def _disable(self, why: str) -> None:
        if self.off is None:
            self.off = why
            warn(f"the KV prompt cache cannot be used ({why}); going on without it (the system prompt is "
                 "evaluated in this process, as with --no-cache)")
        self._note(f"off: {why}")

    def _read_only(self, why: str) -> None:
        if not self.read_only and self.off is None:
            self.read_only = True
            warn(f"the KV prompt cache cannot be written ({why}); its entries are still read, no new ones saved")
        self._note(f"read-only: {why}")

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

    def has(self, fields: dict) -> bool:
        """An entry for these fields is on disk, or being written (not checked: `load` checks it)."""
        if self.off is not None:
            return False
        key = self.key_of(fields)
        kv, side = self._paths(key)
        try:
            found = kv.exists() or side.exists() or self._lock_path(key).exists()
        except OSError:
            return True  # let `load` meet the error and say it
        if not found:
            self._note(f"miss: no entry for {fields.get('n_tokens')} tokens ({key[:12]})")
        return found

    def load(self, llama, fields: dict, tokens: Sequence[int]) -> bool:
        """Fill the (empty) context with the saved state of `tokens`; False (and an empty
        context) when there is no valid entry. An entry another process is writing is waited for
        (LOCK_WAIT_S), never read half-written; a folder that cannot be read turns the cache off."""
        if self.off is not None:
            return False
        key = self.key_of(fields)
        kv, side = self._paths(key)
        try:
            if not kv.exists() and not side.exists() and not self._lock_path(key).exists():
                self._note(f"miss: no entry for {len(tokens)} tokens ({key[:12]})")
                return False
            with FileLock(self._lock_path(key), shared=True, wait_s=LOCK_WAIT_S) as lock:
                if not lock.held:
                    self._note(f"entry {key[:12]} is being written by another process; computing it here")
                    return False
                if not kv.exists() and not side.exists():
                    self._note(f"miss: no entry for {len(tokens)} tokens ({key[:12]})")
                    return False
                problem = self._check(kv, side, fields)
                if problem is None:
                    problem = self._load_state(llama, kv, tokens)
                if problem is not None:
                    self._note(f"entry {key[:12]} unusable ({problem}); recomputing it")
                    if lock.upgrade():  # no other process reads or writes it now
                        self._drop(key)
                    empty_context(llama)
                    return False
            now = time.time()
            try:
                os.utime(kv, (now, now))  # least recently used goes first
            except OSError:
                pass  # a read-only folder: the entry still loads
        except OSError as exc:
            empty_context(llama)
            self._disable(fs_cause(exc, self.dir) or f"{self.dir}: {exc.strerror or exc}")
            return False
        self._note(f"hit: loaded {len(tokens)} tokens from {kv}")
        return True

    def _lock_path(self, key: str) -> Path:
        return self.dir / f"{key}.lock"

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
        if sha256(kv) != meta.get("sha256"):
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
        """Save the context's state, which must hold exactly `tokens`; None when it is not written
        (the cache off or read-only, the disk full: one warning; another process writing the same
        entry: skipped, that one's is as good). Both files are written under temporary names and
        renamed, under the entry's lock, so a reader never sees half an entry."""
        if self.off is not None or self.read_only:
            return None
        key = self.key_of(fields)
        kv, side = self._paths(key)
        tmp = kv.with_suffix(f".tmp{os.getpid()}")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            with FileLock(self._lock_path(key), shared=False, wait_s=0) as lock:
                if not lock.held:
                    self._note(f"entry {key[:12]} is being saved by another process; not saved here")
                    return None
                if kv.exists() and self._check(kv, side, fields) is None:
                    self._note(f"entry {key[:12]} was saved by another process meanwhile")
                    return kv
                arr = (llama_cpp.llama_token * len(tokens))(*tokens)
                try:
                    if not llama_cpp.llama_state_save_file(llama._ctx.ctx, str(tmp).encode(), arr, len(tokens)):
                        raise_from_disk(tmp)
                    meta = dict(fields, bytes=tmp.stat().st_size, sha256=sha256(tmp), created=time.time())
                    side.unlink(missing_ok=True)  # no side file: a reader sees no entry, never a stale pair
                    os.replace(tmp, kv)
                    write_atomic(side, json.dumps(meta, indent=1))
                except OSError:
                    self._drop(key)  # under the lock: nothing half-made is left
                    raise
        except OSError as exc:
            unlink(tmp)
            if self.dir.exists() and not self.dir.is_dir():  # replaced by a file while in use
                self._disable(f"{self.dir} is a file, not a folder")
            else:
                self._read_only(fs_cause(exc, self.dir) or f"{self.dir}: {exc.strerror or exc}")
            return None
        self._note(f"saved {len(tokens)} tokens to {kv} ({meta['bytes'] / 1e6:.1f} MB)")
        try:
            self.evict(keep=key)
        except OSError as exc:
            self._note(f"eviction skipped: {exc}")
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
        """Drop least recently used entries until the folder fits `max_bytes` (not one another
        process is reading or writing now), and the temporary files of processes that died mid-save."""
        self._sweep()
        dropped, total = [], 0
        for entry in self.entries():
            total += entry.bytes
            if total > self.max_bytes and entry.key != keep:
                with FileLock(self._lock_path(entry.key), shared=False, wait_s=0) as lock:
                    if not lock.held:
                        continue
                    self._drop(entry.key)
                dropped.append(entry.key)
                total -= entry.bytes
        if dropped:
            self._note(f"evicted {len(dropped)} entries (bound {self.max_bytes / 1e6:.0f} MB)")
        return dropped

    # -- option scores that depend on no instruction (the meaning step's calibration) --------

    def _scores_path(self, fields: dict) -> Path:
        return self.dir / SCORES_DIR / f"{self.key_of(fields)}.json"

    def load_scores(self, fields: dict, n: int) -> list[float] | None:
        """The `n` scores saved for these fields, or None (no file, another key, a damaged file:
        computed again and the file replaced; never an error)."""
        if self.off is not None:
            return None
        path = self._scores_path(fields)
        try:
            meta = json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            self._note(f"scores {path.name} unreadable ({exc}); computing them")
            return None
        scores = meta.get("scores") if isinstance(meta, dict) else None
        if ({k: meta.get(k) for k in fields} != fields or not isinstance(scores, list) or len(scores) != n
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in scores)):
            self._note(f"scores {path.name} made for another prompt or damaged; computing them")
            return None
        return [float(v) for v in scores]

    def save_scores(self, fields: dict, scores: list[float]) -> None:
        if self.off is not None or self.read_only:
            return
        path = self._scores_path(fields)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, json.dumps(dict(fields, scores=scores)))
        except OSError as exc:
            self._read_only(fs_cause(exc, self.dir) or f"{self.dir}: {exc.strerror or exc}")

    def clear(self) -> int:
        entries = self.entries()
        for entry in entries:
            self._drop(entry.key)
        scores = self.dir / SCORES_DIR
        for f in scores.glob("*.json") if scores.is_dir() else []:
            unlink(f)
        for stray in [*self.dir.glob("*.tmp*"), *self.dir.glob("*.lock")] if self.dir.is_dir() else []:
            stray.unlink(missing_ok=True)
        return len(entries)

    def _sweep(self) -> None:
        """Remove `<key>.tmp<pid>` files whose process is gone (a kill during a save)."""
        for stray in self.dir.glob("*.tmp*"):
            pid = stray.suffix[len(".tmp"):]
            if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)):
                unlink(stray)

    def _drop(self, key: str) -> None:
        for path in self._paths(key):
            unlink(path)


