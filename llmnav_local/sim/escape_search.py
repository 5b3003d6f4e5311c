"""The start escape's beam search over wheel primitives on the motion model (MotionModel.plan_escape).

Search states are .bullet files in the process's scratch folder: an in-memory saveState
restored later does not replay a contact exactly as the uninterrupted motion does (the world
makes the latter).
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile

from llmnav_local.sim.profile import PROFILE
from llmnav_local.sim.scratch import scratch_dir

# (left, right) wheel speeds [m/s]: straight, in-place spins, pivots on one wheel, gentle arcs
PRIMITIVES = {"forward": (0.25, 0.25), "back": (-0.25, -0.25), "spin left": (-0.3, 0.3), "spin right": (0.3, -0.3),
              "pivot left": (0.0, 0.3), "pivot right": (0.3, 0.0), "back pivot left": (-0.3, 0.0),
              "back pivot right": (0.0, -0.3), "arc left": (0.1, 0.3), "arc right": (0.3, 0.1),
              "back arc left": (-0.3, -0.1), "back arc right": (-0.1, -0.3)}
SEEN_CELL_M = 0.02  # [m] states closer than this (and SEEN_YAW_DEG) count as one
SEEN_YAW_DEG = 4.0
OPENNESS_WEIGHT = 0.5  # rank: clearance plus this times the map's free distance (capped at OPENNESS_CAP_M)
OPENNESS_CAP_M = 1.0
EXPLORE_CAP_M = 0.5  # [m] the rank's bonus for distance moved counts up to this
TOUCH_GAIN_M = 0.02  # [m] a way out with one more touch must gain this much more clearance
START_FLOOR_M = 0.02  # [m] a touch-free way out comes no closer than min(start, this) ...
FLOOR_SLACK_M = 0.002  # [m] ... less this


class EscapeSearch:
    """One search from the model's synced state (the model's `_near` already set)."""

    def __init__(self, model, openness, target_m: float, touching: frozenset, c0: float):
        self.m, self.openness, self.target_m, self.touching, self.c0 = model, openness, target_m, touching, c0
        self.explore = model.settings.escape_explore
        self.folder = tempfile.mkdtemp(prefix="escape-", dir=scratch_dir())
        self.states: list[str] = []
        self.root = self.save()
        self.x0, self.y0, _ = model.pose()

    def save(self) -> str:
        path = os.path.join(self.folder, f"{len(self.states)}.bullet")
        with PROFILE.section("model_sync"):
            self.m.w.save_state(path)
        self.m.files += 1  # restored later: one more file the model's client keeps
        self.states.append(path)
        return path

    def close(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)

    def rank(self, end: float) -> float:
        x, y, _ = self.m.pose()
        return (end + OPENNESS_WEIGHT * min(OPENNESS_CAP_M, self.openness(x, y) if self.openness else 0.0)
                + self.explore * min(EXPLORE_CAP_M, math.hypot(x - self.x0, y - self.y0)))

    def _key(self, *extra) -> tuple:
        x, y, yaw = self.m.pose()
        return (round(x / SEEN_CELL_M), round(y / SEEN_CELL_M), round(yaw / math.radians(SEEN_YAW_DEG)) % 90, *extra)

    def _expand(self, frontier, allowed: int, floor: float, seen: set):
        """Every primitive from every frontier state: (a way out, None) or (None, candidates)."""
        cand = []
        for n0, _r, _cl, seq, st, tch in frontier:
            for name, (left, right) in PRIMITIVES.items():
                with PROFILE.section("model_sync"):
                    self.m.w.restore_state(st)
                worst, end, new, tch_end = self.m.rollout(left, right, tch)
                n = n0 + new
                if n > allowed or (allowed == 0 and worst < floor):
                    continue  # touched, or came closer to something than the start did
                k = self._key(n)
                if k in seen:
                    continue
                seen.add(k)
                if end >= self.target_m and not tch_end:
                    return (seq + [name], end, n), None
                cand.append((n, self.rank(end), end, seq + [name], self.save(), tch_end))
        return None, cand

    def search(self, allowed: int, floor: float, depth: int, beam: int) -> tuple[list[str], float, int]:
        """Beam search with up to `allowed` touches: (names, final clearance, touches)."""
        c0 = self.c0
        frontier = [(0, self.rank(c0), c0, [], self.root, self.touching)]
        best = (0, self.rank(c0) + 1e-3, c0, [])
        seen = {self._key()}
        for _ in range(depth):
            found, cand = self._expand(frontier, allowed, floor, seen)
            if found is not None:
                return found
            if not cand:
                break
            cand.sort(key=lambda t: (t[0], -t[1]))
            frontier = cand[:beam]
            for n, r, end, seq, _st, tch in cand:
                # the best way out that ends touching nothing; with touches allowed, one
                # that touches counts only when it gains at least 2 cm more
                gain = 0.0 if n <= best[0] else TOUCH_GAIN_M * (n - best[0])
                if not tch and r > best[1] + gain:
                    best = (n, r, end, seq)
        return best[3], best[2], best[0]

    def run(self, depth: int, beam: int) -> tuple[list[str], float, int]:
        """Touch-free first; then, while short of the target, with more touches allowed."""
        s = self.m.settings
        result = self.search(0, min(self.c0, START_FLOOR_M) - FLOOR_SLACK_M, depth, beam)
        for allowed in range(1, s.escape_max_touches + 1):
            if result[1] >= self.target_m:
                break
            other = self.search(allowed, -math.inf, s.escape_touch_depth, s.escape_touch_beam)
            if other[1] > result[1] + TOUCH_GAIN_M * (other[2] - result[2]):
                result = other
        return result
