"""pdms-nuscenes@1 through every command that takes a protocol, on the embedded default data (ground
truth v4): openloop (JSON, --per-sample), compare, check, ablation; and its bad inputs (exit 2,
nothing written)."""

import csv
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from tests.conftest import REPO
from vdrive_eval.cli import main

PROTO = "pdms-nuscenes@1"
KEYS = ("pdms", "nc", "dac", "ddc", "ttc", "ep", "c")
MLP, VDRIVE = REPO / "predictions" / "ego_mlp.json", REPO / "predictions" / "vdrive_small.json"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def metrics(tmp_path_factory):
    """(MLP, VDRive) openloop JSON outputs under the PDM protocol."""
    d = tmp_path_factory.mktemp("pdm_cli")
    out = []
    for path in (MLP, VDRIVE):
        dest = d / f"{path.stem}.json"
        res = run("openloop", path, "--protocol", PROTO, "--format", "json", "--out", dest)
        assert res.exit_code == 0, res.output
        out.append(dest)
    return out


def test_openloop_json_and_per_sample_agree(metrics, tmp_path):
    summary = json.loads(metrics[0].read_text())
    assert summary["protocol"] == "pdms-nuscenes" and summary["protocol_version"] == 1
    assert set(summary["metrics"]) == set(KEYS)
    assert summary["n_evaluated"] == 263 and summary["excluded"] == {"incomplete_future": 48}
    per = tmp_path / "per.csv"
    assert run("openloop", MLP, "--protocol", PROTO, "--per-sample", per).exit_code == 0
    rows = [r for r in csv.DictReader(per.open()) if r["evaluated"] == "True"]
    assert len(rows) == 263
    for k in KEYS:  # the headline is the mean of the per-sample scores
        assert np.mean([float(r[k]) for r in rows]) == pytest.approx(summary["metrics"][k], abs=1e-12)
    # PDMS = NC * DAC * DDC * (5 TTC + 5 EP + 2 C) / 12, sample by sample
    for r in rows:
        v = {k: float(r[k]) for k in KEYS}
        want = v["nc"] * v["dac"] * v["ddc"] * (5 * v["ttc"] + 5 * v["ep"] + 2 * v["c"]) / 12
        assert math.isclose(v["pdms"], want, abs_tol=1e-12)


def test_compare_pairs_the_pdm_scores(metrics):
    res = run("compare", MLP, VDRIVE, "--protocol", PROTO, "--format", "json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    a, b = (json.loads(p.read_text())["metrics"] for p in metrics)
    for k in KEYS:
        m = out["metrics"][k]
        assert m["a"] == pytest.approx(a[k]) and m["b"] == pytest.approx(b[k])
        assert m["diff_b_minus_a"] == pytest.approx(b[k] - a[k])
        assert m["ci_low"] <= m["diff_b_minus_a"] <= m["ci_high"]
    assert out["n_samples_common"] == 263 and out["metrics"]["pdms"]["better"] == "Ego-status MLP"


def test_check_gates_on_the_pdm_scores(metrics, tmp_path):
    mlp, vdrive = metrics
    worse = run("check", vdrive, "--baseline", mlp)
    assert worse.exit_code == 1 and "pdms" in worse.output and "REGRESSED" in worse.output
    same = tmp_path / "same.json"
    same.write_bytes(mlp.read_bytes())
    assert run("check", same, "--baseline", mlp).exit_code == 0
    loose = run("check", vdrive, "--baseline", mlp, "--tolerance", "0.15")  # the largest gap: comfort, 0.122
    assert loose.exit_code == 0, loose.output


def test_an_l2_file_is_not_checked_against_a_pdm_file(metrics, tmp_path):
    l2 = tmp_path / "l2.json"
    assert run("openloop", MLP, "--format", "json", "--out", l2).exit_code == 0
    res = run("check", l2, "--baseline", metrics[0])
    assert res.exit_code == 2 and "protocol" in res.output


def test_ablation_reports_the_pdm_scores(metrics, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'''name = "pdm"
title = "PDM"
kind = "openloop"
protocol = "{PROTO}"
seed = 0
bootstrap = 50

[[axis]]
name = "planner"
title = "planner"
proposed = "VDRive"
variants = [
  {{ label = "VDRive", predictions = "{VDRIVE}" }},
  {{ label = "MLP", predictions = "{MLP}" }},
]
''')
    res = run("ablation", spec, "--reports-dir", tmp_path / "out")
    assert res.exit_code == 0, res.output
    folder = tmp_path / "out" / "pdm"
    results = json.loads((folder / "results.json").read_text())
    assert results["reduction"] == "per_sample_mean"
    rows = {r["label"]: r for r in results["axes"][0]["rows"]}
    a, b = (json.loads(p.read_text())["metrics"] for p in metrics)
    assert rows["MLP"]["metrics"]["pdms"]["value"] == pytest.approx(a["pdms"])
    assert rows["VDRive"]["metrics"]["pdms"]["value"] == pytest.approx(b["pdms"])
    assert rows["MLP"]["vs_proposed"]["pdms"]["diff"] == pytest.approx(a["pdms"] - b["pdms"])
    tex = (folder / "tables.tex").read_text()
    assert f"{b['pdms']:.3f}" in tex and "PDMS" in tex
    assert "Δ PDMS" in (folder / "report.md").read_text()
    assert (folder / "figures" / "planner_pdms.png").stat().st_size > 1000


def _preds(tmp_path, edit):
    data = json.loads(MLP.read_text())
    edit(data["predictions"])
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    return p


@pytest.mark.parametrize("case, edit, words", [
    ("short", lambda ps: ps[next(iter(ps))].__setitem__("trajectory", ps[next(iter(ps))]["trajectory"][:4]),
     ("trajectory",)),
    ("nan", lambda ps: ps[next(iter(ps))]["trajectory"][2].__setitem__(0, float("nan")), ("NaN",)),
    ("missing", lambda ps: ps.pop(next(iter(ps))), ("missing",)),
])
def test_bad_predictions_exit_2_naming_the_problem_and_write_nothing(tmp_path, case, edit, words):
    bad = _preds(tmp_path, edit)
    before = bad.read_bytes()
    out = tmp_path / "m.json"
    res = run("openloop", bad, "--protocol", PROTO, "--format", "json", "--out", out)
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and str(bad) in res.output
    assert all(w.lower() in res.output.lower() for w in words), res.output
    assert not out.exists() and bad.read_bytes() == before
