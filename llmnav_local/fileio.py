"""Files that two processes or a full disk cannot spoil: one writer per folder, whole lines, whole
files, and the file system's errors said as what they are (the user's disk, not our bug).

    with FolderLock(out, what="bench", advice="wait for it or choose another --out"):
        with open(out / "records.jsonl", "ab", buffering=0) as f:
            append_whole(f, b'{"key": "a"}\\n')   # all of the line or none of it

The lock is `fcntl.flock` on a lock file in the folder: the OS drops it when the holder dies, so a
killed run never blocks the next one. The file holds the holder's pid and start time, for the
message a second process gets; it is removed on a clean release, so a lock file found with a note
in it is the trace of a holder that died (said once, as a warning, when the lock is taken over).
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import sys
import time
from pathlib import Path

from llmnav_local.errors import UserError

# errors of the file system or the machine, never of the program: said plainly, no "bug" line
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG}
FS_ERRNOS = _WRITE_ERRNOS | {errno.EACCES, errno.EPERM, errno.EIO, errno.EMFILE, errno.ENFILE,
                             errno.ENAMETOOLONG, errno.ENOTDIR, errno.EISDIR, errno.ELOOP, errno.ESTALE}


def fs_cause(exc: OSError, path: Path | str | None = None) -> str | None:
    """Plain words for what the file system refused (`the disk holding runs is full`), or None
    when `exc` is not a file-system condition."""
    code = getattr(exc, "errno", None)
    if code not in FS_ERRNOS:
        return None
    where = Path(path if path is not None else exc.filename or ".")
    folder = where.parent if where.suffix or not where.is_dir() else where
    return {
        errno.ENOSPC: f"the disk holding {folder} is full",
        errno.EDQUOT: f"the disk quota for {folder} is used up",
        errno.EFBIG: f"{where} would be larger than its file system allows",
        errno.EROFS: f"{folder} is on a read-only file system",
        errno.EACCES: f"no permission to write in {folder}",
        errno.EPERM: f"the operation on {where} is not permitted",
        errno.EIO: f"the disk holding {folder} reported an input/output error",
        errno.EMFILE: "too many open files in this process (raise `ulimit -n`)",
        errno.ENFILE: "too many open files on this machine",
        errno.ENAMETOOLONG: f"the name {where} is too long for its file system",
        errno.ENOTDIR: f"a part of {where} is a file, not a folder",
        errno.EISDIR: f"{where} is a folder, not a file",
        errno.ELOOP: f"{where} goes through too many symbolic links",
        errno.ESTALE: f"{where} is on a network file system that lost it (stale handle)",
    }[code]


class DiskError(UserError):
    """An output the file system would not take: the path, the cause, and what was kept."""

    def __init__(self, path: Path | str, cause: str, kept: str = "", verb: str = "write"):
        self.path, self.cause, self.kept = Path(path), cause, kept
        super().__init__(f"cannot {verb} {path}: {cause}" + (f"; {kept}" if kept else ""))


def disk_error(exc: BaseException, path: Path | str | None = None, kept: str = "") -> DiskError | None:
    """A DiskError for a file-system OSError (path: exc.filename unless given), else None."""
    if not isinstance(exc, OSError):
        return None
    where = path if path is not None else exc.filename
    cause = fs_cause(exc, where)
    if cause is None:
        return None
    verb = "write" if exc.errno in _WRITE_ERRNOS else "use"
    return DiskError(where if where is not None else "an output", cause, kept, verb)


def warn(text: str) -> None:
    """One `warning:` line on stderr (the run goes on)."""
    print(f"warning: {text}", file=sys.stderr, flush=True)


# --- whole writes -----------------------------------------------------------------------------

def append_whole(f, data: bytes) -> None:
    """Append `data` (one or more whole lines) to the unbuffered binary file `f`, all of it or none:
    a short write, a full disk or an interrupt cuts the file back to where it was."""
    end = f.seek(0, os.SEEK_END)
    try:
        view = memoryview(data)
        while view:
            n = f.write(view)
            view = view[n:]
    except BaseException:
        try:
            f.truncate(end)
        except OSError:
            pass  # cut again by the next reader (read_records drops a partial last line)
        raise


def write_atomic(path: Path, data: bytes | str) -> Path:
    """Write a whole file under a temporary name, then rename it onto `path`: a reader sees the
    old file or the new one, never a part. An OSError names `path`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with writing(path):
            with open(tmp, "wb") as f:
                f.write(data.encode("utf-8") if isinstance(data, str) else data)
            os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


@contextlib.contextmanager
def writing(path: Path | str):
    """Around the writing of `path`: an OSError that names no file (a full disk found when the
    file is closed) names it, and what was written of it is removed (no half file is left)."""
    try:
        yield
    except OSError as exc:
        if exc.filename is None:
            exc.filename = str(path)
        try:
            Path(path).unlink(missing_ok=True)
        except OSError:
            pass
        raise


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return pid > 0
    return True


# --- one writer per folder ----------------------------------------------------------------------

_HELD: dict[str, list] = {}  # lock file -> [fd, depth]: a process may take its own lock again


class Busy(UserError):
    """The folder is another process's now."""


class FolderLock:
    """An exclusive, non-blocking lock on `folder` for one kind of writer (`what`).

    A second process gets `Busy`: "<folder> is being written by another <what> (pid N, started
    ...); <advice>", and nothing in the folder is changed. Taking the lock this process already
    holds is a no-op (nested `with`)."""

    def __init__(self, folder: Path | str, what: str = "bench", advice: str = "wait for it or choose another --out",
                 name: str | None = None, subject: str | None = None):
        self.folder = Path(folder)
        self.path = self.folder / (name or f".{what.split()[0]}.lock")
        self.what, self.advice = what, advice
        self.subject = subject or str(self.folder)
        self.took_over: dict | None = None  # the dead holder's pid and start, when its lock was taken over

    def __enter__(self) -> "FolderLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> None:
        key = str(self.path.resolve())
        if key in _HELD:
            _HELD[key][1] += 1
            return
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise disk_error(exc, self.path) or exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd, tries=10)
                os.close(fd)
                raise Busy(f"{self.subject} is being written by another {self.what} ({_describe(holder)}); "
                           f"{self.advice}") from None
            except BaseException:
                os.close(fd)
                raise
            if _same_file(fd, self.path):
                break
            os.close(fd)  # a holder removed that file as it released it: lock the one there now
        left = _read_holder(fd)
        if left is not None and left.get("pid") != os.getpid():
            self.took_over = left
            warn(f"{self.subject}: took over the lock of a {self.what} that ended without releasing it "
                 f"({_describe(left)}); its finished work is kept")
        me = {"pid": os.getpid(), "started": time.strftime("%Y-%m-%d %H:%M:%S"), "argv": sys.argv[:8]}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(me).encode(), 0)
        except OSError:
            pass  # a full disk: the lock holds all the same, only the message of a second process is poorer
        _HELD[key] = [fd, 1]

    def release(self) -> None:
        """Remove the lock file, then drop the lock (a file left behind, with its note, is the
        trace of a holder that died)."""
        key = str(self.path.resolve())
        held = _HELD.get(key)
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del _HELD[key]
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            try:
                os.ftruncate(held[0], 0)  # cannot remove it: empty means released on purpose
            except OSError:
                pass
        os.close(held[0])  # drops the flock


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _read_holder(fd: int, tries: int = 1) -> dict | None:
    """The holder's note in the lock file, None when it is empty (a busy lock is retried a moment:
    its holder writes the note just after locking)."""
    for i in range(tries):
        try:
            raw = os.pread(fd, 4096, 0)
        except OSError:
            return None
        if raw.strip():
            try:
                data = json.loads(raw)
                return data if isinstance(data, dict) else {}
            except ValueError:
                return {}
        if i + 1 < tries:
            time.sleep(0.05)
    return None


def _describe(holder: dict | None) -> str:
    if not holder:
        return "pid unknown"
    return f"pid {holder.get('pid', '?')}, started {holder.get('started', '?')}"


class FileLock:
    """flock on a lock file (one KV cache entry's): shared to read, exclusive to write; `held` says
    whether it was got within `wait_s`. Where the lock file cannot be made (a read-only folder) a
    shared lock is held without it: nobody can write there either."""

    def __init__(self, path: Path, shared: bool, wait_s: float):
        self.path, self.shared, self.wait_s = path, shared, wait_s
        self.fd: int | None = None
        self.held = False

    def __enter__(self) -> "FileLock":
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError:
            if not self.shared:
                raise
            try:
                self.fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
            except OSError:
                self.held = True  # no lock file and none can be made: nobody writes here either
                return self
        mode = fcntl.LOCK_SH if self.shared else fcntl.LOCK_EX
        deadline = time.monotonic() + self.wait_s
        while True:
            try:
                fcntl.flock(self.fd, mode | fcntl.LOCK_NB)
                self.held = True
                return self
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    return self
                time.sleep(0.05)

    def upgrade(self) -> bool:
        """Shared -> exclusive, if no other process holds it now."""
        if self.fd is None:
            return True
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError:
            return False

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
