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
