"""The bench's own profile (issue #23): where the workers' time went, the physics floor and the
yardstick wall / floor, in BenchRun.profile, bench.json and the CLI's last lines."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from llmnav_local.bench.records import read_manifest
from llmnav_local.bench.runner import run_bench
from llmnav_local.sim.profile import SECTIONS, Profile, bench_profile, format_profile, merge, physics_floor


def test_sections_are_exclusive_and_add_up_to_the_whole_time():
    p = Profile()
    t0 = time.perf_counter()
    time.sleep(0.02)  # other
    prev = p.switch("physics")
    time.sleep(0.03)
    with p.section("scan"):  # nested: its time is the scan's, not the physics'
        time.sleep(0.02)
    time.sleep(0.01)
    p.switch(prev)
    snap = p.snapshot()
    wall = time.perf_counter() - t0
    sec = snap["seconds"]
    assert set(sec) == {"other", "physics", "scan"}
    assert 0.04 <= sec["physics"] < 0.04 + 0.02 and 0.02 <= sec["scan"] < 0.02 + 0.02
    assert sec["other"] >= 0.02
    assert snap["total_s"] == pytest.approx(sum(sec.values())) and snap["total_s"] <= wall
    assert snap["calls"]["physics"] == 2 and snap["calls"]["scan"] == 1  # entries: switches into each


def test_the_floor_and_the_ratio():
    a = {"seconds": {"physics": 30.0, "planning": 5.0, "other": 5.0}, "calls": {"physics": 10}, "total_s": 40.0}
    b = {"seconds": {"physics": 10.0, "other": 10.0}, "calls": {"physics": 5}, "total_s": 20.0}
    m = merge([a, b])
    assert m["seconds"] == {"physics": 40.0, "planning": 5.0, "other": 15.0} and m["total_s"] == 60.0
    assert physics_floor(40.0, 2) == 20.0
    p = bench_profile([a, b], wall_s=31.0, workers=2, trials=7)
    assert p["physics_floor_s"] == 20.0 and p["wall_over_physics"] == pytest.approx(1.55)
    assert p["physics_share"] == pytest.approx(40 / 60, abs=1e-4) and list(p["sections_s"]) == ["physics", "planning", "other"]
    text = format_profile(p)
    assert "wall / physics floor = 1.55x" in text and "planning" in text


def _check(prof, workers: int, trials: int):
    assert prof["workers"] == workers and prof["trials"] == trials
    sec = prof["sections_s"]
    assert set(sec) <= set(SECTIONS)
    for k in ("physics", "world_io", "controller", "checks", "planning", "setup", "other"):
        assert sec.get(k, 0.0) > 0.0, k
    assert 0.0 < prof["physics_share"] < 1.0
    assert sum(sec.values()) == pytest.approx(prof["worker_s"], abs=0.01 + 0.001 * len(sec))
    # the sections of every worker fit in the run's wall time (each worker ran within it)
    assert prof["worker_s"] <= prof["wall_s"] * workers + 0.01
    assert prof["physics_floor_s"] == pytest.approx(prof["physics_s"] / workers, abs=0.002)
    assert prof["wall_over_physics"] >= 1.0  # no run beats its physics floor


@pytest.mark.parametrize("workers", [1, 2])
def test_the_run_profiles_itself(tmp_path, workers):
    run = run_bench(tmp_path, scenes="kitchen", methods="conventional", trials=6, workers=workers, progress=False)
    _check(run.profile, workers, 6)
    assert read_manifest(tmp_path)["profile"] == run.profile  # and bench.json holds it
    # a resumed run with nothing left to do has no profile (nothing ran now); bench.json keeps the last
    again = run_bench(tmp_path, scenes="kitchen", methods="conventional", trials=6, workers=workers, progress=False)
    assert again.new == 0 and again.profile is None
    assert read_manifest(tmp_path)["profile"] == run.profile


def test_the_cli_prints_the_yardstick_and_with_profile_every_section(tmp_path):
    cmd = [sys.executable, "-m", "llmnav_local.cli", "bench", "--scene", "bedroom", "--method", "conventional",
           "--trials", "3", "--no-progress", "--out", str(tmp_path / "a")]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "wall / physics floor = " in out.stdout.splitlines()[-1]
    out = subprocess.run(cmd[:-1] + [str(tmp_path / "b"), "--profile"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "floor = physics / workers" in out.stdout and "model_physics" in out.stdout
    help_text = subprocess.run(cmd[:4] + ["--help"], capture_output=True, text=True, timeout=60,
                               env={**os.environ, "COLUMNS": "300"}).stdout
    words = " ".join(w for w in help_text.replace("│", " ").split())
    assert "physics floor is the seconds all workers spent in the world's PyBullet stepSimulation divided by" in words
