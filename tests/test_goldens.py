"""Golden files cannot change silently: each one's sha256 is in CHANGELOG-goldens.md's manifest,
tied to an entry that names it (benchmarks/goldens.py)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.conftest import load_script

REPO = Path(__file__).resolve().parents[1]
goldens = load_script(REPO / "benchmarks" / "goldens.py", register=True)  # its dataclass needs its module registered


def test_every_golden_matches_the_changelog_manifest():
    problems = goldens.check(REPO)
    assert not problems, "\n".join(map(str, problems))


def test_the_goldens_are_the_stored_outputs():
    files = goldens.golden_files(REPO)
    assert "vdrive_eval/data/default_gt.json" in files and "benchmarks/baselines/ego_mlp.vdrive.json" in files
    assert "predictions/ego_mlp.json" in files and "reports/baselines/results.json" in files
    # the scripts and specs that make the reports are sources, not goldens
    assert not [f for f in files if f.endswith((".py", ".toml", ".sh")) or f.endswith("README.md")]


def _mini_repo(tmp_path: Path) -> Path:
    (tmp_path / "predictions").mkdir()
    (tmp_path / "predictions" / "a.json").write_text('{"x": 1}\n')
    (tmp_path / "predictions" / "b.json").write_text('{"y": 2}\n')
    (tmp_path / goldens.CHANGELOG).write_text(
        "# goldens\n\n## e2-other\nFiles: reports/*\nReason: unrelated\n\n"
        "## e1-start\nFiles: predictions/*.json\nReason: first\n\n## Manifest\n"
        f"{goldens._MANIFEST_START}\n{goldens._MANIFEST_END}\n")
    goldens.update("e1-start", tmp_path)
    return tmp_path


def test_a_changed_golden_fails_until_an_entry_names_it(tmp_path):
    root = _mini_repo(tmp_path)
    assert goldens.check(root) == []
    (root / "predictions" / "a.json").write_text('{"x": 2}\n')
    problems = goldens.check(root)
    assert [(p.path, p.message.split(":")[0]) for p in problems] == [
        ("predictions/a.json", "changed since entry 'e1-start' of CHANGELOG-goldens.md")]
    with pytest.raises(SystemExit, match="no entry '## e3-fix'"):
        goldens.update("e3-fix", root)
    with pytest.raises(SystemExit, match="entry 'e2-other' does not name predictions/a.json"):
        goldens.update("e2-other", root)
    log = root / goldens.CHANGELOG
    log.write_text(log.read_text().replace("## e2-other", "## e3-fix\nFiles: predictions/a.json\nReason: x moved\n\n"
                                                          "## e2-other"))
    assert goldens.update("e3-fix", root) == ["predictions/a.json"]
    assert goldens.check(root) == []
    _, manifest = goldens.parse_changelog(log.read_text())
    assert manifest["predictions/a.json"][1] == "e3-fix" and manifest["predictions/b.json"][1] == "e1-start"


def test_new_removed_and_dangling_entries_are_reported(tmp_path):
    root = _mini_repo(tmp_path)
    (root / "predictions" / "c.json").write_text("{}\n")
    (root / "predictions" / "b.json").unlink()
    msgs = {p.path: p.message for p in goldens.check(root)}
    assert msgs["predictions/c.json"].startswith("golden file not in the manifest")
    assert msgs["predictions/b.json"].startswith("in the manifest but not on disk")
    log = root / goldens.CHANGELOG
    log.write_text(log.read_text().replace("## e1-start", "## e1-renamed"))
    msgs = [str(p) for p in goldens.check(root)]
    assert "predictions/a.json: manifest names entry 'e1-start', which CHANGELOG-goldens.md does not have" in msgs


def test_the_scripts_that_regenerate_goldens_do_not_rewrite_the_gate():
    import subprocess  # noqa: PLC0415

    # the commands of regenerate.sh, without comments and quoted messages
    lines = [re.sub(r'"[^"]*"', "", ln.split("#", 1)[0])
             for ln in (REPO / "predictions" / "regenerate.sh").read_text().splitlines()]
    assert any("ci_gate.sh" in ln for ln in lines)
    assert not [ln for ln in lines if "--update" in ln], "regenerate.sh must check the CI baselines, not rewrite them"
    # the gate rewrites its baselines only under an existing changelog entry
    for args in (["--update"], ["--update", "no-such-entry"]):
        r = subprocess.run(["bash", str(REPO / "benchmarks" / "ci_gate.sh"), *args], capture_output=True, text=True)
        assert r.returncode == 2 and "needs the CHANGELOG-goldens.md entry" in r.stderr
