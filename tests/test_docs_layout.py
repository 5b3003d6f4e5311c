"""docs/design.md's layout table names every package and every module of the package, and no
module that is not there: a newcomer reading it sees the tree as it is."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "llmnav_local"


def _table() -> dict[str, set[str]]:
    text = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    section = text.split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].startswith("`llmnav_local"):
            rows[cells[0].strip("`").rstrip("/")] = set(re.findall(r"`([a-z_0-9]+)`", cells[1]))
    return rows


def _tree() -> dict[str, set[str]]:
    out = {}
    for folder in [PACKAGE, *sorted(p for p in PACKAGE.rglob("*") if p.is_dir() and p.name != "__pycache__")]:
        mods = {p.stem for p in folder.glob("*.py") if not p.stem.startswith("__")}
        if mods:
            out[str(folder.relative_to(ROOT))] = mods
    return out


def test_the_layout_table_lists_every_package():
    assert sorted(_table()) == sorted(_tree())


def test_the_layout_table_lists_every_module_of_each_package():
    table, tree = _table(), _tree()
    for pkg in tree:
        assert table.get(pkg) == tree[pkg], (f"{pkg}: missing {sorted(tree[pkg] - table.get(pkg, set()))}, "
                                             f"not there {sorted(table.get(pkg, set()) - tree[pkg])}")
