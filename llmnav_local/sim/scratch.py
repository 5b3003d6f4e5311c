"""Scratch files of the motion model (PyBullet `.bullet` state files): one folder per process,
`<tmp>/llmnav-local-scratch-<pid>`, removed when the process exits; folders left by killed
processes are swept when a new one is made."""
from __future__ import annotations

import atexit
import multiprocessing.util
import os
import shutil
import tempfile

SCRATCH_PREFIX = "llmnav-local-scratch-"

_SCRATCH: tuple[int, str] | None = None  # (pid, folder) of this process


def scratch_dir() -> str:
    """This process's folder for the model's .bullet state files, `<tmp>/llmnav-local-scratch-<pid>`
    (files in it are removed as soon as they are read, the folder when the process exits).

    A process killed by a signal leaves its folder behind, so making the folder also removes
    those of processes that no longer run (the bench's workers are stopped that way)."""
    global _SCRATCH
    if _SCRATCH is not None and _SCRATCH[0] == os.getpid() and os.path.isdir(_SCRATCH[1]):
        return _SCRATCH[1]
    tmp = tempfile.gettempdir()
    for name in os.listdir(tmp):
        if name.startswith(SCRATCH_PREFIX) and name[len(SCRATCH_PREFIX):].isdigit():
            pid = int(name[len(SCRATCH_PREFIX):])
            if pid != os.getpid() and not _alive(pid):
                shutil.rmtree(os.path.join(tmp, name), ignore_errors=True)
    path = os.path.join(tmp, f"{SCRATCH_PREFIX}{os.getpid()}")
    os.makedirs(path, mode=0o700, exist_ok=True)
    if os.stat(path).st_uid != os.getuid():  # another user's (the same pid on a shared /tmp)
        path = tempfile.mkdtemp(prefix=SCRATCH_PREFIX)
    _SCRATCH = (os.getpid(), path)
    atexit.register(shutil.rmtree, path, True)
    # a multiprocessing worker ends with os._exit, which skips atexit: its own finalizers run
    multiprocessing.util.Finalize(None, shutil.rmtree, args=(path, True), exitpriority=0)
    return path


def scratch_file(name: str) -> str:
    """A path in this process's scratch folder."""
    return os.path.join(scratch_dir(), name)


def scratch_subdir(prefix: str) -> str:
    """A new folder inside this process's scratch folder (the caller removes it)."""
    return tempfile.mkdtemp(prefix=prefix, dir=scratch_dir())


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # someone else's process: alive
        return True
    return True
