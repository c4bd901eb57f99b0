"""The docs' "Speed" page (docs/speed.md) shows the tables the benchmark scripts wrote: it includes the files."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import REPO

TABLES = ("benchmarks/results/openloop_speed.md", "benchmarks/results/load_20k.md")
#: docs page -> the benchmark outputs it shows
INCLUDED = [("speed.md", TABLES[0]), ("speed.md", TABLES[1]), ("speed.md", "benchmarks/results/first_run_20k.md"),
            ("speed.md", "benchmarks/results/gt_build_speed.md"), ("speed.md", "benchmarks/results/gt_build_paired.md"),
            ("speed.md", "benchmarks/results/gt_build_profile.md"),
            ("python-api.md", "benchmarks/results/api_overhead.md")]


@pytest.mark.parametrize(("page_name", "rel"), INCLUDED)
def test_docs_page_includes_the_generated_table(page_name, rel):
    """Between its markers the page holds only the include of the benchmark's own output file (no
    pasted copy that could go stale), and that file is a table."""
    page = (REPO / "docs" / page_name).read_text(encoding="utf-8")
    start, end = f"<!-- {rel} -->", f"<!-- end {rel} -->"
    assert start in page and end in page, f"docs/{page_name} must include {rel} between {start} and {end}"
    quoted = page.split(start, 1)[1].split(end, 1)[0]
    assert re.fullmatch(r'\s*\{%\s*include-markdown\s+"([^"]+)"\s*%\}\s*', quoted), quoted
    target = (REPO / "docs" / re.search(r'"([^"]+)"', quoted).group(1)).resolve()
    assert target == (REPO / rel).resolve()
    assert sum(line.startswith("| ") for line in target.read_text(encoding="utf-8").splitlines()) >= 4  # head + 2 rows


def test_speed_table_comes_from_the_script(tmp_path):
    """A tiny run of the benchmark writes a table with the committed one's rows (labels and columns)."""
    out = tmp_path / "speed.md"
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "openloop_speed.py"), "--samples", "40", "--agents", "3",
                    "--repeat", "1", "--out", str(out)], check=True, capture_output=True, cwd=REPO, timeout=600)

    def shape(text: str) -> list[str]:
        return [line.split("|")[1].split("(")[0].strip() if line.startswith("|") else "" for line in text.splitlines()]

    assert shape(out.read_text()) == shape((REPO / TABLES[0]).read_text())


@pytest.fixture(scope="module")
def two_scenes(tmp_path_factory):
    """A synthetic dataroot of two trainval-like scenes (39-41 keyframes) for the gt build benchmarks' tiny runs."""
    data = tmp_path_factory.mktemp("gt_build") / "d"
    subprocess.run([sys.executable, "-m", "vdrive_eval", "synth", "--out", str(data), "--scenes", "2", "--seed", "0",
                    "--scene-length", "39", "41"], check=True, capture_output=True, cwd=REPO, timeout=600)
    return data


def _cells(text: str) -> list[list[str]]:
    """The cells of each row of the Markdown table in ``text`` (its head and rule included)."""
    return [[c.strip() for c in line.split("|")[1:-1]] for line in text.splitlines() if line.startswith("| ")]


def test_gt_build_table_comes_from_the_script(tmp_path, two_scenes):
    """A tiny run of benchmarks/gt_build_speed.py (two scenes, the baseline HEAD) writes a table with the
    committed one's rows: the baseline with one and two processes, this checkout with --jobs 1 and 2."""
    if not (REPO / ".git").exists():
        pytest.skip("needs the git history: the baseline is a commit extracted with git archive")
    out = tmp_path / "gt_build.md"
    done = subprocess.run([sys.executable, str(REPO / "benchmarks" / "gt_build_speed.py"), "--dataroot", str(two_scenes),
                           "--baseline", "HEAD", "--baseline-jobs", "1", "2", "--jobs", "1", "2", "--out", str(out)],
                          capture_output=True, text=True, cwd=REPO, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]

    def rows(text: str) -> list[str]:
        # the code timed: a commit (--candidate) or this checkout, either way the same row
        return [re.sub(r" (at [0-9a-fA-FHEAD]+|\(this checkout\))( |$)", r" at REV\2", line.split("|")[1]).strip()
                for line in text.splitlines() if line.startswith("| ")]

    assert rows(out.read_text()) == rows((REPO / "benchmarks" / "results" / "gt_build_speed.md").read_text())
    assert "The same bytes: yes" in out.read_text()


def test_gt_build_profile_comes_from_the_script(tmp_path, two_scenes):
    """A tiny run of benchmarks/gt_build_profile.py writes the committed table's rows, and its parts add up to
    the whole build (each row rounded to 0.01 ms per sample, the shares to 1 %)."""
    out = tmp_path / "profile.md"
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "gt_build_profile.py"), "--dataroot", str(two_scenes),
                    "--out", str(out)], check=True, capture_output=True, cwd=REPO, timeout=600)

    def rows(text: str) -> list[list[str]]:
        return _cells(text)[2:]

    committed = (REPO / "benchmarks" / "results" / "gt_build_profile.md").read_text()
    assert [r[0] for r in rows(out.read_text())] == [r[0] for r in rows(committed)]
    for text in (out.read_text(), committed):
        *parts, whole = rows(text)
        per_sample = [float(r[2].removesuffix(" ms")) for r in parts]
        assert sum(per_sample) == pytest.approx(float(whole[2].removesuffix(" ms")), abs=0.01 * len(parts))
        assert sum(int(r[3].removesuffix(" %")) for r in parts) == pytest.approx(100, abs=len(parts))
        assert whole[3] == "100 %"


def test_gt_build_pairs_come_from_the_script(tmp_path, two_scenes):
    """A tiny run of benchmarks/gt_build_speed.py paired (two scenes, the baseline HEAD) writes the committed
    table's columns, one row per pair with the cores swapped; in both, each ratio is its row's CPU after over
    before and the median stated is theirs."""
    if not (REPO / ".git").exists():
        pytest.skip("needs the git history: the baseline is a commit extracted with git archive")
    out = tmp_path / "pairs.md"
    done = subprocess.run([sys.executable, str(REPO / "benchmarks" / "gt_build_speed.py"), "paired", "--dataroot",
                           str(two_scenes), "--baseline", "HEAD", "--out", str(out)],
                          capture_output=True, text=True, cwd=REPO, timeout=600)
    if done.returncode != 0 and "needs two CPU cores" in done.stderr:
        pytest.skip("paired needs two CPU cores")
    assert done.returncode == 0, done.stderr[-2000:]

    committed = (REPO / "benchmarks" / "results" / "gt_build_paired.md").read_text()
    assert _cells(out.read_text())[0] == _cells(committed)[0]
    for text in (out.read_text(), committed):
        rows = _cells(text)[2:]
        assert [r[0] for r in rows] == [str(i) for i in range(1, len(rows) + 1)] and len(rows) >= 2
        assert rows[0][1] == ", ".join(reversed(rows[1][1].split(", ")))  # the cores swapped
        ratios = []
        for r in rows:
            before, after = float(r[2].removesuffix(" s")), float(r[3].removesuffix(" s"))
            ratios.append(float(r[4]))
            slack = (0.05 / before + 0.05 / after) * after / before + 0.0005  # the seconds shown to 0.1 s
            assert ratios[-1] == pytest.approx(after / before, abs=slack)
        stated = float(re.search(r"Median CPU ratio over the \d+ pairs: (\d+\.\d+)", text).group(1))
        assert stated == pytest.approx(float(np.median(ratios)), abs=0.0015)
        assert "The same bytes: yes" in text
