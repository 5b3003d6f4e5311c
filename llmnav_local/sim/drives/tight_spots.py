"""The robust drive's manoeuvres for tight spots (sim.robust.RobustDrive inherits them): the
start escape, the check of the follower's own sharp turns, careful turns and making room, each
tried on the motion model (sim.motion_model) first when the drive has one, else judged by the
footprint swept over the map's clearance.
"""
from __future__ import annotations

import copy
import math

from llmnav_local.robotics import footprint
from llmnav_local.robotics.control import HUSKY_TRACK_M, MEASURED, wrap_angle
from llmnav_local.sim.escape_search import PRIMITIVES
from llmnav_local.sim.settings import CONTROL_HZ

# the collision footprint in the base frame (robotics.footprint: the chassis box and the wheels'
# outer sides), sampled along the outline every ~0.1 m
FOOTPRINT_PTS = footprint.outline(0.1)
SWEEP_HIT_M = 0.05  # [m] a footprint sample closer than this to an obstacle cell is a hit (geometric sweep)
SWEEP_STEP_RAD = 0.1  # [rad] the sweep's angular step
SPIN_SLACK_S = 2.0  # [s] an in-place turn may take this longer than the measured turn rate says
ESCAPE_MOVE_SPEED = 0.3  # [m/s] the geometric escape move's speed ...
ESCAPE_MOVE_CURVE = 0.12  # [m/s] ... and its wheel-speed difference for gentle curves
ESCAPE_MOVE_STEP_S, ESCAPE_MOVE_STEPS = 0.1, 15  # predicted over 1.5 s at 0.1 s
ESCAPE_MOVE_LOSS_M = 0.03  # [m] it may lose this much clearance on the way
ROOM_SPEED_S = 0.3  # [m/s] the speed that times a geometric make-room move out (max_m / this + 1 s)


class TightSpots:
    """Mixin of RobustDrive: needs its pose, cost grid, settings `s`, follower, `_tick`,
    `_event`, `_model` and `replan`."""

    def _escape_move(self, min_gain: float = 0.02):
        """Wheel speeds (left, right) of the short straight or gently curved move that gains the
        most clearance, predicted with the measured turn ratio (control.MEASURED); None if none gains."""
        x, y, yaw = self.pose.x, self.pose.y, self.pose.yaw
        here = self._clearance(x, y)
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
                    worst = min(worst, self._clearance(px, py))
                end = self._clearance(px, py)
                if worst >= here - ESCAPE_MOVE_LOSS_M and end > best:
                    best, best_move = end, (left, right)
        return best_move

    def _sweep_clearance(self, angle: float) -> tuple[int, float]:
        """Over an in-place turn by `angle` [rad] about the base origin (the measured drift of the
        turning centre is not modelled): how many footprint samples come within 0.05 m of an
        obstacle cell, and the least clearance [m]."""
        x, y, yaw = self.pose.x, self.pose.y, self.pose.yaw
        n = max(2, int(abs(angle) / SWEEP_STEP_RAD) + 1)
        worst, hits = math.inf, 0
        for k in range(n + 1):
            a = yaw + angle * k / n
            c, s_ = math.cos(a), math.sin(a)
            for fx, fy in FOOTPRINT_PTS:
                d = self._clearance(x + c * fx - s_ * fy, y + s_ * fx + c * fy)
                hits += d < SWEEP_HIT_M
                worst = min(worst, d)
        return hits, worst

    def _turn_done(self):
        """For MotionModel.follow: done turn_check_after_s after the heading error fell below sharp_turn_rad."""
        state = {"after": None}
        sharp, after_ticks = self.s.sharp_turn_rad, self.s.turn_check_after_s * CONTROL_HZ

        def done(c):
            active = wrap_angle(c.e_theta - math.pi) if c.reverse else c.e_theta
            if state["after"] is None and abs(active) < sharp:
                state["after"] = 0
            if state["after"] is not None:
                state["after"] += 1
                return state["after"] > after_ticks
            return False

        return done

    def turn_is_safe(self, cmd) -> bool:
        """Would the follower's own turn (from this command until the heading error is below
        0.3 rad, then turn_check_after_s more) keep turn_safe_m of clearance? Tried on the motion
        model; one answer per tracked waypoint and path (a turn is not re-tried every tick)."""
        key = (self.path_no, self.follower.index, cmd.reverse)
        if key in self._turn_checked:
            return self._turn_checked[key]
        model = self._model()
        if model is None:
            return False  # no model: the drive's geometric checks decide
        model.sync(self.w)
        worst = model.follow(copy.deepcopy(self.follower), (cmd.left, cmd.right), self.s.turn_check_s, self._turn_done())
        ok = worst >= self.s.turn_safe_m
        self._turn_checked[key] = ok
        self.turn_checks.append(round(worst, 3))
        return ok

    def _follow_on(self, model, max_s: float, done) -> float | None:
        """The least clearance [m] while the follower (a copy, PID reset: as after a careful turn
        or a make-room move) drives on from the model's present state, until `done(command)` or
        max_s; None when the follower has nothing left to drive."""
        f = copy.deepcopy(self.follower)
        f.pid.reset()
        mx, my, myaw = model.pose()
        c = f.step(mx, my, myaw, 0.0, 1.0 / CONTROL_HZ)
        if c.done:
            return None
        return model.follow(f, (c.left, c.right), max_s, done)

    def _follow_after(self, model) -> float:
        """The least clearance [m] in the turn_check_after_s the follower drives after a turn."""
        worst = self._follow_on(model, self.s.turn_check_after_s, lambda cmd: False)
        return math.inf if worst is None else worst

    def careful_turn(self, e_theta: float) -> bool:
        """Near furniture, turn in place the way whose swept footprint keeps the most clearance:
        face the waypoint (forward) or put the rear to it (reverse), turning left or right. With a
        motion model each way is tried there first, with the follower's drive for
        turn_check_after_s after it (and none is taken that comes within turn_safe_m of
        anything); without one, the footprint is swept about the base origin."""
        if self.careful_turns >= self.s.careful_turns_per_drive:
            return False
        s = self.params.turn_speed
        model = self._model()
        options = []
        for mode, e in (("forward", e_theta), ("reverse", wrap_angle(e_theta - math.pi))):
            for angle in (e, e - 2 * math.pi if e > 0 else e + 2 * math.pi):
                if model is not None:
                    model.sync(self.w)
                    worst = model.spin(angle, s, abs(angle) / MEASURED["turn_rate_rad_s"] + SPIN_SLACK_S)
                    worst = min(worst, self._follow_after(model))
                    options.append(((-round(worst, 2), abs(angle)), angle, mode, worst))
                else:
                    hits, worst = self._sweep_clearance(angle)
                    options.append(((hits, -round(worst, 2), abs(angle)), angle, mode, worst))
        default = min(options, key=lambda o: abs(o[1]))  # what the follower would do (about)
        best = min(options, key=lambda o: o[0])
        if model is not None:
            if best[3] < self.s.turn_safe_m:
                return False  # every way touches or nearly: make room first
        elif best is default or best[0][:2] >= default[0][:2]:
            return False  # the usual turn is as good as any
        self.careful_turns += 1
        angle = best[1]
        sgn = 1.0 if angle > 0 else -1.0
        t_end = self._t() + abs(angle) / MEASURED["turn_rate_rad_s"] + SPIN_SLACK_S
        turned, prev = 0.0, self.pose.yaw
        while self._t() < t_end and abs(turned) < abs(angle) - self.s.spin_stop_short_rad:
            self._tick(-sgn * s, sgn * s)
            turned += wrap_angle(self.pose.yaw - prev)
            prev = self.pose.yaw
        self._tick(0.0, 0.0)
        self._event("careful_turn", "turn near furniture", mode=best[2], planned_deg=round(math.degrees(angle), 1),
                    turned_deg=round(math.degrees(turned), 1), swept_clearance_m=round(best[3], 3),
                    usual_clearance_m=round(default[3], 3), checked_on="model" if model else "footprint sweep")
        self.follower.pid.reset()
        return True

    def make_room(self) -> bool:
        """Before an in-place turn near furniture: drive (straight or gently curved) to where there is room to turn.

        With a motion model: the shortest straight move (make_room_steps_m, forward or back) after
        which the follower's own turn keeps turn_safe_m of clearance, both tried on the model;
        the path is kept (the model tried the turn on it). Without one: the move that gains the
        most map clearance, then a replan."""
        if self.made_room >= self.s.make_room_per_drive:
            return False
        x, y = self.pose.x, self.pose.y
        here = self._clearance(x, y)
        if here >= self.s.turn_clearance_m:
            return False
        model = self._model()
        if model is not None:
            return self._make_room_on_model(model, here)
        move = self._escape_move()
        if move is None:
            return False  # no short move gains clearance here
        self.made_room += 1
        moved, best = self._drive_for_clearance(move, self.s.make_room_m)
        self._event("make_room", "in-place turn with %.2f m clearance" % here,
                    direction="forward" if move[0] + move[1] > 0 else "back", moved_m=moved,
                    clearance_m=round(self._clearance(self.pose.x, self.pose.y), 3))
        self.replan("made room to turn")  # the old waypoints may now lie behind the robot
        return True

    def _make_room_on_model(self, model, here: float) -> bool:
        for d in self.s.make_room_steps_m:
            for v in (self.s.make_room_speed, -self.s.make_room_speed):
                model.sync(self.w)
                worst, n_on = model.straight(v, d)
                if worst < self.s.turn_safe_m:
                    continue
                after = self._follow_on(model, self.s.turn_check_s, self._turn_done())
                if after is None or after < self.s.turn_safe_m:
                    continue
                self.made_room += 1
                start, c0 = (self.pose.x, self.pose.y), self.w.collisions
                for k in range(n_on + self.s.make_room_brake_ticks):  # the move the model made, tick for tick
                    self._tick(v, v) if k < n_on else self._tick(0.0, 0.0)
                self._event("make_room", "in-place turn with %.2f m clearance" % here,
                            direction="forward" if v > 0 else "back",
                            moved_m=round(math.dist(start, (self.pose.x, self.pose.y)), 3),
                            clearance_m=round(self._clearance(self.pose.x, self.pose.y), 3),
                            checked_on="model", new_contacts=self.w.collisions - c0)
                self.follower.pid.reset()
                return True
        return False

    def _drive_for_clearance(self, move, max_m: float):
        """Apply `move` until room_target_m clearance, max_m driven, clearance falling, or time out."""
        start, t_end = (self.pose.x, self.pose.y), self._t() + max_m / ROOM_SPEED_S + 1.0
        best = self._clearance(*start)
        touching0 = self.w.touching()
        while self._t() < t_end and math.dist(start, (self.pose.x, self.pose.y)) < max_m:
            c = self._clearance(self.pose.x, self.pose.y)
            if c >= self.s.room_target_m or c < best - ESCAPE_MOVE_LOSS_M:
                break
            best = max(best, c)
            self._tick(*move)
            if self.w.touching() - touching0:
                break
        self._tick(0.0, 0.0)
        return round(math.dist(start, (self.pose.x, self.pose.y)), 3), best

    def _clearance(self, x, y) -> float:
        c = self.cg.to_cell((x, y))
        return float(self.cg.dist[c]) if self.cg.in_bounds(c) else 0.0

    def escape(self, why: str) -> bool:
        """Leave a tight spot (the footprint closer than escape_below_m to furniture) before any
        turn: the primitive sequence the motion model finds (MotionModel.plan_escape), made in
        the world, then a replan from where it ends. False when not needed or not possible."""
        if self.escapes >= self.s.escape_attempts:
            return False
        model = self._model()
        if model is None:
            return False
        model.sync(self.w)
        c0 = model.clearance()
        # the first escape leaves a tight spot (self.s.escape_to_m); a second one, where the follower
        # would still touch something from there, goes farther (self.s.escape_far_m)
        target = self.s.escape_to_m if self.escapes == 0 else self.s.escape_far_m
        if c0 >= (self.s.escape_below_m if self.escapes == 0 else self.s.escape_far_m):
            return False
        if self._follower_clears(model):
            return False  # tight, but the follower's own first self.s.escape_check_s touch nothing: no detour
        model.sync(self.w)  # the check moved the model
        self.escapes += 1
        touching0 = self.w.touching()
        seq, predicted, touches = model.plan_escape(self._clearance, target_m=target, touching=touching0)
        if not seq:
            self._event("escape", why, ok=False, clearance_m=round(c0, 3), detail="no move gains clearance")
            return False
        c_prev = self.w.collisions
        n_on = int(round(self.s.primitive_s * CONTROL_HZ))
        n_all = int(round((self.s.primitive_s + self.s.primitive_brake_s) * CONTROL_HZ))
        done = []
        for name in seq:
            left, right = PRIMITIVES[name]
            for k in range(n_all):
                self._tick(left, right) if k < n_on else self._tick(0.0, 0.0)
            done.append(name)
            if self.w.collisions - c_prev > touches:
                break  # the world differs from the model: stop, the drive's checks take over
        model.sync(self.w)
        self._event("escape", why, ok=True, moves=done, clearance_m=[round(c0, 3), round(model.clearance(), 3)],
                    predicted_m=round(predicted, 3), predicted_contacts=touches, new_contacts=self.w.collisions - c_prev)
        self.follower.pid.reset()
        self.replan("left a tight spot")
        return True

    def _follower_clears(self, model) -> bool:
        """Do the follower's next escape_check_s (from the synced state) keep turn_safe_m clear?"""
        f = copy.deepcopy(self.follower)
        cmd = f.step(self.pose.x, self.pose.y, self.pose.yaw, self.w.speed(), 1.0 / CONTROL_HZ)
        if cmd.done:
            return True
        return model.follow(f, (cmd.left, cmd.right), self.s.escape_check_s, lambda c: False) >= self.s.turn_safe_m
