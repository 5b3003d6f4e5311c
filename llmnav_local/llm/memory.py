"""The process's resident memory, read from /proc/self/status: VmRSS (resident now) and VmHWM (the
peak so far), in MB; None where there is no /proc (not Linux). `MemoryNotes` keeps a reading per
step of loading a model (the weights, each context), for `--profile` and `bench memory`."""
from __future__ import annotations

from pathlib import Path

STATUS = Path("/proc/self/status")


def status_kb(field: str, path: Path = STATUS) -> int | None:
    """A field of /proc/self/status in kB, None when it cannot be read."""
    try:
        for line in path.read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def rss_mb() -> dict:
    """{"rss_mb": resident now, "peak_mb": the peak so far} (None each where unknown)."""
    rss, hwm = status_kb("VmRSS"), status_kb("VmHWM")
    return {"rss_mb": round(rss / 1024, 1) if rss else None, "peak_mb": round(hwm / 1024, 1) if hwm else None}


class MemoryNotes:
    """Readings of the resident size, the first one taken when made (before anything is loaded)."""

    def __init__(self):
        self.notes: list[dict] = [dict(rss_mb(), step="before loading")]

    def note(self, step: str) -> None:
        self.notes.append(dict(rss_mb(), step=step))

    def table(self) -> list[dict]:
        """Each step with its reading and what it added to the one before (MB)."""
        out, last = [], None
        for n in self.notes:
            added = None if last is None or n["rss_mb"] is None else round(n["rss_mb"] - last, 1)
            out.append(dict(n, added_mb=added))
            last = n["rss_mb"]
        return out
