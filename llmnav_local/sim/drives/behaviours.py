"""The robust drive's behaviours (after Nav2's nav2_behaviors): each a class with its own limits
(from the drive's RobustSettings), its own check, and `run(why) -> bool`; the supervisor
(sim.drives.robust.RobustDrive) runs them in order. A new one is a class registered by name:

    @register_behaviour("wait")
    class Wait(Behaviour):
        def run(self, why, cmd=None):              # True: the drive goes on
            replay(self.drive, 0.0, 0.0, n_on=0, n_all=CONTROL_HZ)  # 1 s stopped
            return True

A registered behaviour with `fallback = True` (the default) runs when the built-in ones have
failed (the recovery rounds are used up), before the drive gives up. Here: the recovery round's
BackUp, TurnToFree and Replan, and the stepping helpers every behaviour shares; the tight-spot
ones (Escape, TurnCheck, CarefulTurn, MakeRoom) are in sim.drives.tight_spots.
"""
from __future__ import annotations

import math

from llmnav_local.robotics.control import HUSKY_TRACK_M, MEASURED, wrap_angle
from llmnav_local.robotics.costgrid import plan_on_cost, shorten_on_cost

BACKUP_DONE_M = 0.08  # [m] a back-up ends this close to its target point
BACKUP_NOTHING_M = 0.1  # [m] a driven path shorter than this has nothing to back along
BACKUP_STEER_GAIN = 1.5  # [m/s per rad] steering toward the target point while reversing ...
BACKUP_STEER_MAX = 0.3  # [m/s] ... at most this difference between the wheels
FREE_HEADINGS = 16  # headings a recovery turn considers (every 22.5 degrees)
FREE_RAY_M = (0.3, 0.6, 1.0)  # [m] points along a heading whose map clearance is summed
FREE_TURN_COST = 0.01  # [m per rad] prefer the smaller turn on ties
ESCAPE_MOVE_SPEED = 0.3  # [m/s] the geometric escape move's speed ...
ESCAPE_MOVE_CURVE = 0.12  # [m/s] ... and its wheel-speed difference for gentle curves
ESCAPE_MOVE_STEP_S, ESCAPE_MOVE_STEPS = 0.1, 15  # predicted over 1.5 s at 0.1 s
ESCAPE_MOVE_LOSS_M = 0.03  # [m] it may lose this much clearance on the way
ROOM_SPEED_S = 0.3  # [m/s] the speed that times a geometric make-room move out (max_m / this + 1 s)

BEHAVIOURS: dict[str, type] = {}


def register_behaviour(name: str):
    """Class decorator: make the class the behaviour called `name` (every robust drive builds one)."""
    def add(cls):
        cls.name = name
        BEHAVIOURS[name] = cls
        return cls

    return add


class Behaviour:
    """One manoeuvre of one drive: `drive` is the RobustDrive (its pose, cost grid, follower,
    settings `s`, `tick`, `event`, `model`); `run(why)` says whether it succeeded."""

    name = ""
    fallback = True  # run when the built-in behaviours have failed (a new behaviour: yes)

    def __init__(self, drive):
        self.drive, self.s = drive, drive.s

    def run(self, why: str, cmd=None) -> bool:
        raise NotImplementedError


# --- the stepping helpers every behaviour shares ---------------------------------------------
def replay(drive, left: float, right: float, n_on: int, n_all: int) -> None:
    """n_all control ticks: the first n_on at (left, right) [m/s], the rest stopped."""
    for k in range(n_all):
        drive.tick(left, right) if k < n_on else drive.tick(0.0, 0.0)


def escape_move(drive, min_gain: float = 0.02):
    """Wheel speeds (left, right) of the short straight or gently curved move that gains the
    most map clearance, predicted with the measured turn ratio (control.MEASURED); None if none gains."""
    x, y, yaw = drive.pose.x, drive.pose.y, drive.pose.yaw
    here = drive.clearance(x, y)
    best, best_move = here + min_gain, None
    for v in (ESCAPE_MOVE_SPEED, -ESCAPE_MOVE_SPEED):
        for d in (0.0, ESCAPE_MOVE_CURVE, -ESCAPE_MOVE_CURVE):
            left, right = v - d, v + d
            w = MEASURED["turn_ratio"] * (right - left) / HUSKY_TRACK_M
            px, py, pyaw, worst = x, y, yaw, math.inf
            for _ in range(ESCAPE_MOVE_STEPS):
                px += v * math.cos(pyaw) * ESCAPE_MOVE_STEP_S
                py += v * math.sin(pyaw) * ESCAPE_MOVE_STEP_S
                pyaw += w * ESCAPE_MOVE_STEP_S
                worst = min(worst, drive.clearance(px, py))
            end = drive.clearance(px, py)
            if worst >= here - ESCAPE_MOVE_LOSS_M and end > best:
                best, best_move = end, (left, right)
    return best_move


def drive_for_clearance(drive, move, max_m: float):
    """Apply `move` until room_target_m clearance, max_m driven, clearance falling, a new
    contact, or time out: (metres moved, best clearance)."""
    pose = drive.pose
    start, t_end = (pose.x, pose.y), drive.t() + max_m / ROOM_SPEED_S + 1.0
    best = drive.clearance(*start)
    touching0 = drive.w.touching()
    while drive.t() < t_end and math.dist(start, (drive.pose.x, drive.pose.y)) < max_m:
        c = drive.clearance(drive.pose.x, drive.pose.y)
        if c >= drive.s.room_target_m or c < best - ESCAPE_MOVE_LOSS_M:
            break
        best = max(best, c)
        drive.tick(*move)
        if drive.w.touching() - touching0:
            break
    drive.tick(0.0, 0.0)
    return round(math.dist(start, (drive.pose.x, drive.pose.y)), 3), best


# --- the recovery round ------------------------------------------------------------------------
@register_behaviour("replan")
class Replan(Behaviour):
    """Plan again from the robot's pose to the path's end (cost-aware A*); at most max_replans."""

    fallback = False

    def __init__(self, drive):
        super().__init__(drive)
        self.count = 0

    def run(self, why: str, cmd=None) -> bool:
        d = self.drive
        if self.count >= self.s.max_replans:
            d.event("replan", why, ok=False, detail="replan limit reached")
            return False
        self.count += 1
        p = plan_on_cost(d.cg, (d.pose.x, d.pose.y), d.target)
        if not p.ok:
            d.event("replan", why, ok=False, detail=p.reason)
            return False
        cells = shorten_on_cost(p.cells, d.cg)
        wps = [(d.pose.x, d.pose.y)] + [d.cg.to_world(c) for c in cells[1:]]
        if len(wps) == 1:
            wps.append(d.cg.to_world(cells[0]))
        d.set_path(wps)
        d.event("replan", why, ok=True, waypoints=len(wps))
        return True


@register_behaviour("back_up")
class BackUp(Behaviour):
    """Reverse along the driven trajectory, up to backup_m or backup_s, stopping at a new contact;
    with nothing driven to back along, the short move that gains clearance."""

    fallback = False

    def _target(self):
        traj = self.drive.rec.traj
        target, acc = traj[0], 0.0
        for a, b in zip(reversed(traj[:-1]), reversed(traj[1:])):
            acc += math.dist(a, b)
            target = a
            if acc >= self.s.backup_m:
                break
        return target

    def run(self, why: str, cmd=None) -> bool:
        d, s = self.drive, self.s
        start = (d.pose.x, d.pose.y)
        target = self._target()
        c0 = d.w.collisions
        if math.dist(target, start) < BACKUP_NOTHING_M:
            move = escape_move(d, min_gain=0.0) or (-s.backup_speed, -s.backup_speed)
            moved, _ = drive_for_clearance(d, move, s.backup_m)
            d.event("back_up", why, moved_m=moved, new_contacts=d.w.collisions - c0,
                    direction="forward" if move[0] + move[1] > 0 else "back")
            return True
        t_end = d.t() + s.backup_s
        touching0 = d.w.touching()
        while d.t() < t_end:
            x, y, yaw = d.pose.x, d.pose.y, d.pose.yaw
            if math.dist((x, y), target) < BACKUP_DONE_M or math.dist((x, y), start) >= s.backup_m:
                break
            # heading error seen from the rear
            e = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw - math.pi)
            turn = max(-BACKUP_STEER_MAX, min(BACKUP_STEER_MAX, BACKUP_STEER_GAIN * e))
            d.tick(-s.backup_speed + turn, -s.backup_speed - turn)
            if d.w.touching() - touching0:  # the rear touched something new
                break
        d.tick(0.0, 0.0)
        d.event("back_up", why, moved_m=round(math.dist(start, (d.pose.x, d.pose.y)), 3),
                new_contacts=d.w.collisions - c0)
        return True


@register_behaviour("turn")
class TurnToFree(Behaviour):
    """Turn in place toward the heading with the most map clearance, up to turn_s."""

    fallback = False

    def free_heading(self) -> float:
        """Heading [rad] whose ray over 0.3-1.0 m keeps the most clearance (sum of distances)."""
        d = self.drive
        best, best_h = -1.0, d.pose.yaw
        for k in range(FREE_HEADINGS):
            h = d.pose.yaw + k * math.pi / (FREE_HEADINGS / 2)
            score = 0.0
            for r in FREE_RAY_M:
                c = d.cg.to_cell((d.pose.x + r * math.cos(h), d.pose.y + r * math.sin(h)))
                score += float(d.cg.dist[c]) if d.cg.in_bounds(c) else 0.0
            score -= FREE_TURN_COST * abs(wrap_angle(h - d.pose.yaw))  # prefer the smaller turn on ties
            if score > best:
                best, best_h = score, h
        return wrap_angle(best_h)

    def run(self, why: str, cmd=None) -> bool:
        d = self.drive
        target = self.free_heading()
        t_end = d.t() + self.s.turn_s
        yaw0 = d.pose.yaw
        s = d.params.turn_speed
        while d.t() < t_end:
            e = wrap_angle(target - d.pose.yaw)
            if abs(e) < self.s.turn_tol_rad:
                break
            d.tick(-s if e > 0 else s, s if e > 0 else -s)
        d.tick(0.0, 0.0)
        d.event("turn", why, toward_deg=round(math.degrees(target), 1),
                turned_deg=round(math.degrees(wrap_angle(d.pose.yaw - yaw0)), 1))
        return True
