"""Giving freed memory back to the operating system.

A long bench allocates and frees many short-lived arrays and PyBullet buffers a trial. glibc keeps
the freed heap for reuse, so the process's resident memory climbs to a high-water mark that
looks like a leak: 151 -> 221 MB over 200 conventional trials, and 71 MB after `malloc_trim(0)`
(docs/design.md, "Long sessions"). `release_free_memory()` asks glibc to return it; elsewhere
(musl, macOS) it does nothing.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
from functools import lru_cache


@lru_cache(maxsize=1)
def _malloc_trim():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def release_free_memory() -> bool:
    """Free unreachable reference cycles (a full `gc.collect()`: the cyclic collector's own
    schedule can leave them for many trials), then return the C heap's free pages to the OS
    (glibc `malloc_trim(0)`); False where there is no malloc_trim."""
    gc.collect()
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True
