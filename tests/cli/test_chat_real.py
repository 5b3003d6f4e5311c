"""`chat` with the REAL embedded model, through the CLI as a user types it: a second instruction
cannot complete before its own drive, the report says what really happened, and `quit` ends
the session instead of being taken as an instruction. Real model on purpose: this is the
false-success scenario seen with it (it used to complete "now go to the fridge" without driving).

Plus, marked and skipped when its file is absent, the same for the 1.5B development model
(`llmnav-local models pull qwen2.5-coder-1.5b`).
"""
import re
import subprocess
import sys

import pytest

from llmnav_local.llm.config import resolve_model

pytestmark = pytest.mark.slow


def chat(model: str, lines: list[str], tmp_path, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "llmnav_local.cli", "chat", "--model", model, "--scene", "kitchen",
                           "--out", str(tmp_path), *flags], input="\n".join(lines) + "\n", capture_output=True,
                          text=True, timeout=900)


def reports(stdout: str) -> list[str]:
    """The final line of each instruction: 'completed: Arrived at the fridge (0.24 m ...).'"""
    return re.findall(r"^(completed|step_limit|errors|context): (.*)$", stdout, flags=re.M)


def check_two_instructions(out: subprocess.CompletedProcess) -> None:
    assert out.returncode == 0, out.stderr[-2000:]
    done = reports(out.stdout)
    assert len(done) == 2, out.stdout[-3000:]  # "quit" was not a third instruction
    second = out.stdout.split("you> ")[2]
    # the second instruction drove before it completed, and its report is about its own goal only
    assert second.index("<motion_control>") < second.index("<attempt_completion>")
    assert done[1][0] == "completed" and "dining table" not in done[1][1]
    assert done[1][1].startswith(("Arrived at the fridge (", "Did not reach the fridge"))


def test_chat_with_the_embedded_model(tmp_path):
    out = chat("smollm2-135m", ["take me to the dining table", "now go to the fridge", "quit"], tmp_path)
    check_two_instructions(out)


QWEN = resolve_model("qwen2.5-coder-1.5b")


@pytest.mark.skipif(QWEN.path() is None or not QWEN.path().exists(),
                    reason="the 1.5B model is not here: llmnav-local models pull qwen2.5-coder-1.5b")
def test_chat_with_the_development_model(tmp_path):
    """An implicit need: the model may be sure (it drives to the fridge; the next line, "the
    fridge", is then a third instruction) or ask (the next line answers it): either way the need's
    own drive ends at the fridge, and "bye" ends the session."""
    out = chat("qwen2.5-coder-1.5b", ["Take me to the dining table, please.", "I'm thirsty.", "the fridge", "bye"],
               tmp_path, "--ask")
    assert out.returncode == 0, out.stderr[-2000:]
    done = reports(out.stdout)
    asked = len(done) == 2
    assert len(done) == (2 if asked else 3), out.stdout[-3000:]
    second = out.stdout.split("you> ")[2]
    assert second.index("<motion_control>") < second.index("<attempt_completion>")
    assert done[1][0] == "completed" and done[1][1].startswith("Arrived at the fridge ("), done
