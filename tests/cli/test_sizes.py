"""The size rule where it is kept: no module over 400 lines, no function over 60 (decorators and
signature counted), in the CLI and the bench's report and measurement modules."""
import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "llmnav_local"
KEPT = sorted((PKG / "cli").glob("*.py")) + [PKG / "bench" / f"{m}.py" for m in (
    "report", "report_plots", "compare", "diff", "speed", "speed_agent", "speed_core", "speed_sim", "soak",
    "decide_summary")]


def long_functions(path: Path, limit: int = 60) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            if node.end_lineno - first + 1 > limit:
                out.append(f"{node.name}: {node.end_lineno - first + 1} lines")
    return out


@pytest.mark.parametrize("path", KEPT, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_module_and_functions_are_within_the_size_rule(path):
    assert path.read_text(encoding="utf-8").count("\n") <= 400
    assert long_functions(path) == []


def test_the_rule_counts_a_long_function(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("@decorator\ndef f():\n" + "    x = 1\n" * 59)
    assert long_functions(f) == ["f: 61 lines"]
