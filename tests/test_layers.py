"""The package's layers, enforced: import-linter's contracts in pyproject.toml, and the agent layer
importing in a process where pybullet and llama_cpp cannot be imported."""
import io
import re
import shutil
import tokenize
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
    assert "6 kept, 0 broken" in out.stdout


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


# --- no import loop anywhere in the package, imports inside functions counted ------------------
import ast  # noqa: E402

PACKAGE = ROOT / "llmnav_local"
OPTIONAL_EXTRAS = {"ray", "matplotlib"}  # a function may import these where it needs them


def _modules(pkg: Path) -> dict[str, Path]:
    out = {}
    for path in pkg.rglob("*.py"):
        parts = list(path.relative_to(pkg.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imported(node, module: str, is_package: bool, known) -> set[str]:
    """The package's modules an Import / ImportFrom node names (a package: its __init__)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            parent = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
            base = ".".join(parent + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
    out = set()
    for name in names:
        while name and name not in known:  # `import a.b.c` of a package's attribute: its module
            name = name.rpartition(".")[0]
        if name and name != module:
            out.add(name)
    return out


def import_graph(pkg: Path = PACKAGE) -> dict[str, set[str]]:
    """module -> the package's modules it imports, anywhere in the file (functions included)."""
    known = _modules(pkg)
    graph = {}
    for module, path in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        edges = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                edges |= _imported(node, module, path.name == "__init__.py", known)
        graph[module] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle [a, b, ..., a], or [] (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(m: str) -> list[str]:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (cyc := visit(n)):
                return cyc
        stack.pop()
        state[m] = 2
        return []

    for m in sorted(graph):
        if m not in state and (cyc := visit(m)):
            return cyc
    return []


def function_level_imports(pkg_dir: Path) -> list[str]:
    """`path:line name` (path relative to pkg_dir) of every import inside a function or method
    under pkg_dir, except those of optional extras."""
    out = []
    for path in sorted(pkg_dir.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, ast.Import):
                        names = [a.name for a in node.names]
                    elif isinstance(node, ast.ImportFrom):
                        names = [node.module or "."]
                    else:
                        continue
                    if not all(n.split(".")[0] in OPTIONAL_EXTRAS for n in names):
                        out.append(f"{path.relative_to(pkg_dir).as_posix()}:{node.lineno} {', '.join(names)}")
    return out


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert "llmnav_local.sim.drives.robust" in graph["llmnav_local.sim.drives"]  # the graph sees the drives
    assert find_cycle(graph) == []


def test_a_function_level_import_that_closes_a_loop_is_found(tmp_path):
    """The loop this test guards against (world -> drives -> robust drive -> motion model ->
    world), closed by an import inside a function, as it was before."""
    shutil.copytree(PACKAGE, tmp_path / "llmnav_local", ignore=shutil.ignore_patterns("__pycache__"))
    mm = tmp_path / "llmnav_local" / "sim" / "motion_model.py"
    mm.write_text(mm.read_text() + "\n\ndef _world(scene):\n    from llmnav_local.sim.world import World\n\n"
                  "    return World(scene)\n")
    cycle = find_cycle(import_graph(tmp_path / "llmnav_local"))
    assert "llmnav_local.sim.motion_model" in cycle and "llmnav_local.sim.world" in cycle, cycle
    assert cycle[0] == cycle[-1]
    line = len(mm.read_text().splitlines()) - 2
    assert function_level_imports(tmp_path / "llmnav_local" / "sim") == [f"motion_model.py:{line} llmnav_local.sim.world"]


def test_sim_has_no_function_level_import():
    assert function_level_imports(PACKAGE / "sim") == []


def oversized(root: Path, max_module: int = 400, max_function: int = 60) -> list[str]:
    """Every module over `max_module` lines and every function over `max_function` under `root`."""
    too_long = []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        name = str(path.relative_to(root))
        if len(text.splitlines()) > max_module:
            too_long.append(f"{name}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > max_function:
                too_long.append(f"{name}: {node.name} {node.end_lineno - node.lineno + 1} lines")
    return too_long


def test_modules_and_functions_are_small():
    """No module over 400 lines and no function over 60 in the whole package (STYLE.md: one job a module)."""
    assert oversized(PACKAGE) == []


def test_the_size_rule_sees_a_long_function(tmp_path):
    body = "".join(f"    x{i} = {i}\n" for i in range(60))
    (tmp_path / "m.py").write_text(f"def f():\n{body}")
    assert oversized(tmp_path) == ["m.py: f 61 lines"]


HISTORY = re.compile(r"\b(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])(?:[0-9a-f]{7,12}|[0-9a-f]{40})\b|\bissue ?#?\d+", re.I)


def history_refs(root: Path) -> list[str]:
    """Commit ids and issue numbers in the comments and docstrings under `root`: comments say why,
    not when (a commit id mixes digits and letters; a colour like #9e9e9e is not in a comment)."""
    found = []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        spans = [tok.string for tok in tokenize.generate_tokens(io.StringIO(text).readline)
                 if tok.type in (tokenize.COMMENT, tokenize.STRING)]
        found += [f"{path.relative_to(root)}: {m.group(0)}" for s in spans for m in HISTORY.finditer(s)]
    return found


def test_no_comment_names_a_commit_or_an_issue():
    assert history_refs(PACKAGE) == []


def test_the_history_check_sees_a_commit_id(tmp_path):
    (tmp_path / "m.py").write_text("x = 1  # as before commit 20427bc\ny = 'succeeded'  # see issue #36\n")
    assert history_refs(tmp_path) == ["m.py: 20427bc", "m.py: issue #36"]
