"""Output paths, checked before any work: a folder that can be made and written, a file that is
not a folder and not a previous run's file, and unique names so no run overwrites another's."""
from __future__ import annotations

import os
import time
from pathlib import Path

from llmnav_local.errors import UserError
from llmnav_local.fileio import fs_cause


CHECKED: list[Path] = []  # the output folders of this command, named by an error that names no file


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_out_dir(path: Path, flag: str = "--out") -> Path:
    """Make the output folder now (before any work); a file in the way or no permission is a UserError."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise UserError(f"{flag} {path} is a file, not a folder; name a folder (it is made if missing)")
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{flag} {path}: cannot make the folder ({fs_cause(exc, path) or _reason(exc)})") from None
    except ValueError as exc:  # a NUL byte
        raise UserError(f"{flag} {path!r}: not a usable path ({exc})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        why = "a read-only file system" if _read_only(path) else "no permission"
        raise UserError(f"{flag} {path}: the folder is not writable ({why})")
    if path not in CHECKED:
        CHECKED.append(path)
    return path


def _read_only(path: Path) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def check_new_file(path: Path, flag: str) -> Path:
    """A file the command will write: not a folder, not an existing file (never overwritten), its folder writable."""
    path = Path(path)
    try:
        if path.is_dir():
            raise UserError(f"{flag} {path} is a folder; name a file to write")
        if path.exists() or path.is_symlink():
            raise UserError(f"{flag} {path} already exists; it is not overwritten: name a new file")
    except OSError as exc:
        raise UserError(f"{flag} {path}: not a usable path ({_reason(exc)})") from None
    check_out_dir(path.parent, f"{flag} folder")
    return path


def unique_path(folder: Path, stem: str, suffix: str) -> Path:
    """`folder/stem_YYYYmmdd-HHMMSS<suffix>`, with `_2`, `_3` ... added while such a file exists."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(folder) / f"{stem}_{stamp}"
    path, n = base.with_name(base.name + suffix), 1
    while path.exists() or path.is_symlink():
        n += 1
        path = base.with_name(f"{base.name}_{n}{suffix}")
    return path
