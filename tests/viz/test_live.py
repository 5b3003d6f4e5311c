"""`--live`: the real commands serve the Foxglove WebSocket protocol, and a real client
(tests/viz/foxglove_client.py: websockets, frames decoded with each channel's own schema) gets what
the run's bag holds: the same poses, plans and agent steps, in order, stamped in simulation time.
Then playback of a bag, the latch, and the faults: a taken port, a viewer that leaves or never
comes, Ctrl-C, no SDK, flags without --live, bench."""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
pytest.importorskip("rosbags")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from llmnav_local.viz.messages import TOPICS  # noqa: E402
from foxglove_client import FoxgloveClient  # noqa: E402 (beside this file)

CLI = [sys.executable, "-m", "llmnav_local.cli"]
TRANSCRIPT = Path(__file__).parent.parent / "data" / "transcripts" / "kitchen_fridge.jsonl"
NAVIGATE = ["navigate", "--scene", "kitchen", "--to", "fridge", "--json"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_bag(folder):
    """{topic: [(log time ns, message)]}, decoded by rosbags from the bag's own schemas."""
    out = {}
    with AnyReader([Path(folder)], default_typestore=get_typestore(Stores.EMPTY)) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return out


def xy(msg) -> tuple[float, float]:
    p = msg.pose.pose.position
    return (p.x, p.y)


def start(args, port, cwd) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *args, "--live", "--live-port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd, env=os.environ)


def watch(port, topics, late=()) -> FoxgloveClient:
    """Subscribe to `topics` as soon as they are offered; once /odom flows, to the `late` ones too;
    then read until the server closes."""
    c = FoxgloveClient(f"ws://127.0.0.1:{port}")
    c.read_until(lambda c: all(t in c.channels for t in (*topics, *late)))
    c.subscribe(*topics)
    if late:
        c.read_until(lambda c: len(c.messages("/odom")) >= 10)
        c.subscribe(*late)
    c.read_to_close()
    return c


def finish(p: subprocess.Popen, timeout=180) -> tuple[str, str]:
    out, err = p.communicate(timeout=timeout)
    assert p.returncode in (0, 2) and "Traceback" not in err, err
    return out, err


@pytest.fixture(scope="module")
def navigate_live(tmp_path_factory):
    """navigate --live --live-wait, watched from the start (/map subscribed only once it drives)."""
    out = tmp_path_factory.mktemp("navlive")
    port = free_port()
    p = start([*NAVIGATE, "--out", str(out), "--live-wait"], port, out)
    c = watch(port, ["/odom", "/plan", "/plan_shortened", "/goal_distance", "/clock"], late=["/map", "/labels"])
    stdout, err = finish(p)
    summary = json.loads(stdout)
    return c, summary, read_bag(summary["bag"]), err


def test_navigate_live_streams_the_bags_poses_and_plan(navigate_live):
    c, summary, bag, err = navigate_live
    live = c.messages("/odom")
    assert len(live) == len(bag["/odom"]) > 100
    assert [xy(m) for _, m in live] == [xy(m) for _, m in bag["/odom"]]  # the same numbers, pose for pose
    assert [t for t, _ in live] == [t for t, _ in bag["/odom"]]  # log times: simulation time
    for topic in ("/plan", "/plan_shortened"):
        ((_, got),), ((_, want),) = c.messages(topic), bag[topic]
        assert [(p.pose.position.x, p.pose.position.y) for p in got.poses] == \
            [(p.pose.position.x, p.pose.position.y) for p in want.poses]
    assert [m.data for _, m in c.messages("/goal_distance")] == [m.data for _, m in bag["/goal_distance"]]
    assert c.messages("/goal_distance")[-1][1].data == pytest.approx(summary["final_dist_m"], abs=1e-3)
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in c.messages("/clock")]
    assert clock == sorted(set(clock)) and clock[-1] == live[-1][0]
    assert c.times and c.times[-1] == live[-1][0]  # the server's time is simulation time too
    assert err.count("live: connect Foxglove to ws://127.0.0.1:") == 1


def test_a_late_subscriber_gets_the_latched_map_and_labels(navigate_live):
    c, summary, bag, _ = navigate_live
    ((_, got),) = c.messages("/map")  # subscribed after the map went out: sent again to the newcomer
    ((_, want),) = bag["/map"]
    assert (got.info.width, got.info.height) == (want.info.width, want.info.height)
    assert list(got.data) == list(want.data)
    ((_, labels),) = c.messages("/labels")
    assert [m.text for m in labels.markers] == [m.text for m in bag["/labels"][0][1].markers]


def test_replay_live_streams_the_agents_steps_and_drive(tmp_path):
    """The agent loop with the transcript's recorded outputs (a queued model): steps and poses live."""
    port = free_port()
    p = start(["replay", str(TRANSCRIPT), "--out", str(tmp_path), "--live-wait"], port, tmp_path)
    c = watch(port, ["/odom", "/plan", "/agent/steps", "/agent/instruction", "/agent/log"])
    finish(p)
    (bag,) = tmp_path.glob("replay_kitchen_*/")
    recorded = read_bag(bag)
    assert [xy(m) for _, m in c.messages("/odom")] == [xy(m) for _, m in recorded["/odom"]]
    assert len(c.messages("/plan")) == len(recorded["/plan"]) >= 1
    lines = [json.loads(ln) for ln in TRANSCRIPT.read_text().splitlines()]
    steps = [ln for ln in lines if ln["type"] == "step"]
    got = [json.loads(m.data) for _, m in c.messages("/agent/steps")]
    assert [s["raw"] for s in got] == [s["raw"] for s in steps]
    assert [s["tool"] for s in got] == [(s["call"] or {}).get("tool") for s in steps]
    assert got == [json.loads(m.data) for _, m in recorded["/agent/steps"]]
    assert [t for t, _ in c.messages("/agent/steps")] == [t for t, _ in recorded["/agent/steps"]]
    ((_, instr),) = c.messages("/agent/instruction")
    assert json.loads(instr.data) == json.loads(recorded["/agent/instruction"][0][1].data)
    log = [m.msg for _, m in c.messages("/agent/log")]
    assert log and all(" -> " in line or line for line in log)
    assert log == [m.msg for _, m in recorded["/agent/log"]]


def test_replay_live_of_a_bag_sends_every_odom_in_order_at_its_pace(navigate_live, tmp_path):
    _, summary, bag, _ = navigate_live
    port = free_port()
    t0 = time.monotonic()
    p = start(["replay", summary["bag"], "--rate", "4", "--live-wait"], port, tmp_path)
    c = watch(port, ["/odom", "/map", "/cmd_vel"])
    finish(p)
    wall = time.monotonic() - t0
    assert [(t, xy(m)) for t, m in c.messages("/odom")] == [(t, xy(m)) for t, m in bag["/odom"]]
    assert len(c.messages("/cmd_vel")) == len(bag["/cmd_vel"]) and len(c.messages("/map")) == 1
    span = (bag["/odom"][-1][0] - bag["/odom"][0][0]) / 1e9
    assert wall > span / 4  # paced by the stamps, at 4x: not sent as fast as it could be
    assert not (tmp_path / "runs").exists()  # a playback runs nothing again and writes nothing


# --- faults ------------------------------------------------------------------------------------

def errors_of(r) -> list[str]:
    assert "Traceback" not in r.stderr, r.stderr
    return [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]


def test_a_taken_port_is_one_error_before_the_model_loads(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        for args in (["run", "go to the fridge", "--scene", "kitchen"], NAVIGATE):
            r = subprocess.run([*CLI, *args, "--out", str(tmp_path), "--live", "--live-port", str(port)],
                               capture_output=True, text=True, timeout=120, cwd=tmp_path)
            (err,) = errors_of(r)
            assert r.returncode == 1 and f"127.0.0.1:{port}" in err and "in use" in err, r.stderr
            assert "loading" not in r.stderr  # the model was never loaded
    assert not list(tmp_path.glob("*.png"))


def summary_of(stdout: str) -> dict:
    s = json.loads(stdout)
    return {k: v for k, v in s.items() if k not in ("wall_s", "png", "bag")}


def test_a_viewer_that_leaves_or_never_comes_changes_nothing(navigate_live, tmp_path):
    _, summary, bag, _ = navigate_live
    plain = subprocess.run([*CLI, *NAVIGATE, "--out", str(tmp_path / "plain")], capture_output=True, text=True,
                           timeout=120)
    assert plain.returncode == 0, plain.stderr
    # nobody watching
    alone = subprocess.run([*CLI, *NAVIGATE, "--out", str(tmp_path / "alone"), "--live", "--live-port",
                            str(free_port())], capture_output=True, text=True, timeout=120)
    assert alone.returncode == 0, alone.stderr
    # a viewer that subscribes, takes a few poses and disconnects mid-drive
    port = free_port()
    p = start([*NAVIGATE, "--out", str(tmp_path / "left"), "--live-wait", "--real-time"], port, tmp_path)
    c = FoxgloveClient(f"ws://127.0.0.1:{port}")
    c.read_until(lambda c: "/odom" in c.channels)
    c.subscribe("/odom")
    c.read_until(lambda c: len(c.messages("/odom")) >= 5)
    c.close()
    left, err = finish(p)
    assert p.returncode == 0
    expected = summary_of(plain.stdout)
    assert summary_of(alone.stdout) == expected and summary_of(left) == expected
    assert summary_of(json.dumps(summary)) == expected
    assert [xy(m) for _, m in read_bag(json.loads(left)["bag"])["/odom"]] == [xy(m) for _, m in bag["/odom"]]


def test_ctrl_c_closes_the_server(tmp_path):
    port = free_port()
    p = start([*NAVIGATE, "--out", str(tmp_path / "a"), "--live-wait"], port, tmp_path)
    c = FoxgloveClient(f"ws://127.0.0.1:{port}")  # connected, never subscribing: the command waits
    c.read_until(lambda c: "/odom" in c.channels)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    c.read_to_close(timeout=10)
    assert c.ws.close_code != 1006, c.ws.close_code  # a close frame came (1006: the connection was cut off)
    again = subprocess.run([*CLI, *NAVIGATE, "--out", str(tmp_path / "b"), "--live", "--live-port", str(port)],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr  # the port is free for the next run


def test_without_the_sdk_live_is_one_error_and_the_rest_runs(tmp_path):
    no_sdk = [sys.executable, "-c", "import sys; sys.modules['foxglove'] = None\n"
              "from llmnav_local.cli.app import main; sys.argv[0] = 'llmnav-local'; main()"]
    r = subprocess.run([*no_sdk, *NAVIGATE, "--out", str(tmp_path), "--live"], capture_output=True, text=True,
                       timeout=120)
    (err,) = errors_of(r)
    assert r.returncode == 1 and "pip install 'llmnav-local[live]'" in err
    r = subprocess.run([*no_sdk, *NAVIGATE, "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr  # no --live: no server, the SDK never imported


@pytest.mark.parametrize("args, says", [
    (["navigate", "--to", "fridge", "--live-port", "9000"], "--live-port needs --live"),
    (["navigate", "--to", "fridge", "--real-time"], "--real-time needs --live"),
    (["navigate", "--to", "fridge", "--live", "--live-port", "70000"], "--live-port must be a port number"),
    (["replay", str(TRANSCRIPT), "--live", "--rate", "2"], "--rate is for replay --live of a bag"),
    (["bench", "--quick", "--live"], "bench has no --live: it runs many worlds at once"),
])
def test_bad_live_flags_are_one_error(args, says, tmp_path):
    r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    (err,) = errors_of(r)
    assert r.returncode == 1 and says in err, r.stderr
    assert not list(tmp_path.iterdir())  # nothing was run


def test_the_layout_is_written_and_shows_the_streamed_topics(tmp_path):
    r = subprocess.run([*CLI, "live-layout", str(tmp_path / "l.json")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    layout = json.loads((tmp_path / "l.json").read_text())
    panels = layout["configById"]
    assert {k.split("!")[0] for k in panels} >= {"3D", "Log", "Plot"}
    shown = set(panels["3D!room"]["topics"]) | {panels["Log!agent"]["topicToRender"]}
    shown |= {p["value"].split(".")[0] for k, v in panels.items() if k.startswith("Plot") for p in v["paths"]}
    assert shown <= set(TOPICS) and {"/map", "/costmap", "/plan_shortened", "/labels", "/odom"} <= shown
    assert {"/odom", "/goal_distance"} <= {p["value"].split(".")[0] for k, v in panels.items()
                                           if k.startswith("Plot") for p in v["paths"]}
    r = subprocess.run([*CLI, "live-layout", str(tmp_path / "l.json")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and len(errors_of(r)) == 1  # never overwritten


@pytest.mark.slow
def test_run_live_with_the_embedded_model_streams_its_transcript(tmp_path):
    """The real SmolLM2-135M and the real simulator: what a viewer got is the run's transcript and bag."""
    port = free_port()
    p = start(["run", "go to the fridge", "--scene", "kitchen", "--max-steps", "8", "--temperature", "0",
               "--threads", "1", "--out", str(tmp_path), "--live-wait"], port, tmp_path)
    c = watch(port, ["/odom", "/plan", "/agent/steps"])
    finish(p, timeout=600)
    (transcript,) = tmp_path.glob("transcript_*.jsonl")
    steps = [json.loads(ln) for ln in transcript.read_text().splitlines() if json.loads(ln)["type"] == "step"]
    got = [json.loads(m.data) for _, m in c.messages("/agent/steps")]
    assert [s["raw"] for s in got] == [s["raw"] for s in steps] and len(steps) >= 3
    assert [s["observation"] for s in got] == [s["observation"] for s in steps]
    recorded = read_bag(transcript.with_suffix(""))
    assert [xy(m) for _, m in c.messages("/odom")] == [xy(m) for _, m in recorded["/odom"]]
    assert len(c.messages("/plan")) == len(recorded["/plan"])
