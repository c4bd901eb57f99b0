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


def test_a_test_world_must_be_other_scenes(bench, tmp_path):
    """``check_held_out``: a world of the same synth seed (it starts with the same scenes) or one that
    shares sample tokens with the training split is refused naming --test-data; a world of another
    seed passes. ``world_identity`` names each world by its synth command, not its folder."""
    from click.testing import CliRunner

    from vdrive_eval.cli import main
    from vdrive_eval.errors import InputError
    from vdrive_eval.io.groundtruth import groundtruth_from_dict
    from vdrive_eval.io.nuscenes import build_groundtruth
    from vdrive_eval.synth.sidecar import load_world

    def world(scenes: int, seed: int, *extra: str):
        out = tmp_path / f"w{scenes}_{seed}"
        result = CliRunner().invoke(main, ["synth", "--scenes", str(scenes), "--seed", str(seed), "--out", str(out),
                                           *extra])
        assert result.exit_code == 0, result.output
        return out

    def gt(root, split):
        return groundtruth_from_dict(build_groundtruth(root, "v1.0-trainval", split=split, frame="ego"), split)

    train_root, other_root, same_seed_root = world(4, 0), world(4, 1, "--val-fraction", "1"), world(5, 0)
    gt_train = gt(train_root, "train")
    v = "v1.0-trainval"
    train_w, other_w, same_w = (load_world(r, v) for r in (train_root, other_root, same_seed_root))
    bench.check_held_out(train_w, train_root, other_w, other_root, gt_train, gt(other_root, "val"))
    with pytest.raises(InputError, match=r"--test-data.*synth seed 0.*not held out"):
        bench.check_held_out(train_w, train_root, same_w, same_seed_root, gt_train, gt(same_seed_root, "val"))
    with pytest.raises(InputError, match=r"shares \d+ sample tokens"):  # its own train split, seed check aside
        bench.check_held_out(train_w, train_root, other_w, other_root, gt_train, gt_train)
    ident = bench.world_identity(other_w, other_root, v, {"val": gt(other_root, "val")})
    assert ident["synth_command"] == "vdrive-eval synth --scenes 4 --seed 1 --val-fraction 1"
    assert ident["scenes"] == 4 and ident["samples"]["val"] == len(gt(other_root, "val")) > 0
    assert bench.world_identity(train_w, train_root, v, {})["synth_command"] == "vdrive-eval synth --scenes 4 --seed 0"


def test_trajectory_predictions_round_trip(bench):
    import numpy as np

    from vdrive_eval.io.predictions import predictions_from_dict

    traj = np.array([[[0.123456, -1.0], [2.0, 3.00004]]])
    preds = bench.trajectory_predictions(traj, ["tok"], "m")
    assert preds["predictions"]["tok"]["trajectory"] == [[0.1235, -1.0], [2.0, 3.0]]
    assert predictions_from_dict(preds, "m").method == "m"


def test_world_identity_of_a_camera_world(bench, tmp_path):
    from tests.model.conftest import small_camera_world

    from vdrive_eval.synth.sidecar import load_world

    root = small_camera_world(tmp_path / "cam", 2, seed=3, version="v1.0-mini")
    ident = bench.world_identity(load_world(root, "v1.0-mini"), root, "v1.0-mini", {})
    assert ident["synth_command"] == "vdrive-eval synth --scenes 2 --seed 3 --camera"
    assert abs(ident["camera_sweep_s"] - 1 / 12) < 1e-9 and ident["synth_seed"] == 3


def test_the_test_world_rows_match_independent_scoring(bench, tmp_path):
    """End to end with ``--test-data`` (config tiny, one seed): the JSON's test rows for constant
    velocity, the ego-status MLP and VDRive equal scoring them on the test world another way (the
    baseline rebuilt from the test ground truth, the MLP refitted, ``vdrive-eval run`` on the run's
    checkpoint then ``openloop``), and the report names both worlds by their synth commands."""
    import json

    from click.testing import CliRunner

    from vdrive_eval.cli import main
    from vdrive_eval.io.groundtruth import groundtruth_from_dict
    from vdrive_eval.io.nuscenes import build_groundtruth
    from vdrive_eval.io.predictions import predictions_from_dict
    from vdrive_eval.openloop import baselines
    from vdrive_eval.openloop.evaluate import evaluate
    from vdrive_eval.synth.camera import render_camera
    from vdrive_eval.synth.dataset import write_dataset

    v = "v1.0-trainval"
    train_root, test_root = tmp_path / "train", tmp_path / "test"
    write_dataset(train_root, 8, seed=0, version=v, scene_length=(12, 14))
    render_camera(train_root, v, height=48, width=96)
    write_dataset(test_root, 2, seed=1, version=v, val_fraction=1.0, scene_length=(6, 8))
    render_camera(test_root, v, height=48, width=96)
    out = tmp_path / "out" / "r.md"
    assert bench.main(["--work", str(tmp_path / "work"), "--data", str(train_root), "--test-data", str(test_root),
                       "--config", "tiny", "--seeds", "0", "--variants", "main", "--device", "cpu", "--out", str(out),
                       "--predictions-dir", str(tmp_path / "out" / "preds")]) == 0
    doc = json.loads(out.with_suffix(".json").read_text())
    assert doc["world"]["synth_command"] == "vdrive-eval synth --scenes 8 --seed 0 --camera"
    assert doc["test"]["world"]["synth_command"] == "vdrive-eval synth --scenes 2 --seed 1 --val-fraction 1 --camera"
    test_rows = {r["method"]: r for r in doc["test"]["rows"]}
    assert set(test_rows) == {r["method"] for r in doc["rows"]}

    def gt(root, split):
        return groundtruth_from_dict(build_groundtruth(root, v, split=split, frame="ego"), split)

    gt_test = gt(test_root, "val")

    def avg(preds) -> tuple[float, float]:
        s = evaluate(predictions_from_dict(preds, "x"), gt_test, "vdrive").summary["metrics"]
        return s["l2_avg_m"], s["collision_avg_pct"]

    def row_avg(name) -> tuple[float, float]:
        return test_rows[name]["l2_avg_m"], test_rows[name]["collision_avg_pct"]

    assert row_avg("constant velocity") == pytest.approx(avg(baselines.constant_velocity(gt_test)))
    mlp = baselines.EgoStatusMLP(seed=0).fit(gt(train_root, "train"))
    assert row_avg("ego-status MLP") == pytest.approx(avg(mlp.predict(gt_test)))
    preds_path = tmp_path / "run_test.json"
    res = CliRunner().invoke(main, ["run", "--checkpoint", str(tmp_path / "work" / "run_tiny_seed0"), "--data",
                                    str(test_root), "--split", "val", "--out", str(preds_path)])
    assert res.exit_code == 0, res.output
    assert row_avg("VDRive (tiny)") == pytest.approx(avg(json.loads(preds_path.read_text())))
    assert "## The same models on a held-out test world" in out.read_text()


def test_out_over_a_file_of_an_input_world_is_refused_before_anything_runs(bench, tmp_path):
    """``--out``'s JSON would replace the test world's sidecar: refused naming both, nothing written."""
    from vdrive_eval.errors import InputError

    world = tmp_path / "test_world" / "v1.0-trainval"
    world.mkdir(parents=True)
    sidecar = world / "vdrive_world.json"
    sidecar.write_text('{"keep": true}')
    with pytest.raises(InputError, match=r"vdrive_world.json: --out's JSON is a file inside the input folder .*--test-data"):
        bench.main(["--work", str(tmp_path / "work"), "--data", str(tmp_path / "train"), "--test-data",
                    str(tmp_path / "test_world"), "--out", str(world / "vdrive_world.md")])
    assert sidecar.read_text() == '{"keep": true}' and not (tmp_path / "work").exists()
