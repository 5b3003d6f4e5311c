"""Options that several commands share."""
from __future__ import annotations

from typing import Annotated

import typer

SceneOpt = Annotated[str, typer.Option("--scene", "-s", help="Scene name (see `llmnav-local scenes`) or a .toml path.")]
