"""The README is for a newcomer: short, no commit ids or issue numbers, and every link resolves."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_the_readme_is_short_and_names_no_commit_or_issue():
    assert len(README.splitlines()) <= 200
    assert not re.findall(r"\b[0-9a-f]{7,40}\b", README), "a commit id in the README"
    assert not re.findall(r"(?i)\bissue ?#?\d+|#\d{2,}\b", README), "an issue number in the README"
    assert "../shared" not in README  # nobody who clones the repository has that folder
    assert "{{" not in README  # no placeholder left


def test_every_relative_link_and_picture_resolves():
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    local = [l for l in links if not re.match(r"[a-z]+://", l)]
    assert local, "no relative links found"
    missing = [l for l in local if not (ROOT / l).exists()]
    assert not missing, missing


def test_the_results_page_is_today_s_and_results_is_small():
    """docs/results.md holds today's tables (≤ 400 lines), results/ only their records (≤ 10 MB),
    and the page's table of results/ names every folder there."""
    page = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    assert len(page.splitlines()) <= 400
    size = sum(p.stat().st_size for p in (ROOT / "results").rglob("*") if p.is_file())
    assert size <= 10 * 1024**2, f"results/ holds {size / 1024**2:.1f} MB"
    table = page.split("What is in `results/`", 1)[1].split("\n## ", 1)[0]
    for folder in sorted(p.name for p in (ROOT / "results").iterdir() if p.is_dir()):
        assert f"`{folder}/" in table, f"results/{folder} is not in docs/results.md's table"


def test_nothing_under_results_is_code():
    """The records' commands are CLI commands: no script under results/ (none can call a private name)."""
    assert sorted(p.relative_to(ROOT) for p in (ROOT / "results").rglob("*.py")) == []
