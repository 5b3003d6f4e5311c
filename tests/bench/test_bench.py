"""The benchmark harness: seeded trials, instruction ground truth, resume, agent records, report."""
from __future__ import annotations

import math
from pathlib import Path
import shutil
from collections import deque
from types import SimpleNamespace

import numpy as np
import pytest
import typer
from typer.testing import CliRunner
from conftest import terminate_after_records

from llmnav_local.agent.config import AgentConfig
from llmnav_local.robotics.astar import reachable_mask
from llmnav_local.cli.bench import register
from llmnav_local.bench.instructions import TaskBuilder, load_families, parse_family
from llmnav_local.bench.reference import ReferencePlanner
from llmnav_local.bench.report import write_report
from llmnav_local.bench.metrics import record_goals_reached, record_success, understood
from llmnav_local.bench.run_trial import TRAJECTORY_EVERY, Job, _record
from llmnav_local.bench.records import RECORDS_FILE, TIMING_FIELDS, read_records
from llmnav_local.bench.runner import run_bench
from llmnav_local.bench.trialset import N_STARTS, N_TARGETS, START_MARGIN_M, SceneTrials, generate_trials
from llmnav_local.robotics import footprint
from llmnav_local.errors import UserError
from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, build_occupancy
from llmnav_local.robotics.goals import Target
from llmnav_local.sim.navigate import Navigator
from llmnav_local.llm.fakes import QueuedModel
from llmnav_local.robotics.scene import load_scene

SCENES = ("living_room", "kitchen", "bedroom")


@pytest.fixture(scope="module")
def planners():
    out = {}
    for name in SCENES:
        scene = load_scene(name)
        out[name] = (scene, build_occupancy(scene), ReferencePlanner(scene, radius_m=DEFAULT_INFLATION_M))
    return out


@pytest.fixture(scope="module")
def trials(planners):
    return {name: generate_trials(sc, 0, grid=g, ref=r) for name, (sc, g, r) in planners.items()}


@pytest.fixture(scope="module")
def builders(planners, trials):
    return {name: TaskBuilder(sc, trials[name], g, r) for name, (sc, g, r) in planners.items()}


def strip_timing(records):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records]


# --- trials -----------------------------------------------------------------------------------

def test_trials_are_the_papers_protocol(trials):
    for name, st in trials.items():
        assert len(st.starts) == N_STARTS and len(st.point) == N_STARTS * N_TARGETS == 600
        assert len(st.object) == N_STARTS * len(load_scene(name).objects)
        # round-robin: the first 10 point trials use every start once, with the same target
        assert [t.start_index for t in st.point[:10]] == list(range(10))
        assert len({t.goal_xy for t in st.point[:10]}) == 1
        assert len({t.goal_xy for t in st.point}) == N_TARGETS
        # every start meets every object exactly once
        assert len({(t.start_index, t.object) for t in st.object}) == len(st.object)


def test_trials_are_deterministic_for_a_seed_and_differ_for_another(planners, trials, tmp_path):
    scene, grid, ref = planners["bedroom"]
    again = generate_trials(scene, 0, grid=grid, ref=ref)
    assert again.to_json() == trials["bedroom"].to_json()
    other = generate_trials(scene, 1, grid=grid, ref=ref)
    assert other.starts != again.starts
    assert [t.goal_xy for t in other.point] != [t.goal_xy for t in again.point]
    path = again.save(tmp_path / "t.json")
    assert SceneTrials.load(path).to_json() == again.to_json()


def test_starts_lie_in_reachable_free_space_and_are_spread(planners, trials):
    for name, st in trials.items():
        scene, grid, ref = planners[name]
        reach = reachable_mask(grid.cells, grid.to_cell(scene.robot_start[:2]))
        for x, y, yaw in st.starts:
            assert reach[grid.to_cell((x, y))], (name, x, y)
            assert ref.is_free(x, y)
            assert -math.pi <= yaw <= math.pi
        xy = np.array([s[:2] for s in st.starts])
        gaps = [np.linalg.norm(xy - p, axis=1) for p in xy]
        nearest = min(np.sort(g)[1] for g in gaps)
        assert nearest > 1.0, f"{name}: two starts only {nearest:.2f} m apart"


def test_every_start_is_a_pose_the_robot_can_stand_in_and_turn_in(planners, trials):
    """Trial format 2: the Husky's footprint keeps the margin off furniture and walls at every
    heading it can turn to at each start (format 1 put 9 of the 30 bundled starts partly inside
    a table or a wall, and one could not be left without touching)."""
    for name, st in trials.items():
        scene = planners[name][0]
        for x, y, yaw in st.starts:
            assert footprint.clearance(scene, x, y, yaw) >= START_MARGIN_M, (name, x, y, yaw)
            turning = min(footprint.clearance(scene, x, y, yaw + a) for a in np.linspace(0, 2 * math.pi, 24))
            assert turning >= START_MARGIN_M, (name, x, y)
        assert st.meta["start_clearance_m"] == pytest.approx(footprint.RADIUS_M + START_MARGIN_M, abs=1e-4)


def test_an_old_format_trial_file_is_refused_with_a_clear_error(trials, tmp_path):
    import json

    data = trials["kitchen"].to_json()
    data["format"] = 1
    (tmp_path / "t.json").write_text(json.dumps(data))
    with pytest.raises(UserError, match="regenerate"):
        SceneTrials.load(tmp_path / "t.json")


def test_unreachable_share_is_of_the_papers_order(trials, capsys):
    shares = {name: st.unreachable_share for name, st in trials.items()}
    with capsys.disabled():
        print("\nunreachable point targets: " + ", ".join(f"{n} {100 * s:.1f}%" for n, s in shares.items())
              + " (paper, living room: 18.3%)")
    for name, share in shares.items():
        assert 0.05 <= share <= 0.60, (name, share)


def test_point_trial_labels_follow_the_reference(planners, trials):
    scene, grid, ref = planners["kitchen"]
    for t in trials["kitchen"].point[::37]:
        length = ref.shortest_length(t.start[:2], t.goal_xy)
        assert t.shortest_m == pytest.approx(length, abs=1e-4)
        assert t.reachable == (ref.is_free(*t.goal_xy) and math.isfinite(length))
    inside = [t for t in trials["kitchen"].point if not ref.is_free(*t.goal_xy)]
    assert inside and all(not t.reachable for t in inside)
    assert all(t.shortest_m is not None for t in inside)  # measured to the nearest free point


def test_object_truth_is_the_conventional_approach_point(planners, trials):
    scene, grid, ref = planners["living_room"]
    with Navigator(scene) as nav:
        for t in trials["living_room"].object[::9]:
            _, goal = nav.plan_to(Target(obj=scene.object(t.object)), t.start[:2])
            assert t.goal_xy == pytest.approx(goal, abs=1e-4), t.id


# --- instructions -----------------------------------------------------------------------------

def test_shipped_families_load():
    fams = load_families()
    assert {"coordinates", "object", "alias", "implicit", "spatial", "multi"} <= set(fams)
    assert all(f.templates and f.description for f in fams.values())


def test_coordinates_instructions_carry_the_point(builders, trials):
    fam = load_families()["coordinates"]
    tasks = builders["bedroom"].build(fam, 30)
    for task, trial in zip(tasks, trials["bedroom"].point):
        assert task.trial == trial.id and task.goal_xy == trial.goal_xy
        assert task.goals == [{"object": None, "xy": list(trial.goal_xy)}]
        assert f"{trial.goal_xy[0]}" in task.instruction and f"{trial.goal_xy[1]}" in task.instruction


def test_object_and_alias_instructions_name_the_truth(builders, planners):
    fams = load_families()
    scene = planners["living_room"][0]
    for task in builders["living_room"].build(fams["object"], 40):
        assert f"the {task.goals[0]['object']}" in task.instruction
    aliases = builders["living_room"].build(fams["alias"], 60)
    for task in aliases:
        alias = task.meta["alias"]
        assert alias in task.instruction and scene.find(alias).name == task.goals[0]["object"]
        assert alias != task.goals[0]["object"]
    couch = [t for t in builders["living_room"].build(fams["alias"]) if t.meta["alias"] == "couch"]
    assert couch and all(t.goals[0]["object"] == "sofa" for t in couch)


def test_implicit_instructions_map_a_need_to_its_only_object(builders, planners):
    fam = load_families()["implicit"]
    tasks = builders["kitchen"].build(fam)
    scene = planners["kitchen"][0]
    for t in tasks:
        owners = [o.name for o in scene.objects if t.meta["use"] in o.uses]
        assert owners == [t.goals[0]["object"]], (t.instruction, owners)
    thirsty = [t for t in tasks if "thirsty" in t.instruction]
    assert thirsty and {t.goals[0]["object"] for t in thirsty} == {"fridge"}
    # "sit" serves the sofa and the armchair: never asked in the living room
    lr = builders["living_room"].build(fam)
    assert "sit" not in {t.meta["use"] for t in lr}


def test_spatial_and_multi_truth(builders, planners):
    fams = load_families()
    scene, grid, _ = planners["bedroom"]
    for t in builders["bedroom"].build(fams["spatial"], 30):
        a, b = (scene.object(n) for n in t.meta["between"])
        mid = ((a.centre[0] + b.centre[0]) / 2, (a.centre[1] + b.centre[1]) / 2)
        assert t.goals[0]["xy"] == pytest.approx(mid, abs=1e-4)
        assert grid.is_free(grid.to_cell(t.goal_xy))  # judged at the nearest reachable free point
        assert math.dist(t.goal_xy, mid) < 1.5
    for t in builders["bedroom"].build(fams["multi"], 30):
        first, second = (g["object"] for g in t.goals)
        assert first != second
        assert t.instruction.index(f"the {first}") < t.instruction.index(f"the {second}")
        assert t.goal_xy == tuple(t.goals[1]["xy"])


def test_tasks_are_a_prefix_whatever_the_count(builders):
    for fam in load_families().values():
        few, many = builders["kitchen"].build(fam, 5), builders["kitchen"].build(fam, 25)
        assert [t.to_json() for t in few] == [t.to_json() for t in many[:5]]


def test_a_family_file_is_checked_and_users_can_add_one(tmp_path, monkeypatch):
    with pytest.raises(UserError, match=r"bad\.toml: templates: 'Go to \{place\}\.' must use exactly"):
        parse_family({"name": "bad", "kind": "object", "templates": ["Go to {place}."]}, "bad.toml")
    (tmp_path / "polite.toml").write_text('name = "polite"\nkind = "object"\ndescription = "polite"\n'
                                          'templates = ["Would you kindly take me to the {object}?"]\n')
    monkeypatch.setenv("LLMNAV_FAMILIES", str(tmp_path))
    fam = load_families()["polite"]
    assert fam.kind == "object" and fam.templates == ("Would you kindly take me to the {object}?",)


def test_understood_checks_the_last_goals_in_order():
    fridge, table = {"object": "fridge", "xy": [3.1, 2.1]}, {"object": "dining table", "xy": [-1, -1]}
    assert understood([fridge], [{"object": "sofa", "xy": None}, {"object": "fridge", "xy": None}])
    assert not understood([fridge], [{"object": "fridge", "xy": None}, {"object": "sofa", "xy": None}])
    assert understood([fridge, table], [fridge, fridge, table])
    assert not understood([fridge, table], [table, fridge])
    assert not understood([fridge, table], [table])
    point = {"object": None, "xy": [1.0, 2.0]}
    assert understood([point], [{"object": None, "xy": [1.3, 2.4]}])  # 0.5 m away
    assert not understood([point], [{"object": None, "xy": [1.4, 2.4]}])
    assert not understood([point], [{"object": "sofa", "xy": None}])


# --- runner -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def conventional_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("conv")
    return run_bench(out, scenes="bedroom", methods="conventional", trials=5, progress=False)


def test_conventional_records_have_the_metric_fields(conventional_run):
    recs = list(read_records(conventional_run.records_path).values())  # as written (the run holds them slim)
    assert [r["id"] for r in recs] == [f"bedroom-coordinates-{k:03d}" for k in range(5)]
    for r in recs:
        assert r["method"] == "conventional" and r["su"] is None and r["model"] is None
        assert r["final_dist_m"] == pytest.approx(math.dist(r["final"][:2], r["target"]), abs=1e-3)
        assert r["min_dist_m"] <= r["final_dist_m"] + 1e-9
        assert r["success"] == (r["final_dist_m"] <= 0.5)
        assert r["goals_reached"] == int(r["success"])  # one goal: the same rule as before
        assert r["path_length_m"] > 0 and len(r["trajectory"]) >= 2
        assert r["trajectory"][0] == pytest.approx(r["start"][:2], abs=0.1)  # settles a few cm


def test_a_killed_run_resumes_to_the_same_records(conventional_run, tmp_path):
    src = conventional_run.out
    shutil.copytree(src / "trials", tmp_path / "trials")
    lines = (src / RECORDS_FILE).read_text().splitlines(keepends=True)
    # killed after two trials, in the middle of writing the third
    (tmp_path / RECORDS_FILE).write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    assert len(read_records(tmp_path / RECORDS_FILE)) == 2
    resumed = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=5, progress=False)
    assert (resumed.new, resumed.resumed) == (3, 2)
    assert strip_timing(resumed.records) == strip_timing(conventional_run.records)
    assert len((tmp_path / RECORDS_FILE).read_text().splitlines()) == 5
    again = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=5, progress=False)
    assert again.new == 0


def test_two_workers_give_the_same_records(conventional_run, tmp_path):
    shutil.copytree(conventional_run.out / "trials", tmp_path / "trials")
    par = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=4, workers=2, progress=False)
    assert strip_timing(par.records) == strip_timing(conventional_run.records[:4])


def test_records_say_which_planner_ran_and_a_folder_holds_one_planner(conventional_run, tmp_path):
    from llmnav_local.errors import UserError

    assert {r["planner"] for r in conventional_run.records} == {"robust"}  # the bench's default
    assert all(isinstance(r["recoveries"], list) and r["replans"] >= 0 for r in conventional_run.records)
    with pytest.raises(UserError, match="robust planner"):
        run_bench(conventional_run.out, scenes="bedroom", methods="conventional", trials=5, progress=False,
                  planner="paper")
    shutil.copytree(conventional_run.out / "trials", tmp_path / "trials")
    paper = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=2, progress=False, planner="paper")
    # a paper record holds exactly the fields it held before planners existed, and its planner
    assert [r["planner"] for r in paper.records] == ["paper", "paper"]
    assert not any("recoveries" in r for r in paper.records)
    with pytest.raises(UserError, match="unknown planner"):
        run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=2, progress=False, planner="nav2")


CALLS = ["<create_grid_map>\n</create_grid_map>",
         "<plan_global_path>\n<map_id>map1</map_id>\n<goal>{goal}</goal>\n</plan_global_path>",
         "<motion_control>\n<path_id>path1</path_id>\n</motion_control>",
         "<attempt_completion>\n<result>Arrived.</result>\n</attempt_completion>"]


def test_agent_records_carry_su(conventional_run, builders, tmp_path):
    tasks = builders["bedroom"].build(load_families()["object"], 2)
    right, other = tasks[0].goals[0]["object"], tasks[1].goals[0]["object"]
    wrong = next(o.name for o in load_scene("bedroom").objects if o.name not in (right, other))
    model = QueuedModel(deque(), name="queued")
    for goal in (right, wrong):  # the first trial understood, the second not
        model.enqueue(*(c.format(goal=goal) for c in CALLS))
    run = run_bench(tmp_path, scenes="bedroom", methods="agent", models="queued", agent_trials=2,
                    families="object", model_factory=lambda name: model,
                    agent_config=AgentConfig(reasoning="off", guard=False, max_steps=6), progress=False)
    a, b = run.records
    assert (a["instruction"], b["instruction"]) == (tasks[0].instruction, tasks[1].instruction)
    assert (a["su"], b["su"]) == (True, False)
    assert a["goals"][0]["object"] == right and b["goals"][0]["object"] == wrong
    assert a["success"] and a["final_dist_m"] <= 0.5 and not b["success"]
    assert a["steps"] == b["steps"] == 4 and a["stop"] == "completed" and a["tokens"] > 0
    assert a["model"] == "queued" and a["family"] == "object" and a["path_length_m"] > 0
    # a queued model has no prefix to warm and ranks nothing: said as such, not left out
    assert a["prime"] == {"source": None, "shared": None, "evaluated": 0, "seconds": 0.0} and a["decide_tokens"] == 0
    # the report: one Table-1 row per scene x method
    rep = write_report(conventional_run.records + run.records, tmp_path / "report")
    for p in [rep.markdown, *rep.csv, *rep.png]:
        assert p.exists() and p.stat().st_size > 0
    table1 = rep.markdown.read_text().split("## Table 1")[1].split("##")[0]
    rows = [line for line in table1.splitlines() if line.startswith("| bedroom")]
    assert [r.split(" | ")[1] for r in rows] == ["conventional", "agent (queued)"]
    assert "| bedroom | agent (queued) | object | 2 |" in rep.markdown.read_text()
    assert {p.name for p in rep.png} == {"sr_spl.png", "trajectories_bedroom.png"}


def pose(xy):
    return SimpleNamespace(x=xy[0], y=xy[1], yaw=0.0)


def test_a_multi_record_succeeds_only_through_every_goal_in_order(builders):
    task = next(t for t in builders["bedroom"].build(load_families()["multi"], 30)
                if math.dist(t.start[:2], t.goals[0]["xy"]) > 1.5 and math.dist(*(g["xy"] for g in t.goals)) > 1.5)
    start, g1, g2 = tuple(task.start[:2]), tuple(task.goals[0]["xy"]), tuple(task.goals[1]["xy"])
    job = Job("k", "agent", "m", task)
    skipped = _record(job, pose(g2), [start] * 5 + [g2] * 5, math.inf, 0, 1.0)
    assert skipped["final_dist_m"] == 0.0 and not skipped["success"] and skipped["goals_reached"] == 0
    # within 0.4 m of goal 1 only at point 3, which the stored trajectory (every 5th) drops
    near = (g1[0] + 0.4, g1[1])
    passed = _record(job, pose(g2), [start] * 3 + [near] + [g2] * 6, math.inf, 0, 1.0)
    assert 3 % TRAJECTORY_EVERY and list(near) not in passed["trajectory"]
    assert passed["success"] and passed["goals_reached"] == 2
    assert record_success(passed) and record_goals_reached(passed) == 0  # the full trajectory decided
    stopped = _record(job, pose(near), [start, near], math.inf, 0, 1.0)
    assert not stopped["success"] and stopped["goals_reached"] == 1


def test_a_one_goal_record_keeps_the_final_distance_rule(builders):
    task = builders["kitchen"].build(load_families()["object"], 1)[0]
    goal, job = task.goal_xy, Job("k", "agent", "m", task)
    away = (goal[0] + 0.6, goal[1])
    passed = _record(job, pose(away), [task.start[:2], goal, away], math.inf, 0, 1.0)
    assert passed["final_dist_m"] == pytest.approx(0.6) and not passed["success"] and passed["goals_reached"] == 0
    ended = _record(job, pose((goal[0], goal[1] + 0.5)), [task.start[:2], goal], math.inf, 0, 1.0)
    assert ended["success"] and ended["goals_reached"] == 1


@pytest.mark.parametrize("pick", [[0], [0, 1], [0, 0], [0, 1, 2]])
def test_the_report_works_for_a_few_agent_records(conventional_run, tmp_path, pick):
    base = conventional_run.records
    agent = [base[i] | {"method": "agent", "model": "m", "goals": base[i]["truth"], "su": i % 2 == 0}
             for i in pick]
    rep = write_report(agent, tmp_path / "report")
    text = rep.markdown.read_text()
    assert f"| bedroom | m | {len(pick)} | {len(set(pick))} |" in text.split("## Table 2")[1]
    assert "cluster bootstrap" in text and "re-scored" not in text  # new records carry goals_reached
    assert all(p.stat().st_size > 0 for p in rep.png)


def test_the_report_says_which_records_it_re_scored(conventional_run):
    from llmnav_local.bench.report import _rescored

    new = conventional_run.records[:3]
    old = [{k: v for k, v in r.items() if k != "goals_reached"} for r in new]
    won = next(r for r in old if r["success"])
    won["truth"] = [{"object": "x", "xy": [99.0, 99.0]}, *won["truth"]]  # a first goal it never came near
    assert _rescored(new) == ""
    assert _rescored(old).startswith("3 records predate this rule") and "; 1 of them changed" in _rescored(old)


# --- command ----------------------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--scene", "attic"], "unknown scene attic; available: all, "),
    (["--method", "teleport"], "unknown method teleport; available: conventional, agent"),
    (["--method", "agent", "--families", "poetry"], "unknown instruction family poetry; available: "),
    (["--method", "agent", "--model", "no-such-model"], "unknown model 'no-such-model'"),
])
def test_bench_command_rejects_bad_names(args, message, tmp_path):
    app = typer.Typer()
    register(app)
    app.command("noop")(lambda: None)  # a second command keeps `bench` a named subcommand
    res = CliRunner().invoke(app, ["bench", *args, "--out", str(tmp_path)])
    assert res.exit_code == 1
    assert message in res.output and "Traceback" not in res.output


def test_agent_jobs_run_in_rounds_so_every_cell_is_equally_far(tmp_path):
    from llmnav_local.bench.runner import AGENT_ROUND, plan_jobs, resolve_families

    fams = resolve_families("object,alias")
    jobs, _ = plan_jobs(tmp_path, ["bedroom", "kitchen"], ["agent"], ["m"], 0, 2 * AGENT_ROUND + 3, fams, 0)
    cells = [(j.task.scene, j.task.family) for j in jobs]
    first_round = cells[: 4 * AGENT_ROUND]
    assert {c: first_round.count(c) for c in set(first_round)} == {
        ("bedroom", "object"): AGENT_ROUND, ("bedroom", "alias"): AGENT_ROUND,
        ("kitchen", "object"): AGENT_ROUND, ("kitchen", "alias"): AGENT_ROUND}
    assert [s for s, _ in first_round] == ["bedroom"] * 2 * AGENT_ROUND + ["kitchen"] * 2 * AGENT_ROUND
    assert len(jobs) == 4 * (2 * AGENT_ROUND + 3)  # the last round is short


def test_a_time_limit_stops_early_and_the_same_command_resumes(conventional_run, tmp_path):
    shutil.copytree(conventional_run.out / "trials", tmp_path / "trials")
    part = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=5, progress=False,
                     time_limit_s=1e-6)
    assert not part.complete and part.records == [] and part.planned == 5
    full = run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=5, progress=False)
    assert full.complete and full.new == 5
    assert strip_timing(full.records) == strip_timing(conventional_run.records)


def test_time_limit_must_be_positive(tmp_path):
    with pytest.raises(UserError, match="--time-limit"):
        run_bench(tmp_path, scenes="bedroom", methods="conventional", trials=1, progress=False, time_limit_s=0)


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc")
def test_terminating_a_background_run_stops_its_workers_and_keeps_the_records(tmp_path):
    import os
    import sys
    import time
    import uuid

    mark = uuid.uuid4().hex
    env = dict(os.environ, LLMNAV_TEST_MARK=mark)
    cmd = [sys.executable, "-m", "llmnav_local.cli", "bench", "--scene", "bedroom", "--method", "conventional",
           "--trials", "200", "--workers", "2", "--out", str(tmp_path), "--no-progress"]
    records = tmp_path / RECORDS_FILE
    terminate_after_records(cmd, env, records, wait_s=120)

    def marked(pid: str) -> bool:
        try:
            return mark.encode() in Path(f"/proc/{pid}/environ").read_bytes()
        except OSError:
            return False

    def orphans() -> list[str]:
        return [p for p in os.listdir("/proc") if p.isdigit() and marked(p)]

    deadline = time.time() + 10  # workers get a moment to exit; a live one after that is an orphan
    while orphans() and time.time() < deadline:
        time.sleep(0.1)
    assert orphans() == []  # no orphaned worker
    done = read_records(records)
    assert 2 <= len(done) < 200
    assert len(done) == len(records.read_text().splitlines())  # every line written is a whole record


def test_more_than_600_point_trials_begin_with_the_papers_600(tmp_path):
    """`--trials` above 600 draws more targets from the same seeded stream: the first 600 trials
    (and the unreachable share, the paper's measure) are those of a 600-trial set, and a saved
    600-trial set in the same --out is extended, not replaced by other trials."""
    import json as _json

    from llmnav_local.bench.runner import plan_jobs
    from llmnav_local.bench.trialset import MAX_POINT_TRIALS, N_TARGETS, SceneTrials, targets_for

    assert targets_for(1) == targets_for(600) == N_TARGETS and targets_for(601) == N_TARGETS + 1
    paper, _ = plan_jobs(tmp_path, ["bedroom"], ["conventional"], [], 600, 0, [], 0)
    saved = tmp_path / "trials" / "trials_bedroom.json"
    assert _json.loads(saved.read_text())["meta"]["n_targets"] == N_TARGETS
    share = SceneTrials.load(saved).unreachable_share
    longer, shares = plan_jobs(tmp_path, ["bedroom"], ["conventional"], [], 1005, 0, [], 0)
    assert len(paper) == 600 and len(longer) == 1005
    assert [j.task for j in longer[:600]] == [j.task for j in paper]
    assert len({j.task.id for j in longer}) == 1005  # new targets, new trial ids
    extended = SceneTrials.load(saved)
    assert extended.meta["n_targets"] == 101 and len(extended.point) == 1010
    assert shares["bedroom"] == share == extended.unreachable_share
    with pytest.raises(UserError, match="at most"):
        run_bench(tmp_path / "x", scenes="bedroom", methods="conventional", trials=MAX_POINT_TRIALS + 1,
                  progress=False)
