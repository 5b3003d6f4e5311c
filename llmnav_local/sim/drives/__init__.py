"""The drives a World runs, by name (registry), and the two built in: `paper` and `robust`."""
from llmnav_local.sim.drives.registry import DRIVES, Drive, drive_class, make_drive, register_drive
from llmnav_local.sim.drives import paper, robust  # noqa: F401,E402  (they register themselves)

__all__ = ["DRIVES", "Drive", "drive_class", "make_drive", "register_drive"]
