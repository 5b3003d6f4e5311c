"""The robust drive's behaviours for tight spots (sim.drives.behaviours has the recovery
round's): the start Escape, the TurnCheck of the follower's own sharp turns, CarefulTurn and
MakeRoom, each tried on the motion model (sim.motion_model) first when the drive has one, else
judged by the footprint swept over the map's clearance.
"""
from __future__ import annotations

import copy
import math

from llmnav_local.robotics import footprint
from llmnav_local.robotics.control import MEASURED, wrap_angle
from llmnav_local.sim.drives.behaviours import Behaviour, drive_for_clearance, escape_move, register_behaviour, replay
from llmnav_local.sim.escape_search import PRIMITIVES
from llmnav_local.sim.motion_model import CLEARANCE_CAP_M
from llmnav_local.sim.settings import CONTROL_HZ

# the collision footprint in the base frame (robotics.footprint: the chassis box and the wheels'
# outer sides), sampled along the outline every ~0.1 m
FOOTPRINT_PTS = footprint.outline(0.1)
SWEEP_HIT_M = 0.05  # [m] a footprint sample closer than this to an obstacle cell is a hit (geometric sweep)
SWEEP_STEP_RAD = 0.1  # [rad] the sweep's angular step
SPIN_SLACK_S = 2.0  # [s] an in-place turn may take this longer than the measured turn rate says


# --- the follower tried on the motion model ----------------------------------------------------
def turn_done(s):
    """For MotionModel.follow: done turn_check_after_s after the heading error fell below sharp_turn_rad."""
    state = {"after": None}
    sharp, after_ticks = s.sharp_turn_rad, s.turn_check_after_s * CONTROL_HZ

    def done(c):
        active = wrap_angle(c.e_theta - math.pi) if c.reverse else c.e_theta
        if state["after"] is None and abs(active) < sharp:
            state["after"] = 0
        if state["after"] is not None:
            state["after"] += 1
            return state["after"] > after_ticks
        return False

    return done


def follow_on(drive, model, max_s: float, done) -> float | None:
    """The least clearance [m] while the follower (a copy, PID reset: as after a careful turn
    or a make-room move) drives on from the model's present state, until `done(command)` or
    max_s; None when the follower has nothing left to drive."""
    f = copy.deepcopy(drive.follower)
    f.pid.reset()
    mx, my, myaw = model.pose()
    c = f.step(mx, my, myaw, 0.0, 1.0 / CONTROL_HZ)
    if c.done:
        return None
    return model.follow(f, (c.left, c.right), max_s, done)


def follow_after(drive, model) -> float:
    """The least clearance [m] in the turn_check_after_s the follower drives after a turn."""
    worst = follow_on(drive, model, drive.s.turn_check_after_s, lambda cmd: False)
    return math.inf if worst is None else worst


@register_behaviour("turn_check")
class TurnCheck(Behaviour):
    """Would the follower's own turn (from this command until the heading error is below
    sharp_turn_rad, then turn_check_after_s more) keep turn_safe_m of clearance? Tried on the
    motion model; one answer per tracked waypoint and path (a turn is not re-tried every tick).
    No model: False (the geometric checks decide)."""

    fallback = False

    def __init__(self, drive):
        super().__init__(drive)
        self.answers: dict = {}
        self.clearances: list[float] = []  # least clearance the model predicted for each checked turn

    def run(self, why: str, cmd=None) -> bool:
        d = self.drive
        key = (d.path_no, d.follower.index, cmd.reverse)
        if key in self.answers:
            return self.answers[key]
        model = d.model()
        if model is None:
            return False
        model.sync(d.w)
        worst = model.follow(copy.deepcopy(d.follower), (cmd.left, cmd.right), self.s.turn_check_s, turn_done(self.s))
        ok = worst >= self.s.turn_safe_m
        self.answers[key] = ok
        self.clearances.append(round(worst, 3))
        return ok


@register_behaviour("careful_turn")
class CarefulTurn(Behaviour):
    """Near furniture, turn in place the way whose swept footprint keeps the most clearance:
    face the waypoint (forward) or put the rear to it (reverse), turning left or right. With a
    motion model each way is tried there first, with the follower's drive for
    turn_check_after_s after it (and none is taken that comes within turn_safe_m of
    anything); without one, the footprint is swept about the base origin. At most
    careful_turns_per_drive."""

    fallback = False

    def __init__(self, drive):
        super().__init__(drive)
        self.count = 0

    def sweep(self, angle: float) -> tuple[int, float]:
        """Over an in-place turn by `angle` [rad] about the base origin (the measured drift of the
        turning centre is not modelled): how many footprint samples come within SWEEP_HIT_M of an
        obstacle cell, and the least clearance [m]."""
        d = self.drive
        x, y, yaw = d.pose.x, d.pose.y, d.pose.yaw
        n = max(2, int(abs(angle) / SWEEP_STEP_RAD) + 1)
        worst, hits = math.inf, 0
        for k in range(n + 1):
            a = yaw + angle * k / n
            c, s_ = math.cos(a), math.sin(a)
            for fx, fy in FOOTPRINT_PTS:
                dist = d.clearance(x + c * fx - s_ * fy, y + s_ * fx + c * fy)
                hits += dist < SWEEP_HIT_M
                worst = min(worst, dist)
        return hits, worst

    def options(self, e_theta: float, model) -> list:
        """Each way to turn: (rank key, angle [rad], mode, least clearance [m])."""
        d, s = self.drive, self.drive.params.turn_speed
        options = []
        for mode, e in (("forward", e_theta), ("reverse", wrap_angle(e_theta - math.pi))):
            for angle in (e, e - 2 * math.pi if e > 0 else e + 2 * math.pi):
                if model is not None:
                    model.sync(d.w)
                    worst = model.spin(angle, s, abs(angle) / MEASURED["turn_rate_rad_s"] + SPIN_SLACK_S)
                    worst = min(worst, follow_after(d, model))
                    options.append(((-round(worst, 2), abs(angle)), angle, mode, worst))
                else:
                    hits, worst = self.sweep(angle)
                    options.append(((hits, -round(worst, 2), abs(angle)), angle, mode, worst))
        return options

    def run(self, why: str, cmd=None) -> bool:
        if self.count >= self.s.careful_turns_per_drive:
            return False
        d = self.drive
        s = d.params.turn_speed
        model = d.model()
        options = self.options(cmd.e_theta, model)
        default = min(options, key=lambda o: abs(o[1]))  # what the follower would do (about)
        best = min(options, key=lambda o: o[0])
        if model is not None:
            if best[3] < self.s.turn_safe_m:
                return False  # every way touches or nearly: make room first
        elif best is default or best[0][:2] >= default[0][:2]:
            return False  # the usual turn is as good as any
        self.count += 1
        angle = best[1]
        sgn = 1.0 if angle > 0 else -1.0
        t_end = d.t() + abs(angle) / MEASURED["turn_rate_rad_s"] + SPIN_SLACK_S
        turned, prev = 0.0, d.pose.yaw
        while d.t() < t_end and abs(turned) < abs(angle) - self.s.spin_stop_short_rad:
            d.tick(-sgn * s, sgn * s)
            turned += wrap_angle(d.pose.yaw - prev)
            prev = d.pose.yaw
        d.tick(0.0, 0.0)
        d.event("careful_turn", why, mode=best[2], planned_deg=round(math.degrees(angle), 1),
                turned_deg=round(math.degrees(turned), 1), swept_clearance_m=round(best[3], 3),
                usual_clearance_m=round(default[3], 3), checked_on="model" if model else "footprint sweep")
        d.follower.pid.reset()
        return True


@register_behaviour("make_room")
class MakeRoom(Behaviour):
    """Before an in-place turn near furniture (less than turn_clearance_m): drive straight (or
    gently curved) to where there is room to turn. With a motion model: the shortest straight
    move (make_room_steps_m, forward or back) after which the follower's own turn keeps
    turn_safe_m of clearance, both tried on the model; the path is kept (the model tried the
    turn on it). Without one: the move that gains the most map clearance, then a replan. At
    most make_room_per_drive."""

    fallback = False

    def __init__(self, drive):
        super().__init__(drive)
        self.count = 0

    def run(self, why: str, cmd=None) -> bool:
        d = self.drive
        if self.count >= self.s.make_room_per_drive:
            return False
        here = d.clearance(d.pose.x, d.pose.y)
        if here >= self.s.turn_clearance_m:
            return False
        model = d.model()
        if model is not None:
            return self._on_model(model, here)
        move = escape_move(d)
        if move is None:
            return False  # no short move gains clearance here
        self.count += 1
        moved, _ = drive_for_clearance(d, move, self.s.make_room_m)
        d.event("make_room", "in-place turn with %.2f m clearance" % here,
                direction="forward" if move[0] + move[1] > 0 else "back", moved_m=moved,
                clearance_m=round(d.clearance(d.pose.x, d.pose.y), 3))
        d.replan("made room to turn")  # the old waypoints may now lie behind the robot
        return True

    def _on_model(self, model, here: float) -> bool:
        d, s = self.drive, self.s
        for dist in s.make_room_steps_m:
            for v in (s.make_room_speed, -s.make_room_speed):
                model.sync(d.w)
                worst, n_on = model.straight(v, dist)
                if worst < s.turn_safe_m:
                    continue
                after = follow_on(d, model, s.turn_check_s, turn_done(s))
                if after is None or after < s.turn_safe_m:
                    continue
                self.count += 1
                start, c0 = (d.pose.x, d.pose.y), d.w.collisions
                replay(d, v, v, n_on, n_on + s.make_room_brake_ticks)  # the move the model made, tick for tick
                d.event("make_room", "in-place turn with %.2f m clearance" % here,
                        direction="forward" if v > 0 else "back",
                        moved_m=round(math.dist(start, (d.pose.x, d.pose.y)), 3),
                        clearance_m=round(d.clearance(d.pose.x, d.pose.y), 3),
                        checked_on="model", new_contacts=d.w.collisions - c0)
                d.follower.pid.reset()
                return True
        return False


@register_behaviour("escape")
class Escape(Behaviour):
    """Leave a tight spot (the footprint closer than escape_below_m to furniture) before any
    turn: the primitive sequence the motion model finds (MotionModel.plan_escape), made in the
    world, then a replan from where it ends. A second one (escape_attempts), where the follower
    would still touch something, goes to escape_far_m. False when not needed or not possible."""

    fallback = False

    def __init__(self, drive):
        super().__init__(drive)
        self.count = 0

    def _needed(self, model) -> float | None:
        """The start's clearance [m] when an escape is needed there, else None."""
        s, d = self.s, self.drive
        below = s.escape_below_m if self.count == 0 else s.escape_far_m
        # a world with the model's bodies measures the clearance the model would after a sync
        # (the same shapes, the robot in the same state: tests/sim/test_robust.py): a start
        # that is not tight needs no sync
        if hasattr(d.w, "clearance") and d.w.body_count() == model.w.body_count() \
                and d.w.clearance(CLEARANCE_CAP_M) >= below:
            return None
        model.sync(d.w)
        c0 = model.clearance()
        if c0 >= below:
            return None
        if self._follower_clears(model):
            return None  # tight, but the follower's own first escape_check_s touch nothing: no detour
        return c0

    def _follower_clears(self, model) -> bool:
        """Do the follower's next escape_check_s (from the synced state) keep turn_safe_m clear?"""
        d = self.drive
        f = copy.deepcopy(d.follower)
        cmd = f.step(d.pose.x, d.pose.y, d.pose.yaw, d.w.speed(), 1.0 / CONTROL_HZ)
        if cmd.done:
            return True
        return model.follow(f, (cmd.left, cmd.right), self.s.escape_check_s, lambda c: False) >= self.s.turn_safe_m

    def run(self, why: str, cmd=None) -> bool:
        d, s = self.drive, self.s
        if self.count >= s.escape_attempts:
            return False
        model = d.model()
        if model is None:
            return False
        target = s.escape_to_m if self.count == 0 else s.escape_far_m
        c0 = self._needed(model)
        if c0 is None:
            return False
        model.sync(d.w)  # the check moved the model
        self.count += 1
        seq, predicted, touches = model.plan_escape(d.clearance, target_m=target, touching=d.w.touching())
        if not seq:
            d.event("escape", why, ok=False, clearance_m=round(c0, 3), detail="no move gains clearance")
            return False
        c_prev = d.w.collisions
        n_on = int(round(s.primitive_s * CONTROL_HZ))
        n_all = int(round((s.primitive_s + s.primitive_brake_s) * CONTROL_HZ))
        done = []
        for name in seq:
            replay(d, *PRIMITIVES[name], n_on, n_all)
            done.append(name)
            if d.w.collisions - c_prev > touches:
                break  # the world differs from the model: stop, the drive's checks take over
        model.sync(d.w)
        d.event("escape", why, ok=True, moves=done, clearance_m=[round(c0, 3), round(model.clearance(), 3)],
                predicted_m=round(predicted, 3), predicted_contacts=touches, new_contacts=d.w.collisions - c_prev)
        d.follower.pid.reset()
        d.replan("left a tight spot")
        return True
