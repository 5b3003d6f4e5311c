"""The llama_cpp import guard and llama.cpp's output: its log lines go to a ring buffer (quoted
in error messages) and reach stderr only when verbose; `capture_stderr` catches what it prints
straight to fd 2.

Every other module of this subpackage takes `llama_cpp` (and `Llama`, `LlamaGrammar`,
`llama_internals`) from here, so the package stays importable without the wheel and
`need_llama_cpp` turns its absence into a ModelError with the install command.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections import deque
from typing import Iterator

from llmnav_local.errors import ModelError
from llmnav_local.llm.base import INSTALL_LLAMA

# llama.cpp's OpenMP workers spin while they wait; on a 2-core laptop that shares its cores
# with PyBullet or a second benchmark worker, spinning threads starve each other (measured here:
# 10x slower turns). Passive waiting costs little when the cores are free. A user's setting wins.
# (Set before llama_cpp is imported.)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

try:
    import llama_cpp
    from llama_cpp import Llama, LlamaGrammar
    from llama_cpp import _internals as llama_internals
    from llama_cpp import llama_chat_format
except ImportError:  # pragma: no cover - the package stays importable without the wheel
    llama_cpp = Llama = LlamaGrammar = llama_internals = llama_chat_format = None

LOG_TAIL: deque[str] = deque(maxlen=40)
_log_verbose = False
_backend_ready = False


def need_llama_cpp() -> None:
    if llama_cpp is None:
        raise ModelError(f"llama-cpp-python is not installed: {INSTALL_LLAMA}")


if llama_cpp is not None:

    @llama_cpp.llama_log_callback
    def _log_callback(level: int, text: bytes, user_data: ctypes.c_void_p) -> None:
        message = text.decode("utf-8", "replace")
        LOG_TAIL.append(message)
        if _log_verbose:
            sys.stderr.write(message)

    llama_cpp.llama_log_set(_log_callback, ctypes.c_void_p(0))


def set_verbose(verbose: bool) -> None:
    """Print llama.cpp's log lines or not; initialises the llama.cpp backend once."""
    global _log_verbose, _backend_ready
    _log_verbose = verbose
    if not _backend_ready:
        llama_cpp.llama_backend_init()
        _backend_ready = True


def log_errors() -> str:
    """The last error lines llama.cpp logged since the load began, as a suffix for messages."""
    lines = "".join(LOG_TAIL).splitlines()
    errors = [line.strip() for line in lines if "error" in line.lower() or "failed" in line.lower()]
    return f" (llama.cpp: {'; '.join(errors[-3:])})" if errors else ""


@contextlib.contextmanager
def capture_stderr(verbose: bool) -> Iterator[list[str]]:
    """Capture fd 2 (llama.cpp's grammar parser writes with fprintf, not the log callback)."""
    captured: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace")
            captured.append(text)
            if verbose and text:
                sys.stderr.write(text)
