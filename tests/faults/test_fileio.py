"""fileio's pieces on their own: a record appended whole or not at all, a whole-file write that
leaves nothing behind, and the file system's errors in plain words."""
import errno

import pytest

from llmnav_local.fileio import DiskError, append_whole, disk_error, write_atomic


class HalfThenFull:
    """An unbuffered file whose disk takes half of the next write, then no byte more."""

    def __init__(self, path):
        self.f = open(path, "r+b", buffering=0)
        self.full = False

    def seek(self, *a):
        return self.f.seek(*a)

    def truncate(self, n):
        return self.f.truncate(n)

    def write(self, data):
        if self.full:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.full = True
        return self.f.write(bytes(data[: len(data) // 2]))


def test_a_record_is_appended_whole_or_not_at_all(tmp_path):
    path = tmp_path / "records.jsonl"
    path.write_bytes(b'{"key": "a"}\n')
    f = HalfThenFull(path)
    with pytest.raises(OSError) as info:
        append_whole(f, b'{"key": "b", "long": "' + b"x" * 100 + b'"}\n')
    assert info.value.errno == errno.ENOSPC
    assert path.read_bytes() == b'{"key": "a"}\n'  # the half line was cut off again


def test_a_whole_file_write_that_fails_leaves_nothing(tmp_path, monkeypatch):
    import os

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OSError) as info:
        write_atomic(tmp_path / "bench.json", "{}")
    assert info.value.filename == str(tmp_path / "bench.json")  # named, though the failing call named none
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("code, said", [
    (errno.ENOSPC, "cannot write {d}/r.jsonl: the disk holding {d} is full; kept"),
    (errno.EDQUOT, "cannot write {d}/r.jsonl: the disk quota for {d} is used up; kept"),
    (errno.EROFS, "cannot write {d}/r.jsonl: {d} is on a read-only file system; kept"),
    (errno.EACCES, "cannot use {d}/r.jsonl: no permission to write in {d}; kept"),
])
def test_the_file_systems_errors_in_plain_words(tmp_path, code, said):
    err = disk_error(OSError(code, "x", str(tmp_path / "r.jsonl")), kept="kept")
    assert isinstance(err, DiskError) and str(err) == said.format(d=tmp_path)


def test_other_errors_are_not_the_disks():
    assert disk_error(OSError(errno.ECONNREFUSED, "refused")) is None
    assert disk_error(ValueError("x")) is None
