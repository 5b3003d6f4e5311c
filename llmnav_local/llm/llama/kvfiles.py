"""The files of the KV prompt cache (`kvcache.PromptCache`): a model file's identity, an entry as
listed, and the file-system helpers that turn an OS failure into the cache's own reaction."""
from __future__ import annotations

import errno
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

_EDGE = 1024 * 1024  # bytes hashed at each end of the model file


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


def unlink(path: Path) -> None:
    """Remove a file if it is there; a folder that is gone or became a file is no error here."""
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def on_read_only(path: Path) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def raise_from_disk(path: Path) -> None:
    """llama_state_save_file says only "failed": ask the file system why (a full disk, mostly)."""
    try:
        st = os.statvfs(path.parent)
        full = st.f_bavail * st.f_frsize < 1 << 20
    except OSError:
        full = False
    if full:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    raise OSError(errno.EIO, "llama_state_save_file failed", str(path))
