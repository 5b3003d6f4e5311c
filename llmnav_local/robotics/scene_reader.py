"""Typed access to a scene file's TOML tables: every problem reported as `file: field: problem`."""
from __future__ import annotations

import math

from llmnav_local.errors import SceneError

MAX_WORDS = 32  # aliases or uses of one object
MAX_TEXT_CHARS = 80  # a name, title, category, alias or use


class Reader:
    """Typed access to a TOML table that reports `file: field: problem`."""

    def __init__(self, source: str, table: dict, prefix: str = ""):
        self.source, self.table, self.prefix = source, table, prefix

    def fail(self, key: str, msg: str) -> SceneError:
        return SceneError(f"{self.source}: {self.prefix}{key}: {msg}")

    def get(self, key, kind, default=...):
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing (required)")
            return default
        value = self.table[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise self.fail(key, f"expected a number, got {value!r}")
            return float(value)
        if kind is str:
            if not isinstance(value, str) or not value.strip():
                raise self.fail(key, f"expected a non-empty string, got {value!r}")
            if len(value.strip()) > MAX_TEXT_CHARS:
                raise self.fail(key, f"longer than {MAX_TEXT_CHARS} characters ({len(value.strip())})")
            return value.strip()
        raise AssertionError(kind)

    def floats(self, key, n, default=..., positive=False, unit=False):
        if key not in self.table and default is not ...:
            return default
        value = self.table.get(key, ...)
        if value is ...:
            raise self.fail(key, "missing (required)")
        if (not isinstance(value, list) or len(value) != n
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise self.fail(key, f"expected a list of {n} numbers, got {value!r}")
        out = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in out):
            raise self.fail(key, f"numbers must be finite, got {value!r}")
        if positive and any(v <= 0 for v in out):
            raise self.fail(key, f"every value must be > 0, got {value!r}")
        if unit and any(not 0 <= v <= 1 for v in out):
            raise self.fail(key, f"every value must be in [0, 1], got {value!r}")
        return out

    def strings(self, key):
        value = self.table.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
            raise self.fail(key, f"expected a list of non-empty strings, got {value!r}")
        if len(value) > MAX_WORDS:
            raise self.fail(key, f"at most {MAX_WORDS} entries, got {len(value)}")
        if any(len(v.strip()) > MAX_TEXT_CHARS for v in value):
            raise self.fail(key, f"every entry must be at most {MAX_TEXT_CHARS} characters")
        return tuple(v.strip().lower() for v in value)
