"""The drives' settings as frozen dataclasses, passed in (Navigator / World `settings=`, bench
`--set ROBUST.name=value`), recorded in bench.json (and, where not the defaults, in each record).
Every number has a name and a unit; the defaults are the values the committed results were
measured with.

    >>> s = parse_sets(["ROBUST.turn_clearance_m=0.3", "PLANNER.shortening=lookahead"])
    >>> s.robust.turn_clearance_m, s.planner.shortening, s.overrides()
    (0.3, 'lookahead', {'PLANNER.shortening': 'lookahead', 'ROBUST.turn_clearance_m': 0.3})
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

from llmnav_local.errors import UserError
from llmnav_local.robotics.costgrid import PlannerSettings


@dataclass(frozen=True)
class RobustSettings:
    # --- the supervisor (sim.drives.robust.RobustDrive) ---
    timeout_base_s: float = 25.0  # [s] drive time-out: this plus timeout_per_path ...
    timeout_per_path: float = 3.0  # ... times the path's length over the controller's max speed
    progress_m: float = 0.05  # [m] remaining path length must drop by this ...
    progress_window_s: float = 5.0  # [s] ... within this (longer than a ~3.7 s half turn in place)
    off_path_m: float = 0.6  # [m] farther than this from the path: replan
    scan_every: int = 10  # control ticks between range scans (3 Hz)
    new_obstacle_m: float = 0.12  # [m] a scan hit this far from every mapped obstacle is a new obstacle
    prune_m: float = 0.3  # [m] first waypoints closer than this to the robot are skipped
    arrive_slack_m: float = 0.05  # [m] arrived: within the controller's goal_tol plus this of the path's end
    max_rounds: int = 3  # recovery rounds per drive
    max_replans: int = 10  # replans per drive (recoveries included)
    sharp_turn_rad: float = 0.3  # [rad] a heading error above this near furniture is a sharp turn
    # --- recovery: back up, then turn toward free space ---
    backup_m: float = 0.4  # [m] back-up distance along the driven path
    backup_s: float = 3.0  # [s]
    backup_speed: float = 0.3  # [m/s]
    turn_s: float = 3.0  # [s] longest in-place turn of a recovery
    turn_tol_rad: float = 0.2  # [rad]
    # --- tight spots: make room, careful turns, the check of the follower's own turn ---
    # turning in place sweeps ~1.0 m (quarter turn, control.MEASURED): with less clearance than
    # this the robot first drives straight (forward or back) before it turns
    turn_clearance_m: float = 0.75  # [m] below this, make room first ...
    room_target_m: float = 0.85  # [m] ... until this much clearance (or no more gain)
    make_room_m: float = 0.5  # [m] longest such straight move (geometric fallback)
    make_room_per_drive: int = 4
    make_room_steps_m: tuple[float, ...] = (0.1, 0.2, 0.3, 0.45)  # straight moves tried on the model, shortest first
    make_room_speed: float = 0.3  # [m/s]
    make_room_brake_ticks: int = 4  # control ticks stopped after a straight move
    careful_turns_per_drive: int = 6
    spin_stop_short_rad: float = 0.3  # [rad] an in-place turn stops this short of its angle (it coasts on)
    turn_check_s: float = 6.0  # [s] longest turn tried on the motion model ...
    # ... and how long the follower's drive after a turn is tried on (0.5 s was too short:
    # contacts came seconds after a turn that had slid the base toward furniture)
    turn_check_after_s: float = 2.0  # [s]
    turn_safe_m: float = 0.03  # [m] a tried motion that keeps this clearance is safe to make
    # --- start escape: a start whose footprint is closer than escape_below_m to furniture ---
    escape_below_m: float = 0.05  # [m] footprint clearance that triggers the escape (to escape_to_m)
    escape_to_m: float = 0.12  # [m] the clearance the escape search looks for
    escape_far_m: float = 0.25  # [m] a second escape, where the follower would still touch something
    escape_check_s: float = 4.0  # [s] unless the follower's own first seconds, tried on the model, touch nothing
    escape_attempts: int = 2  # searches per drive
    escape_depth: int = 10  # primitives per escape at most
    escape_beam: int = 4  # states kept per depth
    escape_touch_depth: int = 16  # ... searched deeper and wider when it must touch (a long wriggle)
    escape_touch_beam: int = 6
    escape_explore: float = 0.2  # rank bonus per metre moved from the start (up to 0.5 m)
    escape_max_touches: int = 1  # no contact-free way out: the way out with the fewest touches, up to this
    primitive_s: float = 0.3  # [s] a search primitive's wheels on ...
    primitive_brake_s: float = 0.15  # [s] ... then stopped: every primitive ends at rest
    # tight-spot manoeuvres are tried on the motion model first; off: the geometric checks alone
    # (footprint swept about the base origin, map clearance), as in the first version
    use_motion_model: bool = True


@dataclass(frozen=True)
class PaperSettings:
    """The paper's drive: follow the waypoints until arrival, time-out or stuck."""

    timeout_base_s: float = 15.0  # [s] time-out: this plus timeout_per_path ...
    timeout_per_path: float = 3.0  # ... times the path's length over the controller's max speed
    stuck_window_s: float = 4.0  # [s] stuck: over this window ...
    stuck_min_m: float = 0.05  # [m] ... moved less than this ...
    stuck_min_turn_rad: float = 0.2  # [rad] ... and turned less than this


@dataclass(frozen=True)
class DriveSettings:
    """Everything a bench variant may set: the robust drive's, the paper drive's and the robust
    planner's settings, under the prefixes ROBUST, PAPER and PLANNER."""

    robust: RobustSettings = field(default_factory=RobustSettings)
    paper: PaperSettings = field(default_factory=PaperSettings)
    planner: PlannerSettings = field(default_factory=PlannerSettings)

    def as_dict(self) -> dict:
        """{"ROBUST": {...}, "PAPER": {...}, "PLANNER": {...}} (bench.json)."""
        return {prefix.upper(): asdict(getattr(self, prefix)) for prefix in PREFIXES}

    def overrides(self) -> dict:
        """The settings that differ from the defaults, as {"PREFIX.name": value}, sorted."""
        out, default = {}, DriveSettings()
        for prefix in PREFIXES:
            mine, base = getattr(self, prefix), getattr(default, prefix)
            for f in fields(mine):
                if getattr(mine, f.name) != getattr(base, f.name):
                    out[f"{prefix.upper()}.{f.name}"] = getattr(mine, f.name)
        return dict(sorted(out.items()))


PREFIXES = ("robust", "paper", "planner")


def _convert(text: str, current, what: str):
    """`text` read as the type of `current` (bool, int, float, str, or a tuple of floats)."""
    try:
        if isinstance(current, bool):
            if text.strip().lower() not in ("1", "0", "true", "false", "yes", "no"):
                raise ValueError(text)
            return text.strip().lower() in ("1", "true", "yes")
        if isinstance(current, tuple):
            return tuple(float(v) for v in text.split(",") if v.strip())
        return type(current)(text)
    except ValueError:
        raise UserError(f"--set {what}: {text!r} is not a {type(current).__name__}") from None


def parse_sets(items, base: DriveSettings | None = None) -> DriveSettings:
    """`--set` values ("PREFIX.name=value") on top of `base` (None: the defaults)."""
    settings = base or DriveSettings()
    for item in items or ():
        key, sep, text = item.partition("=")
        prefix, dot, name = key.strip().partition(".")
        group = prefix.lower()
        if not sep or not dot or group not in PREFIXES:
            raise UserError(f"--set {item!r}: write PREFIX.name=value, PREFIX one of "
                            f"{', '.join(p.upper() for p in PREFIXES)}")
        part = getattr(settings, group)
        names = [f.name for f in fields(part)]
        if name not in names:
            raise UserError(f"--set {item!r}: {prefix.upper()} has no setting {name!r}; known: {', '.join(names)}")
        try:
            part = replace(part, **{name: _convert(text, getattr(part, name), key)})
        except ValueError as e:  # a value the settings refuse (PlannerSettings.shortening)
            raise UserError(f"--set {item!r}: {e}") from None
        settings = replace(settings, **{group: part})
    return settings
