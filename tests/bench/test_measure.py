"""The measurement commands (`bench speed ...`, `bench soak ...`, `bench decide-summary`) on
something small: each prints its numbers, and the facts checked here could be false (a count, a
ratio computed from known profiles, a table byte for byte). Nothing here times anything."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "bench"
CLI = [sys.executable, "-m", "llmnav_local.cli"]


def cli(*args, timeout=180):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=timeout,
                          env=os.environ)


# --- bench speed ----------------------------------------------------------------------------------

def test_speed_core_plans_on_the_living_room_grid_and_navigates_every_kitchen_object():
    r = cli("bench", "speed", "core", "--plans", 10, "--scenes", "kitchen")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "living room grid 162x202 cells at 0.05 m, free 63.7 %"
    assert "over 10 random reachable pairs" in lines[1]
    m = re.fullmatch(r"waypoint reduction +mean ([\d.]+) % \(paper ~45 %\)", lines[3])
    assert m and 0 < float(m.group(1)) < 100
    assert re.match(r"navigate kitchen +SR (\d+)/10 ", lines[4])  # the kitchen's 10 objects
    assert lines[5].startswith("navigate all objects  SR ") and "/10 = " in lines[5]


def test_speed_core_without_scenes_prints_the_planning_numbers_only():
    r = cli("bench", "speed", "core", "--plans", 3, "--scenes", "none")
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.splitlines()) == 4 and "navigate" not in r.stdout


def test_speed_sim_runs_each_mode_in_its_own_process_on_the_same_trials():
    r = cli("bench", "speed", "sim", "--trials", 2, "--scenes", "kitchen")
    assert r.returncode == 0, r.stderr
    rows = {m.group(1): int(m.group(2)) for m in re.finditer(r"^  (faithful|fast),\S+ +(\d+) ", r.stdout, re.M)}
    assert set(rows) == {"faithful", "fast"}
    assert rows["faithful"] > 5 * rows["fast"]  # 240 Hz against 30 Hz physics: about 8x the steps
    assert ", 2 trials:" in r.stdout and "outcomes flipped: " in r.stdout


def test_speed_sim_refuses_a_bad_mode_before_any_work():
    r = cli("bench", "speed", "sim", "--modes", "faithful;warp")
    assert r.returncode == 1 and "error: LLMNAV_SIM='warp': start with a mode" in r.stderr


def test_speed_grammar_on_the_embedded_model():
    r = cli("bench", "speed", "grammar", "--model", "smollm2-135m", "--repeats", 1, "--tokens", 4)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "smollm2-135m: 4 tokens per case, best of 1, the prompt already in the KV cache"
    assert len(lines) == 7
    assert lines[1].startswith("  unconstrained greedy ") and lines[1].endswith(" 1.00x unconstrained")


def fake_run(first_turn_s):
    """subprocess.run for `run --profile`: writes the profile a run would; the first process of a
    KV folder is cold (first_turn_s[0]), later ones warm (first_turn_s[1])."""
    def run(cmd, **kw):
        out, kv = Path(cmd[cmd.index("--out") + 1]), Path(cmd[cmd.index("--cache-dir") + 1])
        warm = (kv / "state").exists()
        (kv / "state").write_text("")
        s = first_turn_s[1] if warm else first_turn_s[0]
        prof = {"steps": [{"model_s": s}, {"model_s": 0.5}], "rates": {"prompt_tok_s": 100.0, "gen_tok_s": 20.0},
                "prime": {"tokens": 1200, "source": "disk" if warm else "evaluated"}}
        (out / "profile_kitchen.json").write_text(json.dumps(prof))
        return SimpleNamespace(returncode=0, stdout="[Kitchen] task\nprofile (2 turns)\n  turn 0 ...\n", stderr="")
    return run


def test_speed_warm_sets_the_cold_first_turn_against_the_warm_ones(monkeypatch, capsys, tmp_path):
    from llmnav_local.bench import speed

    monkeypatch.setattr(speed.subprocess, "run", fake_run((6.0, 1.5)))
    speed.warm("smollm2-135m", 3, "go to the fridge", "kitchen", tmp_path)
    out = capsys.readouterr().out
    assert "--- process 1 (cold: empty cache), exit 0" in out and "--- process 3 (warm), exit 0" in out
    assert "first turn in the model: cold 6.00 s; warm 1.50, 1.50 s; ratio cold/warm 4.0x" in out
    assert "whole task in the model: cold 6.50 s; warm 2.00, 2.00 s" in out


def test_speed_room_times_a_room_the_cache_never_saw(monkeypatch, capsys, tmp_path):
    from llmnav_local.bench import speed

    seen = []
    run = fake_run((8.0, 2.0))
    monkeypatch.setattr(speed.subprocess, "run", lambda cmd, **kw: seen.append(cmd) or run(cmd, **kw))
    speed.new_room("smollm2-135m", "Take me to the desk", tmp_path)
    out = capsys.readouterr().out
    scenes = [cmd[cmd.index("--scene") + 1] for cmd in seen]
    assert scenes[0] == "bedroom" and scenes[1] == scenes[2] and scenes[1].endswith("speed_test_room.toml")
    assert 'name = "old ' in Path(scenes[1]).read_text()  # one object renamed: no cache entry matches it
    assert "empty cache 8.00 s, a new room 2.00 s, that room again 2.00 s; new room / empty cache 0.25x" in out


class Again:
    """The recorded kitchen run's outputs (tests/data/transcripts), from the top again when used up:
    every agent run of `latency` and `decoder` makes the same seven calls, with no model."""

    def __new__(cls):
        from llmnav_local.agent.transcript import load_transcript
        from llmnav_local.llm.fakes import QueuedModel

        _, steps, _ = load_transcript(ROOT / "tests" / "data" / "transcripts" / "kitchen_fridge.jsonl")
        raws = [s["raw"] for s in steps]

        class Model(QueuedModel):
            def complete(self, prompt, grammar=None, **kw):
                if not self.outputs:
                    self.enqueue(*raws)
                return super().complete(prompt, grammar, **kw)

        return Model(), len(raws)


def test_speed_latency_prints_every_turn_of_both_runs_and_the_reuse(capsys):
    from llmnav_local.bench.speed_agent import latency
    from llmnav_local.llm.config import ModelSpec

    model, n = Again()
    latency(ModelSpec(name="again", reasoning="off", max_steps=n), model)
    lines = capsys.readouterr().out.splitlines()
    turns = [ln for ln in lines if ln.startswith("run ")]
    assert len(turns) == 2 * n and turns[n].startswith("run 1 turn 0: ")
    reused = [int(re.search(r"reused +(\d+)", ln).group(1)) for ln in turns]
    assert reused[0] == 0 and reused[n] > 1000  # the second run finds the system prompt cached
    assert re.match(rf"cold first turn [\d.]+ s; warm turns median [\d.]+ s \(n={2 * n - 1}\)", lines[2 * n])
    assert lines[-1].startswith("system prompt + instruction (") and "re-used from the KV cache" in lines[-1]


def test_speed_decoder_alternates_the_two_decoders_on_the_same_tasks(capsys):
    from llmnav_local.bench.speed_agent import decoder
    from llmnav_local.llm.config import ModelSpec

    model, n = Again()
    decoder(ModelSpec(name="again", reasoning="off", max_steps=n), model)
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split('"')[0].split("'")[0].strip() for ln in lines[:6]] == ["llama.cpp", "skip forced"] * 3
    assert all(f"{n} steps" in ln for ln in lines[:6])
    assert lines[6].startswith("llama.cpp sampler ") and lines[6].endswith("x faster")
    assert model.skip_forced is True  # left as the agent runs it


def test_speed_warm_needs_two_runs():
    r = cli("bench", "speed", "warm", "--runs", 1)
    assert r.returncode == 1 and "error: --runs must be a whole number >= 2, got 1" in r.stderr


@pytest.mark.parametrize("command,needle", [("warm", "cold vs warm"), ("room", "never seen"),
                                            ("grammar", "grammar sampler"), ("latency", "KV cache"),
                                            ("decoder", "forced text"), ("sim", "faithful vs fast"),
                                            ("core", "A*")])
def test_each_speed_command_has_help(command, needle):
    r = cli("bench", "speed", command, "--help")
    assert r.returncode == 0 and needle in " ".join(r.stdout.split())


# --- bench soak -----------------------------------------------------------------------------------

def test_soak_bench_counts_the_trials_and_samples_the_memory():
    r = cli("bench", "soak", "bench", "--n", 3, "--scene", "kitchen")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("bench soak: 3 conventional trials (3 per scene: kitchen) in one process, ")
    assert re.match(r"  RSS \[MB\] +start \d+ \(1st record\)  middle \d+  end \d+ \(last record\)", lines[1])
    assert lines[3].startswith("    kitchen ")


def test_soak_chat_runs_n_instructions_after_a_warm_up(capsys):
    from llmnav_local.bench.soak import soak_chat
    from llmnav_local.robotics.scene import load_scene

    scene = load_scene("kitchen")
    told = []

    class Agent:
        session = SimpleNamespace(scene=scene)
        model = SimpleNamespace(_grammars=[1, 2])

        def run(self, text):
            told.append(text)
            return SimpleNamespace(steps=[0, 1, 2], arrived=len(told) % 2 == 0, stop="max_steps")

    closed = []
    soak_chat(Agent(), SimpleNamespace(name="stand-in"), SimpleNamespace(close=lambda: closed.append(1)), 10)
    names = [o.name for o in scene.objects]
    assert told[0] == f"take me to the {names[-1]}" and told[1:] == [f"take me to the {names[i % len(names)]}"
                                                                       for i in range(10)]
    out = capsys.readouterr().out
    assert out.startswith(f"chat soak: 10 instructions in one process, stand-in, kitchen ({len(names)} objects "
                          "cycled), 5 arrived, 30 model turns, ")
    assert "compiled grammars kept by the model: middle 2, end 2" in out
    assert closed == [1]


def test_soak_needs_at_least_one_item():
    r = cli("bench", "soak", "bench", "--n", 0)
    assert r.returncode == 1 and "error: --n must be a whole number >= 1, got 0" in r.stderr


# --- bench decide-summary -------------------------------------------------------------------------

TEST_ROWS = "results/decide-test-calibrated/decisions.jsonl"


def test_decide_summary_grouped_prints_the_grouped_table_byte_for_byte():
    """What results/decide-test-calibrated/grouped.py printed, saved before the command replaced it."""
    r = cli("bench", "decide-summary", TEST_ROWS, "--grouped")
    assert r.returncode == 0, r.stderr
    assert r.stdout.encode() == (DATA / "decide_grouped_test_calibrated.md").read_bytes()


def test_decide_summary_of_one_run_is_its_summary_md():
    r = cli("bench", "decide-summary", TEST_ROWS)
    assert r.returncode == 0, r.stderr
    assert r.stdout == (ROOT / "results" / "decide-test-calibrated" / "summary.md").read_text(encoding="utf-8")


def test_decide_summary_model_filter_keeps_one_model():
    r = cli("bench", "decide-summary", TEST_ROWS, "--model", "smollm2-135m")
    assert r.returncode == 0, r.stderr
    assert "| smollm2-135m |" in r.stdout and "| qwen2.5-coder-1.5b |" not in r.stdout


def test_decide_summary_rules_precision_decides_without_a_model():
    r = cli("bench", "decide-summary", "--rules-precision")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    for line, split in zip(lines, ("dev", "calibration")):
        m = re.fullmatch(split + r": decided without the model (\d+), right (\d+) = ([\d.]+); wrong by kind \{.*\}", line)
        assert m, line
        fired, right = int(m.group(1)), int(m.group(2))
        assert 0 < right <= fired and m.group(3) == f"{right / fired:.3f}"
    assert all(ln.split()[0] in ("dev", "calibration") and " -> " in ln for ln in lines[2:])


@pytest.mark.parametrize("args,needle", [
    ([], "give the decisions.jsonl of `bench decide`"),
    ([TEST_ROWS, "--grouped", "--rules-precision"], "two different tables"),
    ([TEST_ROWS, "--rules-precision"], "reads no ROWS file"),
    (["nowhere.jsonl"], "nowhere.jsonl: cannot read the decision rows"),
    ([TEST_ROWS, "--model", "gpt-9"], "holds no rows of model 'gpt-9'"),
])
def test_decide_summary_bad_input_is_one_error(args, needle):
    r = cli("bench", "decide-summary", *args)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and needle in errors[0], r.stderr
