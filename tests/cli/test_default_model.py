"""`run` and `chat` without --model take the best model present (models.toml `default_rank`), name
it on their first line, and `chat` on the embedded model hints at a better one. The command's
agent setup is replaced by one that records the model and stops, so nothing is loaded."""
import pytest
from typer.testing import CliRunner

from llmnav_local.cli.agents import EMBEDDED_HINT
from llmnav_local.errors import UserError
from llmnav_local.llm.config import EMBEDDED_MODEL, default_model, resolve_model

EMBEDDED_GGUF = resolve_model(EMBEDDED_MODEL).require_path()


@pytest.fixture()
def no_pulled_model(tmp_path, monkeypatch):
    """No model pulled: an empty home (its ~/.cache holds no GGUF), no $LLMNAV_MODEL."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    for name in ("LLMNAV_MODEL", "LLMNAV_MODELS", "LLMNAV_MODEL_DIR"):
        monkeypatch.delenv(name, raising=False)
    return tmp_path


def models_file(tmp_path, monkeypatch, text: str):
    path = tmp_path / "extra_models.toml"
    path.write_text(text, encoding="utf-8")
    monkeypatch.setenv("LLMNAV_MODELS", str(path))


def invoke(monkeypatch, *args):
    """The command up to its agent setup: (result, the model it would load)."""
    from llmnav_local.cli import chat, run
    from llmnav_local.cli.app import app

    seen = []

    def setup(model, *rest, **kw):
        seen.append(model)
        raise UserError("stopped before loading")

    monkeypatch.setattr(run, "agent_setup", setup)
    monkeypatch.setattr(chat, "agent_setup", setup)
    res = CliRunner().invoke(app, list(args), input="quit\n")
    return res, seen[0] if seen else None


def test_without_a_pulled_model_run_takes_the_embedded_one_and_says_so(no_pulled_model, monkeypatch):
    res, model = invoke(monkeypatch, "run", "go to the bed", "--scene", "bedroom")
    assert model == EMBEDDED_MODEL
    assert res.output.splitlines()[0] == (f"model: {EMBEDDED_MODEL} (the embedded one: no better model present; "
                                          "--model to choose)")
    assert EMBEDDED_HINT not in res.output  # the hint is chat's


def test_without_a_pulled_model_chat_hints_at_the_better_one(no_pulled_model, monkeypatch):
    res, model = invoke(monkeypatch, "chat", "--scene", "bedroom")
    assert model == EMBEDDED_MODEL
    lines = res.output.splitlines()
    assert lines[0].startswith(f"model: {EMBEDDED_MODEL} (")
    assert lines[1] == EMBEDDED_HINT
    assert "models pull qwen2.5-coder-1.5b" in EMBEDDED_HINT


def test_a_pulled_entry_of_a_higher_rank_is_chosen_and_named(no_pulled_model, monkeypatch):
    models_file(no_pulled_model, monkeypatch, f'[models.stand-in]\nfile = "{EMBEDDED_GGUF}"\ndefault_rank = 50\n')
    for command in (["run", "go to the bed"], ["chat"]):
        res, model = invoke(monkeypatch, *command, "--scene", "bedroom")
        assert model == "stand-in"
        assert res.output.splitlines()[0] == "model: stand-in (best present; --model to choose)"
        assert EMBEDDED_HINT not in res.output


def test_an_entry_cut_short_or_absent_or_unranked_is_passed_over(no_pulled_model, monkeypatch):
    size = EMBEDDED_GGUF.stat().st_size
    models_file(no_pulled_model, monkeypatch,
                f'[models.cut-short]\nfile = "{EMBEDDED_GGUF}"\nsize = {size + 1}\ndefault_rank = 90\n'
                f'[models.absent]\nfile = "{no_pulled_model / "none.gguf"}"\ndefault_rank = 80\n'
                f'[models.unranked]\nfile = "{EMBEDDED_GGUF}"\n'
                f'[models.right-size]\nfile = "{EMBEDDED_GGUF}"\nsize = {size}\ndefault_rank = 5\n')
    assert default_model() == ("right-size", "best present")


def test_an_explicit_model_is_taken_as_given_with_no_model_line(no_pulled_model, monkeypatch):
    models_file(no_pulled_model, monkeypatch, f'[models.stand-in]\nfile = "{EMBEDDED_GGUF}"\ndefault_rank = 50\n')
    res, model = invoke(monkeypatch, "run", "go to the bed", "--model", EMBEDDED_MODEL)
    assert model == EMBEDDED_MODEL
    assert not res.output.startswith("model:")


def test_llmnav_model_names_the_default(no_pulled_model, monkeypatch):
    models_file(no_pulled_model, monkeypatch, f'[models.stand-in]\nfile = "{EMBEDDED_GGUF}"\ndefault_rank = 50\n')
    monkeypatch.setenv("LLMNAV_MODEL", EMBEDDED_MODEL)
    res, model = invoke(monkeypatch, "chat")
    assert model == EMBEDDED_MODEL
    assert res.output.splitlines()[0] == f"model: {EMBEDDED_MODEL} (from $LLMNAV_MODEL; --model to choose)"


def test_a_negative_rank_is_refused(no_pulled_model, monkeypatch):
    models_file(no_pulled_model, monkeypatch, f'[models.x]\nfile = "{EMBEDDED_GGUF}"\ndefault_rank = -1\n')
    with pytest.raises(UserError, match=r"'default_rank' must be in \[0, 1000\]"):
        default_model()


def test_the_shipped_ranks_put_the_1_5b_model_above_the_embedded_one():
    from llmnav_local.llm.config import load_models

    _, models = load_models()
    assert models["qwen2.5-coder-1.5b"].default_rank > models[EMBEDDED_MODEL].default_rank > 0
