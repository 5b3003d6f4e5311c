"""The paper's pipeline is unchanged: re-driving `--planner paper` records (trial format 1: six
kept in tests/data/bench/, one clean arrival and one drive that touched furniture per scene, out
of the 1,800 of that run) from their start to their target ends where they ended, with as many
collisions. The trial set changed since (format 2: starts where the
robot can turn in place); the pipeline did not."""
import json
import math
from pathlib import Path

import pytest

from llmnav_local.robotics.goals import Target
from llmnav_local.robotics.scene import load_scene
from llmnav_local.sim.navigate import Navigator

RECORDS = Path(__file__).resolve().parents[1] / "data" / "bench" / "paper_format1_sample.jsonl"


def _picked():
    out = [json.loads(line) for line in RECORDS.read_text().splitlines() if line.strip()]
    assert [(r["scene"], r["collisions"] > 0) for r in out] == [
        (s, touched) for s in ("living_room", "kitchen", "bedroom") for touched in (False, True)]
    return out


@pytest.mark.parametrize("rec", _picked(), ids=lambda r: r["id"])
def test_a_committed_paper_record_drives_the_same(rec):
    nav = Navigator(load_scene(rec["scene"]), planner="paper")
    try:
        res = nav.go(Target(xy=tuple(rec["target"])), start=tuple(rec["start"]))
        end = nav.world.get_husky_position()
    finally:
        nav.world.close()
    assert math.dist((end.x, end.y), rec["final"][:2]) < 1e-3
    assert res.drive.collisions == rec["collisions"]
