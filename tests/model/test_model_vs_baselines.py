"""benchmarks/model_vs_baselines.py: seeds aggregate to mean and sample sd, and its variants keep the
paper-input row free of ego status."""

from pathlib import Path

import pytest

from vdrive_eval.model.config import load_config, validate_config

from tests.conftest import load_script

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "model_vs_baselines.py"


@pytest.fixture(scope="module")
def bench():
    return load_script(SCRIPT)


def _row(bench, method, seed, l2):
    return {"method": method, "seed": seed, "n_evaluated": 303, "seconds": None if seed is None else 10.0 * (seed + 1),
            **{c: l2 for c in bench.METRIC_COLS}}


def test_aggregate_mean_and_sample_sd(bench):
    rows = [_row(bench, "cv", None, 0.8), _row(bench, "m", 0, 0.5), _row(bench, "m", 1, 0.7), _row(bench, "m", 2, 0.6)]
    aggs = bench.aggregate(rows)
    assert [a["method"] for a in aggs] == ["cv", "m"]
    cv, m = aggs
    assert cv["l2_avg_m"]["mean"] == 0.8 and cv["l2_avg_m"]["sd"] is None and cv["seeds"] == [None]
    assert m["l2_avg_m"]["mean"] == pytest.approx(0.6)
    assert m["l2_avg_m"]["sd"] == pytest.approx(0.1)  # sample sd of 0.5, 0.7, 0.6
    assert m["l2_avg_m"]["values"] == [0.5, 0.7, 0.6] and m["seeds"] == [0, 1, 2]
    text = bench.markdown_aggregate(aggs, "# t")
    assert "| m | 0.600 ± 0.100 |" in text and "| 0, 1, 2 | 303 | 20 |" in text
    assert "| cv | 0.800 | 0.800 |" in text


def test_every_variant_config_is_valid_and_paper_inputs_see_no_ego_status(bench):
    main = load_config("small")
    for axis, _, name, overrides in bench.variants(main):
        cfg = load_config("small", overrides)
        validate_config(cfg, name)
        if axis == "VLA inputs":
            assert cfg["vla"]["ego_status"] is False
            assert cfg["refine"]["model"]["ego_status"] is False and cfg["refine"]["model"]["base"] == "vla"
