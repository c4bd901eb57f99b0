"""``vdrive-eval closedloop`` through click's CliRunner: formats, --out, --per-route, exit status 2."""

from __future__ import annotations

import csv
import io
import json

import pytest
from click.testing import CliRunner

from tests.conftest import shared_path
from vdrive_eval.cli import main

from .factories import raw_record, write_checkpoint, write_routes


@pytest.fixture
def files(tmp_path):
    routes = write_routes(tmp_path / "routes.xml", [(10, "Accident"), (20, "HighwayExit"), (30, "InvadingTurn")])
    res = write_checkpoint(tmp_path / "uniad.json", [
        raw_record(10, status="Perfect", speeds=("90",), scenario="Accident"),
        raw_record(20, status="Failed", score_route=50.0, speeds=("40",), scenario="HighwayExit"),
    ])
    return tmp_path, routes, res


def run(*args):
    return CliRunner().invoke(main, ["closedloop", *map(str, args)])


def test_json_output_keys(files):
    tmp, routes, res = files
    r = run(res, "--routes", routes, "--format", "json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["kind"] == "closedloop" and out["format"] == "vdrive-eval/closedloop-metrics" and out["version"] == 1
    assert out["method"] == "uniad" and out["ability_mode"] == "v003"
    for key in ("n_routes", "n_records", "missing_routes", "driving_score", "success_rate_pct", "efficiency",
                "comfortness", "abilities"):
        assert key in out
    assert set(out["abilities"]) >= {"merging_pct", "overtaking_pct", "emergency_brake_pct", "give_way_pct",
                                     "traffic_sign_pct", "mean_pct"}
    assert out["driving_score"] == pytest.approx(50.0) and out["missing_routes"] == ["30"]
    assert "Warning: 1 route(s) of the route file have no record" in r.stderr  # warnings go to stderr
    assert "Warning" not in r.stdout


def test_out_file_and_per_route(files):
    tmp, routes, res = files
    out_file, per_route = tmp / "reports" / "m.json", tmp / "reports" / "routes.csv"
    r = run(res, "--routes", routes, "--format", "json", "--out", out_file, "--per-route", per_route,
            "--method", "UniAD-Base", "-q")
    assert r.exit_code == 0, r.output
    assert r.stdout == "" and r.stderr == ""
    assert json.loads(out_file.read_text())["method"] == "UniAD-Base"
    rows = list(csv.DictReader(io.StringIO(per_route.read_text())))
    assert [row["xml_route_id"] for row in rows] == ["10", "20", "30"]
    assert rows[1]["status"] == "Failed" and rows[2]["status"] == "missing" and rows[2]["score_composed"] == ""
    assert not list(tmp.glob("reports/.*.tmp"))


@pytest.mark.parametrize("fmt", ["table", "markdown", "csv"])
def test_text_formats_say_unavailable_never_zero(files, fmt):
    tmp, routes, res = files
    r = run(res, "--routes", routes, "--format", fmt)
    assert r.exit_code == 0, r.output
    if fmt == "csv":
        row = next(csv.DictReader(io.StringIO(r.stdout)))
        assert row["comfortness"] == "" and row["traffic_sign_pct"] == "" and float(row["driving_score"]) == 50.0
    else:
        assert "n/a" in r.stdout and "Driving Score" in r.stdout and "50.00" in r.stdout
        assert "no evaluated route has a scenario type of ability Traffic_Signs" in r.stdout


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (lambda r: r.pop("scores"), "uniad.json: route RouteScenario_20_rep0: missing 'scores'"),
        (lambda r: r.pop("status"), "uniad.json: route RouteScenario_20_rep0: missing 'status'"),
        (lambda r: r["infractions"]["min_speed_infractions"].append("Average speed is slow"),
         "uniad.json: route RouteScenario_20_rep0: field 'infractions.min_speed_infractions[1]'"),
        (lambda r: r.update(route_id="RouteScenario_99_rep0"),
         "uniad.json: route RouteScenario_99_rep0: route id 99 is not in the route file"),
    ],
    ids=["no-scores", "no-status", "bad-min-speed", "unknown-route"],
)
def test_bad_record_exit_2_then_skipped(files, mutate, expected):
    tmp, routes, res = files
    data = json.loads(res.read_text())
    mutate(data["_checkpoint"]["records"][1])
    res.write_text(json.dumps(data))
    r = run(res, "--routes", routes, "--format", "json")
    assert r.exit_code == 2
    assert r.stderr.startswith("Error: ") and expected in r.stderr and "Traceback" not in r.output
    r = run(res, "--routes", routes, "--format", "json", "--skip-bad-records")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["n_bad_records_skipped"] == 1 and out["n_records"] == 1
    assert "Warning: skipped bad record" in r.stderr


def test_not_a_checkpoint_exit_2(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"records": []}')
    r = run(p)
    assert r.exit_code == 2 and f"Error: {p}: not a leaderboard checkpoint" in r.stderr


def test_bad_ability_mode_is_a_usage_error():
    r = run("x.json", "--ability-mode", "v002")
    assert r.exit_code == 2


def test_help_has_examples():
    r = CliRunner().invoke(main, ["closedloop", "--help"])
    assert r.exit_code == 0
    assert "Examples:" in r.output and "vdrive-eval closedloop" in r.output and "METRICS.md" in r.output


def test_real_results_through_the_cli():
    d = shared_path("data", "bench2drive")
    r = run(d / "VAD.json", "--routes", d / "bench2drive220.xml", "--format", "json", "-q")
    assert r.exit_code == 0
    out = json.loads(r.stdout)
    assert (round(out["driving_score"], 2), round(out["success_rate_pct"], 2)) == (42.35, 15.0)
    assert out["method"] == "VAD" and out["n_missing_routes"] == 7


def _metric_info(n, lon_acc):
    step = {"acceleration": [lon_acc, 0, 0], "angular_velocity": [0, 0, 0], "forward_vector": [1, 0, 0],
            "right_vector": [0, 1, 0], "location": [0, 0, 0], "rotation": [0, 0, 0]}
    return json.dumps({str(i): step for i in range(n)})


def test_comfortness_and_traffic_signs_with_their_inputs(tmp_path, monkeypatch):
    routes = write_routes(tmp_path / "r.xml", [(1, "T_Junction"), (2, "T_Junction")])
    res = write_checkpoint(tmp_path / "m" / "a.json", [
        raw_record(1, status="Perfect", scenario="T_Junction", save_name="s1"),
        raw_record(2, status="Failed", score_route=70.0, scenario="T_Junction", save_name="s2"),
    ])
    for name, acc in (("s1", 0.5), ("s2", 3.0)):  # 3.0 m/s^2 > 2.40: every chunk of s2 fails
        (tmp_path / "metrics" / name).mkdir(parents=True)
        (tmp_path / "metrics" / name / "metric_info.json").write_text(_metric_info(40, acc))
    thr = tmp_path / "thr.json"
    thr.write_text('{"1": 0.4, "2": 0.6}')
    monkeypatch.setenv("FORCE_COLOR", "1")  # rich treats stderr as a terminal: the progress bar runs
    r = run(res, "--routes", routes, "--metric-dir", tmp_path / "metrics", "--junction-thresholds", thr,
            "--ability-mode", "v004", "--format", "json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["comfortness"] == 50.0 and out["comfortness_n_routes"] == 2
    # v004: route 1 passes S; route 2 fails S but passes J (0.70 > 0.6) -> 2 of 2
    assert out["abilities"]["traffic_sign_pct"] == 100.0 and out["abilities"]["traffic_sign_strict_pct"] == 50.0
    r = run(res, "--routes", routes, "--junction-thresholds", thr, "--format", "json")  # v003: (1 + 2) / 4
    assert json.loads(r.stdout)["abilities"]["traffic_sign_pct"] == 75.0


def test_missing_threshold_exit_2(tmp_path):
    routes = write_routes(tmp_path / "r.xml", [(1, "T_Junction")])
    res = write_checkpoint(tmp_path / "a.json", [raw_record(1, scenario="T_Junction")])
    thr = tmp_path / "thr.json"
    thr.write_text('{"5": 0.4}')
    r = run(res, "--routes", routes, "--junction-thresholds", thr)
    assert r.exit_code == 2 and f"Error: {thr}: no junction threshold for Traffic Signs route(s) 1" in r.stderr
