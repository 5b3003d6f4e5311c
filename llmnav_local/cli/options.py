"""Options that several commands share."""
from __future__ import annotations

from typing import Annotated, Optional

import typer

SceneOpt = Annotated[str, typer.Option("--scene", "-s", help="Scene name (see `llmnav-local scenes`) or a .toml path.")]

CoverageOpt = Annotated[Optional[float], typer.Option(
    help="The goal decision's conformal coverage: the right goal is in the set it drives to or asks about at "
         "least this often on cases like the calibration ones (default: the model's calibration file).")]


def apply_coverage(agent, coverage: float | None) -> None:
    """The agent's goal calibration at `coverage` (None: as its file says)."""
    if coverage is None:
        return
    from llmnav_local.errors import UserError

    if not 0.0 < coverage < 1.0:
        raise UserError(f"--coverage must be between 0 and 1, got {coverage}")
    agent.chooser.set_calibration(agent.chooser.calibration.with_coverage(coverage))
