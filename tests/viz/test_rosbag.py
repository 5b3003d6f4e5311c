"""The ROS 2 bags, read back with `rosbags`, a reader this project did not write, with no message
types of its own (Stores.EMPTY): every type comes from the schemas inside the bag.

A real simulator run (conventional navigation, no model) is written and read back: topics, types,
counts, the /odom trajectory against the drive's own to 1 mm, the map against the grid, the stamps.
Then `bench --record` (a bag per trial, its last pose the record's), and the agent's bags (a replay
writes one, and `replay` reads it back to the same drive)."""
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags")
pytest.importorskip("mcap_ros2")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from llmnav_local.robotics.goals import parse_target  # noqa: E402
from llmnav_local.robotics.scene import load_scene  # noqa: E402
from llmnav_local.viz.bag import TOPICS, write_bag  # noqa: E402
from llmnav_local.viz.recorder import RunRecorder  # noqa: E402
from llmnav_local.viz.ros_msgs import schema_text  # noqa: E402

MM = 1e-3
TRANSCRIPT = Path(__file__).parent.parent / "data" / "transcripts" / "kitchen_fridge.jsonl"
CLI = [sys.executable, "-m", "llmnav_local.cli"]


def read(folder):
    """{topic: [(log time ns, message)]} and {topic: type}, decoded from the bag's own schemas."""
    out, types = {}, {}
    with AnyReader([Path(folder)], default_typestore=get_typestore(Stores.EMPTY)) as r:
        for c in r.connections:
            types[c.topic] = c.msgtype
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return out, types


def yaw_error(q, yaw: float) -> float:
    """|yaw of quaternion q - yaw|, wrapped to [0, pi] [rad]."""
    d = 2 * math.atan2(q.z, q.w) - yaw
    return abs((d + math.pi) % (2 * math.pi) - math.pi)


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.parametrize("msgtype", sorted(set(TOPICS.values())))
def test_the_schemas_are_the_ros2_definitions(msgtype):
    """What the bag embeds is what ROS 2 Jazzy defines (rosbags' own copy of the definitions), and
    the same wire layout in Humble (Marker gained a constant only)."""
    assert schema_text(msgtype) == get_typestore(Stores.ROS2_JAZZY).generate_msgdef(msgtype, ros_version=2)[0]
    humble = get_typestore(Stores.ROS2_HUMBLE).generate_msgdef(msgtype, ros_version=2)[0]
    humble = re.sub(r"^byte (\w+=)", r"uint8 \1", humble, flags=re.M)  # Log's constants: one byte either way
    assert schema_text(msgtype).replace("int32 ARROW_STRIP=12\n", "") == humble


@pytest.fixture(scope="module")
def kitchen_run(tmp_path_factory):
    """navigate --scene kitchen --to fridge, from a start that needs a turn, recorded."""
    from llmnav_local.sim.navigate import Navigator

    scene = load_scene("kitchen")
    folder = tmp_path_factory.mktemp("bag") / "kitchen_fridge"
    with Navigator(scene) as nav:
        rec = RunRecorder(scene, nav.world)
        res = nav.go(parse_target(scene, "fridge"), start=(-1.0, -1.0, math.pi))
        rec.detach()
        rec.add_nav_result(res, nav.grid)
        write_bag(rec, folder)
        grid = nav.grid
    msgs, types = read(folder)
    return scene, grid, res, folder, msgs, types


def test_topics_types_and_counts(kitchen_run):
    scene, grid, res, folder, msgs, types = kitchen_run
    n = len(res.drive.trajectory)  # the start, then one pose per control step and the brake
    expected = {"/map": 1, "/costmap": 1, "/scene": 1, "/labels": 1, "/plan": 1, "/plan_shortened": 1,
                "/goal_pose": 1, "/odom": n, "/goal_distance": n, "/tf": n, "/cmd_vel": n - 1}
    if res.drive.collisions:
        expected["/collisions"] = res.drive.collisions
    assert {t: len(m) for t, m in msgs.items()} == expected
    assert types == {t: TOPICS[t] for t in expected}
    assert n > 100 and res.success


def test_odom_is_the_driven_trajectory(kitchen_run):
    scene, grid, res, folder, msgs, types = kitchen_run
    odom = [m for _, m in msgs["/odom"]]
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in odom])
    assert np.abs(xy - np.array(res.drive.trajectory)).max() < MM
    last = odom[-1].pose.pose
    f = res.drive.final
    assert math.dist((last.position.x, last.position.y), (f.x, f.y)) < MM
    assert yaw_error(last.orientation, f.yaw) < 1e-3
    assert {(m.header.frame_id, m.child_frame_id) for m in odom} == {("odom", "base_link")}
    # the twist is the robot's own (in base_link): its forward speed over time adds up to the distance driven
    speeds = [m.twist.twist.linear.x for m in odom]
    assert max(abs(v) for v in speeds) < 1.2
    assert sum(abs(v) for v in speeds) / 30 == pytest.approx(res.drive.distance_m, rel=0.05)
    # /tf: map -> odom (identity: ground truth), odom -> base_link at the /odom pose
    for (_, tf), m in zip(msgs["/tf"], odom):
        (a, b) = tf.transforms
        assert (a.header.frame_id, a.child_frame_id, b.header.frame_id, b.child_frame_id) == \
            ("map", "odom", "odom", "base_link")
        assert (a.transform.translation.x, a.transform.translation.y, a.transform.rotation.w) == (0.0, 0.0, 1.0)
        assert b.transform.translation.x == m.pose.pose.position.x
    # /cmd_vel is the PID's wheel command as (v, yaw rate): it drove, and stopped for the brake
    cmds = [m for _, m in msgs["/cmd_vel"]]
    assert max(abs(c.linear.x) for c in cmds) > 0.3 and cmds[-1].linear.x == 0.0 and cmds[-1].angular.z == 0.0


def test_the_map_decodes_to_the_grid(kitchen_run):
    scene, grid, res, folder, msgs, types = kitchen_run
    (_, m), = msgs["/map"]
    assert (m.info.height, m.info.width) == grid.shape and m.info.resolution == pytest.approx(grid.resolution)
    assert (m.info.origin.position.x, m.info.origin.position.y) == pytest.approx(grid.origin)
    cells = m.data.reshape(m.info.height, m.info.width)
    assert set(np.unique(cells)) == {0, 100}
    assert np.array_equal(cells == 100, grid.cells == 1)
    assert m.header.frame_id == "map"
    # the plans: the A* cells' centres and the shortened waypoints, in the map frame
    (_, plan), = msgs["/plan"]
    (_, short), = msgs["/plan_shortened"]
    (_, goal), = msgs["/goal_pose"]
    assert np.allclose([(p.pose.position.x, p.pose.position.y) for p in plan.poses], res.plan.waypoints)
    assert np.allclose([(p.pose.position.x, p.pose.position.y) for p in short.poses], res.shortened)
    assert (goal.pose.position.x, goal.pose.position.y) == pytest.approx(res.goal_xy)


def test_the_scene_markers_name_the_furniture(kitchen_run):
    scene, grid, res, folder, msgs, types = kitchen_run
    (_, arr), = msgs["/scene"]
    by_ns = {}
    for mk in arr.markers:
        by_ns.setdefault(mk.ns, []).append(mk)
    assert len(by_ns["walls"]) == 4
    assert [mk.text for mk in by_ns["labels"]] == [o.name for o in scene.objects]
    for mk, o in zip(by_ns["furniture"], scene.objects):
        assert mk.type == (3 if o.shape == "cylinder" else 1)  # CYLINDER, CUBE
        assert (mk.pose.position.x, mk.pose.position.y) == pytest.approx(o.centre)
        assert (mk.scale.x, mk.scale.y, mk.scale.z) == pytest.approx(o.size)


def test_stamps_are_simulation_time_and_monotonic(kitchen_run):
    scene, grid, res, folder, msgs, types = kitchen_run
    every = sorted((t, topic) for topic, ms in msgs.items() for t, _ in ms)
    with AnyReader([Path(folder)], default_typestore=get_typestore(Stores.EMPTY)) as r:
        in_file_order = [t for _, t, _ in r.messages()]
    assert in_file_order == sorted(in_file_order)
    odom_t = [t for t, _ in msgs["/odom"]]
    assert all(b > a for a, b in zip(odom_t, odom_t[1:]))  # one pose per step, strictly later
    assert every[0][0] == 0 and every[-1][0] == pytest.approx(res.drive.sim_time_s * 1e9, abs=1e6)
    assert (odom_t[1] - odom_t[0]) == pytest.approx(1e9 / 30, abs=1)  # the control rate, 30 Hz
    for topic, ms in msgs.items():
        for t, m in ms:
            if hasattr(m, "header"):
                assert stamp_ns(m) == t, topic


def test_metadata_yaml_is_a_rosbag2_folder(kitchen_run):
    """`rosbags.rosbag2.Reader` reads the folder by its metadata.yaml, as `ros2 bag info` does."""
    scene, grid, res, folder, msgs, types = kitchen_run
    assert sorted(p.name for p in folder.iterdir()) == ["kitchen_fridge.mcap", "metadata.yaml"]
    with Reader(folder) as r:
        assert r.message_count == sum(len(m) for m in msgs.values())
        assert {c.topic: c.msgcount for c in r.connections} == {t: len(m) for t, m in msgs.items()}
        durability = {c.topic: c.ext.offered_qos_profiles[0].durability.name for c in r.connections}
        assert r.ros_distro == "jazzy"
    assert durability["/map"] == durability["/scene"] == "TRANSIENT_LOCAL"  # latched
    assert durability["/odom"] == "VOLATILE"


def test_bench_record_writes_a_bag_per_trial_ending_at_the_records_pose(tmp_path):
    from llmnav_local.bench.runner import run_bench

    run = run_bench(tmp_path, scenes="kitchen,bedroom", methods="conventional", trials=3, progress=False,
                    record=True)
    bags = sorted((tmp_path / "bags").iterdir())
    assert len(run.records) == 6 and len(bags) == 6
    plain = run_bench(tmp_path / "plain", scenes="kitchen,bedroom", methods="conventional", trials=3, progress=False)
    assert [{**r, "wall_s": 0} for r in plain.records] == [{**r, "wall_s": 0} for r in run.records]  # recording changes nothing
    assert not (tmp_path / "plain" / "bags").exists()
    for rec in run.records:
        folder = tmp_path / "bags" / f"{rec['id']}_conventional"
        msgs, _ = read(folder)
        last = msgs["/odom"][-1][1].pose.pose
        x, y, yaw = rec["final"]
        assert math.dist((last.position.x, last.position.y), (x, y)) < MM, rec["id"]
        assert yaw_error(last.orientation, yaw) < 1e-3
        assert len(msgs.get("/collisions", [])) == rec["collisions"]


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """`replay` of a recorded transcript writes a bag; `replay` of that bag drives the same way."""
    out = tmp_path_factory.mktemp("replay")
    runs = []
    for source, dest in ((TRANSCRIPT, out / "a"), (None, out / "b")):
        if source is None:
            (source,) = (out / "a").glob("replay_kitchen_*/")
        r = subprocess.run([*CLI, "replay", str(source), "--out", str(dest)], capture_output=True, text=True,
                           timeout=180, cwd=out, env=os.environ)
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stdout + r.stderr
        (bag,) = dest.glob("replay_kitchen_*/")
        runs.append((r.stdout, bag))
    return runs


def test_an_agent_bag_holds_its_steps_and_replays(replayed):
    lines = [json.loads(ln) for ln in TRANSCRIPT.read_text().splitlines()]
    header, steps = lines[0], [ln for ln in lines if ln["type"] == "step"]
    (out_a, bag_a), (out_b, bag_b) = replayed
    msgs, _ = read(bag_a)
    (_, instr), = msgs["/agent/instruction"]
    assert json.loads(instr.data)["instruction"] == header["instruction"]
    got = [json.loads(m.data) for _, m in msgs["/agent/steps"]]
    assert [s["raw"] for s in got] == [s["raw"] for s in steps]
    assert [s["tool"] for s in got] == [(s["call"] or {}).get("tool") for s in steps]
    # each step at the simulation time its tool finished: the drive's step comes after its poses
    drive_step = next(t for t, m in msgs["/agent/steps"] if json.loads(m.data)["tool"] == "motion_control")
    assert drive_step == msgs["/odom"][-1][0]
    # the bag of the bag's replay: the same drive, pose for pose
    again, _ = read(bag_b)
    a = [(m.pose.pose.position.x, m.pose.pose.position.y) for _, m in msgs["/odom"]]
    b = [(m.pose.pose.position.x, m.pose.pose.position.y) for _, m in again["/odom"]]
    assert len(a) == len(b) and np.abs(np.array(a) - np.array(b)).max() < MM
    assert out_a.splitlines()[-2] == out_b.splitlines()[-2]  # "robot at (3.09, 1.89), ..."


def test_an_agent_runs_bag_and_its_transcript_agree(tmp_path):
    """The agent in the simulator (the recorded transcript's outputs replayed in-process): the bag's
    /odom is every drive's trajectory, and ends at the final pose its new transcript names (1 mm)."""
    from llmnav_local.agent.config import AgentConfig
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session
    from llmnav_local.agent.transcript import load_transcript, replay_model, save_transcript, transcript_header
    from llmnav_local.sim.world import World

    model, h = replay_model(TRANSCRIPT)
    cfg = AgentConfig(**{**h["config"], "grammar": False, "reasoning": "off", "max_steps": len(model.outputs)})
    scene = load_scene("kitchen")
    with World(scene) as world:
        session = Session(scene, world)
        rec = RunRecorder(scene, world)
        rec.sample_pose()
        agent = Agent(model, session, cfg)
        res = agent.run(h["instruction"], on_event=rec.events(session))
        rec.detach()
    rec.add_agent_run(transcript_header(res, scene="kitchen", model="m", config=cfg), res.steps)
    write_bag(rec, tmp_path / "bag")
    path = save_transcript(tmp_path / "t.jsonl", res, scene="kitchen", model="m", config=cfg)
    _, saved_steps, result = load_transcript(path)
    msgs, _ = read(tmp_path / "bag")
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for _, m in msgs["/odom"]])
    driven = [tuple(session.drives[0]["trajectory"][0])]
    for d in session.drives:
        driven += [tuple(p) for p in d["trajectory"][1:]]
    assert len(session.drives) == 1 and np.abs(xy - np.array(driven)).max() < MM
    final = result["drives"][-1]["final_pose"]
    assert math.dist(xy[-1], (final["x"], final["y"])) < MM
    assert [json.loads(m.data)["raw"] for _, m in msgs["/agent/steps"]] == [s["raw"] for s in saved_steps]
    (_, grid_msg), = msgs["/map"]  # the agent's own map, from create_grid_map
    (grid,) = session.maps.values()
    assert np.array_equal(grid_msg.data.reshape(grid.shape) == 100, grid.cells == 1)
    assert len(msgs["/plan"]) == len(session.paths)


# --- the commands ----------------------------------------------------------------------------

NO_MCAP_CLI = [sys.executable, "-c", "import sys; sys.modules['mcap'] = None\n"
               "from llmnav_local.cli.app import main; sys.argv[0] = 'llmnav-local'; main()"]


def errors_of(r) -> list[str]:
    assert "Traceback" not in r.stderr, r.stderr
    return [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]


def test_navigate_writes_its_bag_beside_the_picture(tmp_path):
    r = subprocess.run([*CLI, "navigate", "--scene", "kitchen", "--to", "fridge", "--json", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120, env=os.environ)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    bag, png = Path(summary["bag"]), Path(summary["png"])
    assert bag == png.with_suffix("") and sorted(p.name for p in bag.iterdir()) == sorted([f"{bag.name}.mcap", "metadata.yaml"])
    msgs, _ = read(bag)
    last = msgs["/odom"][-1][1].pose.pose.position
    assert summary["final_dist_m"] == pytest.approx(math.dist((last.x, last.y), summary["goal"]), abs=MM)
    # a navigate bag has no agent steps: replay says so
    r = subprocess.run([*CLI, "replay", str(bag), "--out", str(tmp_path / "r")], capture_output=True, text=True,
                       timeout=60, env=os.environ)
    assert r.returncode == 1 and len(errors_of(r)) == 1 and "no agent steps" in errors_of(r)[0]


def test_a_damaged_bag_is_one_error(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    r = subprocess.run([*CLI, "replay", str(bad)], capture_output=True, text=True, timeout=60, env=os.environ,
                       cwd=tmp_path)
    assert r.returncode == 1 and len(errors_of(r)) == 1 and "not a readable ROS 2 bag" in errors_of(r)[0]


def test_without_the_ros_extra_navigate_runs_and_bench_record_says_what_to_install(tmp_path):
    r = subprocess.run([*NO_MCAP_CLI, "navigate", "--scene", "kitchen", "--to", "fridge", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120, env=os.environ)
    assert r.returncode == 0 and "pip install 'llmnav-local[ros]'" in r.stderr and "ROS 2 bag" not in r.stdout
    assert [p.suffix for p in tmp_path.iterdir()] == [".png"]
    r = subprocess.run([*NO_MCAP_CLI, "bench", "--method", "conventional", "--trials", "1", "--scene", "kitchen",
                        "--record", "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=120,
                       env=os.environ)
    assert r.returncode == 1 and errors_of(r) == ["error: --record writes ROS 2 bags, which needs "
                                                  "pip install 'llmnav-local[ros]'"]


# the CLI with llama.cpp replaced by a model that answers with the recorded transcript's outputs, twice
TWICE_CLI = [sys.executable, "-c", f"""
import json, sys
from llmnav_local.llm import load
from llmnav_local.llm.fakes import QueuedModel
raws = [json.loads(ln)["raw"] for ln in open({str(TRANSCRIPT)!r}) if '"type": "step"' in ln]
load.load_model = lambda spec, **kw: QueuedModel().enqueue(*raws, *raws)
from llmnav_local.cli.app import main
sys.argv[0] = "llmnav-local"
main()
"""]


def test_a_chat_is_one_bag_and_its_replay_replays_every_instruction(tmp_path):
    r = subprocess.run([*TWICE_CLI, "chat", "--scene", "kitchen", "--reasoning", "off", "--out", str(tmp_path)],
                       input="go to the fridge\ntake me to the fridge\nquit\n", capture_output=True, text=True,
                       timeout=120, env=os.environ)
    assert r.returncode == 0 and r.stdout.count("completed: Arrived at the fridge") == 2, r.stdout + r.stderr
    (bag,) = tmp_path.glob("chat_kitchen_*/")
    msgs, _ = read(bag)
    assert [json.loads(m.data)["instruction"] for _, m in msgs["/agent/instruction"]] == \
        ["go to the fridge", "take me to the fridge"]
    steps = [json.loads(m.data) for _, m in msgs["/agent/steps"]]
    assert [s["instruction_no"] for s in steps] == [0] * 7 + [1] * 7
    assert [t for t, _ in msgs["/agent/instruction"]][1] == msgs["/agent/steps"][6][0]  # the second begins after the first
    r2 = subprocess.run([*CLI, "replay", str(bag), "--out", str(tmp_path / "r")], capture_output=True, text=True,
                        timeout=120, env=os.environ)
    assert r2.returncode == 0, r2.stderr
    robot_at = [ln for ln in r.stdout.splitlines() if "robot at" in ln]
    assert len(robot_at) == 2 and robot_at == [ln for ln in r2.stdout.splitlines() if "robot at" in ln]


AGENT_CALLS = ["<create_grid_map>\n</create_grid_map>",
               "<plan_global_path>\n<map_id>map1</map_id>\n<goal>{goal}</goal>\n</plan_global_path>",
               "<motion_control>\n<path_id>path1</path_id>\n</motion_control>",
               "<attempt_completion>\n<result>Arrived.</result>\n</attempt_completion>"]


def test_bench_record_of_agent_trials_holds_their_steps_and_final_pose(tmp_path):
    from collections import deque

    from llmnav_local.agent.config import AgentConfig
    from llmnav_local.bench.runner import run_bench
    from llmnav_local.llm.fakes import QueuedModel

    model = QueuedModel(deque(), name="queued")
    for goal in ("bed", "desk"):
        model.enqueue(*(c.format(goal=goal) for c in AGENT_CALLS))
    run = run_bench(tmp_path, scenes="bedroom", methods="agent", models="queued", agent_trials=2, families="object",
                    model_factory=lambda name: model, progress=False, record=True,
                    agent_config=AgentConfig(reasoning="off", guard=False, max_steps=6))
    assert len(run.records) == 2
    for rec in run.records:
        msgs, _ = read(tmp_path / "bags" / f"{rec['id']}_agent_queued")
        (_, instr), = msgs["/agent/instruction"]
        assert json.loads(instr.data)["instruction"] == rec["instruction"]
        assert [json.loads(m.data)["tool"] for _, m in msgs["/agent/steps"]] == \
            ["create_grid_map", "plan_global_path", "motion_control", "attempt_completion"]
        last = msgs["/odom"][-1][1].pose.pose
        assert math.dist((last.position.x, last.position.y), rec["final"][:2]) < MM
        assert yaw_error(last.orientation, rec["final"][2]) < 1e-3
        first = msgs["/odom"][0][1].pose.pose.position
        assert math.dist((first.x, first.y), rec["start"][:2]) < 0.02  # the start pose, settled on its wheels
