"""Every LLMNAV_* setting is checked like an option, before anything slow starts: one `error:` line
naming the variable, what it must be and what it was, exit 1; an unknown name is one warning."""
import pytest

from faultkit import cli, one_line


@pytest.mark.parametrize("name, value, said", [
    ("LLMNAV_LOCAL_KV_MAX_MB", "lots", "LLMNAV_LOCAL_KV_MAX_MB must be a number of megabytes >= 0 (unset: 2048), got 'lots'"),
    ("LLMNAV_LOCAL_KV_MAX_MB", "-5", "LLMNAV_LOCAL_KV_MAX_MB must be a number of megabytes >= 0 (unset: 2048), got '-5'"),
    ("LLMNAV_LOCAL_KV_MAX_MB", "nan", "LLMNAV_LOCAL_KV_MAX_MB must be a number of megabytes >= 0 (unset: 2048), got 'nan'"),
    ("LLMNAV_LOCAL_THREADS", "many", "LLMNAV_LOCAL_THREADS must be a whole number in [1, 1024], got 'many'"),
    ("LLMNAV_LOCAL_THREADS", "0", "LLMNAV_LOCAL_THREADS must be a whole number in [1, 1024], got '0'"),
    ("LLMNAV_SIM", "warp", "LLMNAV_SIM='warp': start with a mode, one of faithful, fast"),
    ("LLMNAV_DEBUG", "yes", "LLMNAV_DEBUG must be 1 (show the traceback of an unexpected error) or 0, got 'yes'"),
    ("LLMNAV_MODELS", "{tmp}/nope.toml", "LLMNAV_MODELS={tmp}/nope.toml: no such models file"),
    ("LLMNAV_SCENES", "{tmp}/a_file", "LLMNAV_SCENES must be folders separated by ':'; {tmp}/a_file is a file"),
    ("LLMNAV_FAMILIES", "{tmp}:{tmp}/a_file", "LLMNAV_FAMILIES must be folders separated by ':'; {tmp}/a_file is a file"),
    ("LLMNAV_MODEL_DIR", "{tmp}/a_file", "LLMNAV_MODEL_DIR must be folders separated by ':'; {tmp}/a_file is a file"),
    ("LLMNAV_LANGUAGE", "Klingon!", "LLMNAV_LANGUAGE=Klingon!: language must be a name like 'en' or a path to a .toml file, got 'Klingon!'"),
    ("LLMNAV_LANGUAGE", "{tmp}/nope.toml", "LLMNAV_LANGUAGE={tmp}/nope.toml: no language file {tmp}/nope.toml"),
])
@pytest.mark.parametrize("command", [("scenes",), ("run", "take me to the bed", "--scene", "bedroom")])
def test_a_bad_setting_is_refused_before_any_work(tmp_path, name, value, said, command):
    (tmp_path / "a_file").write_text("x")
    r = cli(*command, "--out", tmp_path / "o", env={name: value.format(tmp=tmp_path)}) if command[0] == "run" \
        else cli(*command, env={name: value.format(tmp=tmp_path)})
    assert r.returncode == 1
    assert one_line(r.stderr, "error:") == "error: " + said.format(tmp=tmp_path)
    assert "loading" not in r.stderr and not (tmp_path / "o").exists()  # nothing started, nothing made


def test_an_unknown_setting_is_one_warning_and_the_command_runs(tmp_path):
    r = cli("scenes", env={"LLMNAV_LOCAL_KV_MAXMB": "10"})
    assert r.returncode == 0 and "bedroom" in r.stdout
    assert one_line(r.stderr, "warning:") == ("warning: LLMNAV_LOCAL_KV_MAXMB is not a setting of llmnav-local; "
                                              "ignored (did you mean LLMNAV_LOCAL_KV_MAX_MB?)")


def test_good_settings_pass(tmp_path):
    env = {"LLMNAV_LOCAL_KV_MAX_MB": "64.5", "LLMNAV_LOCAL_THREADS": "2", "LLMNAV_SIM": "fast", "LLMNAV_DEBUG": "0",
           "LLMNAV_LANGUAGE": "en",
           "LLMNAV_SCENES": f"{tmp_path}/missing:{tmp_path}", "LLMNAV_LOCAL_KV_DIR": str(tmp_path / "kv")}
    r = cli("scenes", env=env)
    assert r.returncode == 0 and r.stderr == "", r.stderr
