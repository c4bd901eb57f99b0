"""reports/model/seeds.md / .json: VDRive, the ego-status MLP and constant velocity over seeds on
vdrive@2 and pdms-nuscenes@1, recomputed from the stored prediction files (benchmarks/model_seeds.py score)."""

import importlib.util
import json

import pytest

from tests.conftest import REPO

STORED = REPO / "reports" / "model" / "seeds.json"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("model_seeds", REPO / "benchmarks" / "model_seeds.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def recomputed(script):
    return script.score_all()


def test_the_stored_report_is_what_the_stored_predictions_score(script, recomputed, tmp_path):
    assert recomputed == json.loads(STORED.read_text())
    assert script.markdown(recomputed) == (REPO / "reports" / "model" / "seeds.md").read_text()


def test_every_trained_file_has_its_training_record(recomputed):
    """Both input settings and the MLP are there from seed 0 on, each file with its time and peak memory."""
    m = recomputed["methods"]
    for key in ("ego_mlp", "vdrive_small", "vdrive_small_temporal"):
        seeds = [e["seed"] for e in m[key]["seeds"]]
        assert seeds == list(range(len(seeds))) and seeds, key
        for e in m[key]["seeds"]:
            assert e["run"]["peak_mib"] > 0 and e["run"]["cpu_s"] > 0
            assert e["predictions"].startswith("reports/model-inputs/seeds/")  # no machine paths


def test_the_aggregate_is_the_mean_and_sample_sd_of_the_seeds(recomputed):
    import statistics

    for m in recomputed["methods"].values():
        vals = [e["pdms-nuscenes"]["pdms"]["value"] for e in m["seeds"]]
        agg = m["aggregate"]["pdms-nuscenes"]["pdms"]
        assert agg["mean"] == pytest.approx(sum(vals) / len(vals))
        if len(vals) > 1:
            assert agg["sd"] == pytest.approx(statistics.stdev(vals))
        for e in m["seeds"]:
            lo, hi = e["pdms-nuscenes"]["pdms"]["ci"]
            assert lo <= e["pdms-nuscenes"]["pdms"]["value"] <= hi


def test_the_stored_vdrive_predictions_are_the_seed_0_runs():
    """``predictions/vdrive_small*.json`` (the README's rows) are the seed-0 runs of the seeds report, waypoint
    for waypoint, and name the run that made them."""
    import json

    for config in ("small", "small_temporal"):
        stored = json.loads((REPO / "predictions" / f"vdrive_{config}.json").read_text())
        seed0 = json.loads((REPO / "reports" / "model-inputs" / "seeds" / f"vdrive_{config}_seed0.json").read_text())
        assert stored["predictions"] == seed0["predictions"], config
        assert stored["meta"]["run_dir"] == f"run_{config}_seed0" and stored["meta"]["config"]["seed"] == 0
