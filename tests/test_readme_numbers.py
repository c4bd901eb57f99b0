"""Figures the README quotes come from the stored files: the generated table is not stale."""

from __future__ import annotations

import re

from tests.conftest import REPO, load_script


def _script():
    return load_script(REPO / "reports" / "stored_planners.py")


def test_stored_planners_table_matches_the_stored_files(monkeypatch):
    monkeypatch.chdir(REPO)
    script = _script()
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert script.current(text) == script.block(), "run: python reports/stored_planners.py"


def test_readme_prose_quotes_no_stored_planner_figures():
    """Numbers of stored planners live in the generated table only (prose would drift)."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    start, end = text.index("<!-- stored-planners:begin"), text.index("<!-- stored-planners:end -->")
    prose = text[:start] + text[end:]
    # an "L2 a / b / c m" triple is how the old README quoted a planner's score
    assert not re.findall(r"\d\.\d+ / \d\.\d+ / \d\.\d+ m", prose)
