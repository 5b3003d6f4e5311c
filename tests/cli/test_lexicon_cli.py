"""`llmnav-local lexicon`: what grounding by kind makes of an instruction, on a WordNet and a
scene written by the test (subprocesses, as a user runs it; no model)."""
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "agent"))
from tiny_wordnet import FURNITURE, HALL, write_wordnet  # noqa: E402  (the test's own WordNet and scene)


def cli(*args, lexicon):
    env = {k: v for k, v in os.environ.items() if not k.startswith("LLMNAV_")}
    env["LLMNAV_LEXICON"] = str(lexicon)
    return subprocess.run([sys.executable, "-m", "llmnav_local.cli", "lexicon", *args], capture_output=True,
                          text=True, env=env, timeout=120)


def test_it_shows_the_phrase_its_sense_and_the_object_it_is_a_kind_of(tmp_path):
    folder = write_wordnet(tmp_path / "dict", FURNITURE)
    scene = tmp_path / "test_hall.toml"
    scene.write_text(HALL)
    r = cli("Take me to the settee.", "--scene", str(scene), lexicon=folder)
    assert r.returncode == 0, r.stderr
    assert f"WordNet noun database at {folder}" in r.stdout
    assert "settee: settle, settee - a long wooden bench with a back" in r.stdout
    assert "the bench: 'bench' (a kind of it, 1 step up)" in r.stdout
    assert "-> the bench (grounded by kind; no model asked)" in r.stdout
    r = cli("Take me to the seat.", "--scene", str(scene), lexicon=folder)
    assert "-> not grounded by kind" in r.stdout and "no object of the room within 4 steps" in r.stdout
    r = cli("Take me to the chest.", "--scene", str(scene), lexicon=folder)
    assert "names chest: decided by name" in r.stdout and "grounded by kind" not in r.stdout


def test_off_or_a_bad_folder_is_said_in_one_line_with_exit_1(tmp_path):
    r = cli(lexicon="none")
    assert r.returncode == 1 and "grounding by kind is off" in r.stdout and "Traceback" not in r.stderr
    r = cli("Go to the settee.", lexicon=tmp_path / "nowhere")
    assert r.returncode == 1 and r.stderr.startswith("error: LLMNAV_LEXICON") and "is not a folder" in r.stderr
    (tmp_path / "empty").mkdir()
    r = cli("Go to the settee.", lexicon=tmp_path / "empty")
    assert r.returncode == 1 and "is not a WordNet dict folder" in r.stderr and "Traceback" not in r.stderr
