"""The package's layers, enforced: import-linter's contracts in pyproject.toml, and the agent layer
importing in a process where pybullet and llama_cpp cannot be imported."""
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINT = Path(sys.executable).parent / "lint-imports"


def lint(cwd: Path, pythonpath: Path | None = None) -> subprocess.CompletedProcess:
    env = {"PATH": "/usr/bin:/bin", "HOME": str(Path.home())}
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([str(LINT), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_import_contracts_hold():
    out = lint(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "4 kept, 0 broken" in out.stdout


def test_an_upward_import_breaks_the_layers(tmp_path):
    """A copy of the package where robotics imports the CLI: the layers contract must fail."""
    shutil.copytree(ROOT / "llmnav_local", tmp_path / "llmnav_local", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    grid = tmp_path / "llmnav_local" / "robotics" / "grid.py"
    grid.write_text(grid.read_text() + "\nfrom llmnav_local.cli.app import app  # an upward import\n")
    out = lint(tmp_path, pythonpath=tmp_path)
    assert out.returncode != 0
    assert "llmnav_local.robotics.grid -> llmnav_local.cli.app" in out.stdout
    assert "BROKEN" in out.stdout


def test_agent_imports_without_pybullet_and_llama_cpp():
    code = ("import sys\n"
            "for name in ('pybullet', 'pybullet_data', 'llama_cpp', 'matplotlib'):\n"
            "    sys.modules[name] = None  # any import of them now raises ImportError\n"
            "import llmnav_local.agent.loop, llmnav_local.agent.navtools, llmnav_local.agent.transcript\n"
            "import llmnav_local.llm.fakes, llmnav_local.llm.config, llmnav_local.robotics.grid\n"
            "print(sorted(m for m in sys.modules if m.startswith('llmnav_local.')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = out.stdout
    assert "llmnav_local.agent.loop" in loaded
    assert "llmnav_local.sim" not in loaded and "llmnav_local.llm.llama" not in loaded
