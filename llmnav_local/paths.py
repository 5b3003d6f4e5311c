"""Where the data folders live: next to the package in a source checkout, inside it in a wheel."""
from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_path(name: str) -> Path:
    """Path of a shipped data folder or file (`scenes`, `prompts`, `grammars`, `models.toml`, `instructions`).

    A built wheel carries them under `llmnav_local/_data/`; a source checkout (editable install)
    has them at the repository top level.
    """
    for candidate in (_PKG / "_data" / name, _PKG.parent / name):
        if candidate.exists():
            return candidate
    raise FileNotFoundError(f"data '{name}' not found in {_PKG / '_data'} or {_PKG.parent}")
