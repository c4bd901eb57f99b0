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


def _shifted_predictions(gt, dx: float, dy: float) -> dict:
    """Every sample's ground-truth future moved by (dx, dy) m at every step (masked steps kept as 0)."""
    preds = {}
    for i, tok in enumerate(gt.tokens):
        traj = gt.ego_future[i, :, :2].copy()
        traj[~gt.ego_future_valid[i]] = 0.0
        preds[str(tok)] = {"trajectory": [[float(x) + dx, float(y) + dy] for x, y in traj]}
    return {"format": "vdrive-eval/predictions", "version": 1, "method": "shifted", "frame": "ego",
            "predictions": preds}


def test_paired_comparison_with_the_mlp_of_each_seed(bench):
    """B = the ground truth moved 0.3 m forward and 0.4 m left at every step, A = the ground truth: the
    L2 difference is 0.5 m in every scene, so its interval is [0.5, 0.5] and the permutation test
    finds it (8 scenes: only 2 of the 256 sign patterns reach 0.5)."""
    from vdrive_eval.io.groundtruth import default_groundtruth_path
    from vdrive_eval.io.gt_load import load_groundtruth

    gt = load_groundtruth(default_groundtruth_path())
    scored = {("ego-status MLP", 0): _shifted_predictions(gt, 0.0, 0.0),
              ("VDRive (small)", 0): _shifted_predictions(gt, 0.3, 0.4),
              ("ego-status MLP", 1): _shifted_predictions(gt, 0.0, 0.0)}  # seed 1 has no main row: skipped
    paired = bench.paired_vs_mlp(scored, "VDRive (small)", [0, 1], gt, "vdrive")
    assert [p["seed"] for p in paired] == [0]
    l2 = paired[0]["l2_avg_m"]
    assert l2["a"] == pytest.approx(0.0, abs=1e-9) and l2["b"] == pytest.approx(0.5, abs=1e-6)
    assert l2["diff_b_minus_a"] == pytest.approx(0.5, abs=1e-6)
    assert l2["ci_low"] == pytest.approx(0.5, abs=1e-6) and l2["ci_high"] == pytest.approx(0.5, abs=1e-6)
    assert l2["p_value"] < 0.05
    assert paired[0]["n_scenes"] == 8 and paired[0]["collision_avg_pct"]["a"] == 0.0  # the ground truth never collides
    table = bench.markdown_paired(paired, "VDRive (small)")
    assert "| 0 | +0.500 | [+0.500, +0.500] |" in table
    assert bench.markdown_paired([], "VDRive (small)") == ""


def test_a_larger_world_of_the_same_seed_holds_the_default_val_samples(bench, tmp_path):
    """``default_val_within``: a 36-scene world of seed 0 starts with the default world's 32 scenes, so
    its val split (9 scenes) holds the default val samples unchanged; the default world itself and a
    world of another seed do not count."""
    from click.testing import CliRunner

    from vdrive_eval.cli import main
    from vdrive_eval.io.groundtruth import default_groundtruth_path, groundtruth_from_dict
    from vdrive_eval.io.gt_load import load_groundtruth
    from vdrive_eval.io.nuscenes import build_groundtruth

    def val_of(scenes: int, seed: int):
        out = tmp_path / f"w{scenes}_{seed}"
        result = CliRunner().invoke(main, ["synth", "--scenes", str(scenes), "--seed", str(seed), "--out", str(out)])
        assert result.exit_code == 0, result.output
        return groundtruth_from_dict(build_groundtruth(out, "v1.0-trainval", split="val", frame="ego"), "val")

    default = load_groundtruth(default_groundtruth_path())
    larger = val_of(36, 0)
    assert len(set(larger.scenes)) == 9 and len(larger) > len(default)
    got = bench.default_val_within(larger, default)
    assert got is not None and list(got.tokens) == list(default.tokens)
    assert bench.default_val_within(default, default) is None
    assert bench.default_val_within(val_of(36, 1), default) is None
