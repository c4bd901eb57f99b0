"""The camera sweep in the model: ``data.camera_sweep`` stacks each frame's sweep on its channels and
reads the motion from the pixels; ``vla.motion`` puts the cost curve in the VLA's status token and
``refine.model.base: motion`` rolls the refinement out at the speed read from the pixels."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402

from vdrive_eval.cli import main  # noqa: E402
from vdrive_eval.errors import InputError  # noqa: E402
from vdrive_eval.model import pipeline  # noqa: E402
from vdrive_eval.model.config import load_config, validate_config  # noqa: E402
from vdrive_eval.model.data import random_model_data, with_camera_sweep  # noqa: E402
from vdrive_eval.model.motion import DEFAULT_SHIFTS_M, motion_of  # noqa: E402
from vdrive_eval.model.models import ego_status_input, status_dim  # noqa: E402
from vdrive_eval.model.refine import RefinementHead, refine_inputs  # noqa: E402

K = len(DEFAULT_SHIFTS_M)


# --- with_camera_sweep ----------------------------------------------------------------------------

def test_with_camera_sweep_stacks_the_sweep_and_reads_the_motion(one_thread):
    data = random_model_data(12, seed=3)
    before = data.image.copy()
    out = with_camera_sweep(data)
    n, c, h, w = data.image.shape
    assert out.image.shape == (n, 2 * c, h, w) and out.risky_image.shape == (n, 2 * c, h, w)
    assert out.image_shape == (2 * c, h, w)
    # the keyframe channels first, bit for bit, then the sweep's
    np.testing.assert_array_equal(out.image[:, :c], data.image)
    np.testing.assert_array_equal(out.image[:, c:], data.sweep_image)
    np.testing.assert_array_equal(out.risky_image[:, :c], data.risky_image)
    np.testing.assert_array_equal(out.risky_image[:, c:], data.risky_sweep_image)
    assert out.image.dtype == data.image.dtype
    # the motion from an independent call on the original data
    f, v = motion_of(data)
    assert out.motion.shape == (n, K) and out.motion_speed.shape == (n,)
    np.testing.assert_array_equal(out.motion, f)
    np.testing.assert_array_equal(out.motion_speed, v)
    assert np.isfinite(out.motion).all() and np.isfinite(out.motion_speed).all()
    np.testing.assert_array_equal(out.motion.min(1), 0.0)
    # the sweeps are used up, the rest is shared, the input is left alone
    assert out.sweep_image is None and out.risky_sweep_image is None
    assert data.motion is None and data.sweep_image is not None
    np.testing.assert_array_equal(data.image, before)
    np.testing.assert_array_equal(out.trajectory, data.trajectory)
    assert out.tokens == data.tokens


def test_with_camera_sweep_commutes_with_subset(one_thread):
    data = random_model_data(12, seed=4)
    idx = np.array([7, 0, 3])
    a = with_camera_sweep(data.subset(idx))
    b = with_camera_sweep(data)
    np.testing.assert_array_equal(a.image, b.image[idx])
    np.testing.assert_allclose(a.motion, b.motion[idx], atol=1e-6)
    np.testing.assert_allclose(a.motion_speed, b.motion_speed[idx], atol=1e-5)


def test_standing_still_sweeps_read_zero_speed(one_thread):
    data = random_model_data(6, seed=5)
    data.sweep_image = data.image.copy()
    data.risky_sweep_image = data.risky_image.copy()
    out = with_camera_sweep(data)
    np.testing.assert_array_equal(out.motion_speed, 0.0)
    np.testing.assert_array_equal(out.motion[:, 0], 0.0)


@pytest.mark.parametrize("missing", ["sweep_image", "risky_sweep_image"])
def test_with_camera_sweep_refuses_data_without_sweeps(missing):
    data = random_model_data(6, seed=0)
    setattr(data, missing, None)
    with pytest.raises(InputError, match=r"data\.camera_sweep"):
        with_camera_sweep(data)


# --- config ---------------------------------------------------------------------------------------

BAD_CONFIGS = {
    "motion-without-sweep": ({"vla": {"motion": True}}, r"'vla\.motion'.*'data\.camera_sweep'"),
    "base-motion-without-sweep": ({"refine": {"model": {"base": "motion"}}}, r"'refine\.model\.base'.*'data\.camera_sweep'"),
    "hf-with-motion": ({"data": {"camera_sweep": True}, "vla": {"kind": "hf", "motion": True}},
                       r"'vla\.motion' is true but 'vla\.kind' is 'hf'"),
}


@pytest.mark.parametrize("name", list(BAD_CONFIGS))
def test_config_refusals_name_the_key(name, tmp_path):
    raw, words = BAD_CONFIGS[name]
    with pytest.raises(InputError, match=words):
        validate_config(raw, "bad.json")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(InputError, match=words) as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_the_good_combinations_validate():
    cfg = validate_config({"data": {"camera_sweep": True}, "vla": {"motion": True},
                           "refine": {"model": {"base": "motion"}}}, "ok")
    assert cfg["data"]["camera_sweep"] and cfg["vla"]["motion"] and cfg["refine"]["model"]["base"] == "motion"
    # the defaults: off
    d = validate_config({}, "defaults")
    assert d["data"]["camera_sweep"] is False and d["vla"]["motion"] is False
    # the packaged small_temporal config uses all of it
    st = load_config("small_temporal")
    assert st["data"]["camera_sweep"] and st["vla"]["motion"] and st["refine"]["model"]["base"] == "motion"


@pytest.mark.parametrize("name", list(BAD_CONFIGS))
def test_cli_train_refuses_bad_configs_with_exit_2(name, tmp_path):
    raw, words = BAD_CONFIGS[name]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(raw))
    out = tmp_path / "run"
    result = CliRunner().invoke(main, ["train", "--config", str(path), "--data", "random:24", "--out", str(out),
                                       "--quiet"])
    assert result.exit_code == 2, result.output
    err = result.stderr.strip()
    assert "Traceback" not in result.output and len(err.splitlines()) == 1, err
    assert re.search(words, err), err
    assert not (out / "run.json").exists()


# --- the status token -----------------------------------------------------------------------------

@pytest.mark.parametrize("ego, motion, width", [(False, False, 0), (True, False, 3), (False, True, K),
                                                (True, True, 3 + K)])
def test_status_dim(ego, motion, width):
    cfg = validate_config({"data": {"camera_sweep": motion}, "vla": {"ego_status": ego, "motion": motion}}, "t")
    assert status_dim(cfg) == width
    assert K == 41


def test_ego_status_input_joins_the_motion_curve(one_thread):
    data = with_camera_sweep(random_model_data(8, seed=2))
    cfg = validate_config({"data": {"camera_sweep": True}, "vla": {"ego_status": True, "motion": True}}, "t")
    x = ego_status_input(data, cfg, torch.device("cpu"), slice(2, 5))
    assert x.shape == (3, 3 + K)
    np.testing.assert_allclose(x[:, :3].numpy(), data.ego_status[2:5] / np.array([10.0, 3.0, 0.5]), rtol=1e-6)
    np.testing.assert_array_equal(x[:, 3:].numpy(), data.motion[2:5])
    only = validate_config({"data": {"camera_sweep": True}, "vla": {"motion": True}}, "t")
    np.testing.assert_array_equal(ego_status_input(data, only, torch.device("cpu")).numpy(), data.motion)
    data.motion = None
    with pytest.raises(InputError, match=r"vla\.motion"):
        ego_status_input(data, only, torch.device("cpu"))


# --- the refinement head --------------------------------------------------------------------------

def test_refine_inputs_needs_the_motion_speed_for_a_motion_head(one_thread):
    head = RefinementHead("transformer", 6, d_traj=8, d_action=8, layers=1, heads=2, base="motion", command=True)
    pred = {"command": torch.tensor([0, 2])}
    with pytest.raises(ValueError, match="motion speed"):
        refine_inputs(head, pred, None, "cpu")
    out = refine_inputs(head, pred, None, "cpu", np.array([3.0, 4.5]))
    assert out["motion_speed"].dtype == torch.float32 and out["motion_speed"].tolist() == [3.0, 4.5]
    assert out["command"].tolist() == [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    # a head without the motion base takes no speed
    assert "motion_speed" not in refine_inputs(RefinementHead("gru", 6, d_traj=8, d_action=8), pred, None, "cpu",
                                               np.array([3.0, 4.5]))
    with pytest.raises(ValueError, match="motion_speed"):
        head(torch.zeros(2, 6, 2), torch.zeros(2, 2, 3), command=out["command"])


@pytest.mark.parametrize("encoder", ["transformer", "lstm"])
def test_motion_base_with_a_zero_decode_is_the_cv_rollout(one_thread, encoder):
    torch.manual_seed(0)
    head = RefinementHead(encoder, 6, d_traj=8, d_action=8, layers=1, heads=2, base="motion", scale_m=10.0)
    assert head.mlp[0].in_features == 6 + 1  # U and the speed
    with torch.no_grad():
        head.decode.weight.zero_()
        head.decode.bias.zero_()
    v = np.array([0.0, 3.7, 12.25], dtype=np.float32)
    c = torch.randn(3, 6, 2) * 5
    out = head(c, torch.randn(3, 2, 3), motion_speed=torch.from_numpy(v)).detach().numpy()
    k = np.arange(1, 7, dtype=np.float32)
    expected = np.stack([v[:, None] * (k * np.float32(0.5))[None], np.zeros((3, 6), np.float32)], -1)
    np.testing.assert_array_equal(out, expected)
    assert out[1, 5, 0] == pytest.approx(3.7 * 3.0)  # 6 waypoints 0.5 s apart: 3 s ahead


def test_motion_speed_moves_the_head_output_through_the_mlp(one_thread):
    torch.manual_seed(1)
    head = RefinementHead("transformer", 6, d_traj=8, d_action=8, layers=1, heads=2, base="motion")
    c, u = torch.randn(1, 6, 2), torch.randn(1, 2, 3)
    a = head(c, u, motion_speed=torch.tensor([5.0])) - head(c, u, motion_speed=torch.tensor([5.0]))
    assert torch.equal(a, torch.zeros_like(a))
    # the speed enters twice: the rollout (+ 1 m/s -> + k * 0.5 m) and the MLP (the residual moves too)
    d = head(c, u, motion_speed=torch.tensor([6.0])) - head(c, u, motion_speed=torch.tensor([5.0]))
    rollout = torch.stack([torch.arange(1, 7) * 0.5, torch.zeros(6)], -1)
    assert not torch.allclose(d[0], rollout, atol=1e-6)


# --- end to end -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def motion_run(tmp_path_factory):
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    cfg = pipeline.load_config("tiny", {"data": {"camera_sweep": True}, "vla": {"motion": True}, "threads": 1,
                                        "refine": {"model": {"base": "motion", "command": True}}})
    run = tmp_path_factory.mktemp("motion_run")
    summary = pipeline.train(cfg, random_model_data(48, seed=0), run, device="cpu", progress=False)
    yield run, summary
    torch.set_num_threads(before)


def test_trains_and_the_sweeps_matter(motion_run, one_thread, monkeypatch):
    from vdrive_eval.model import inference  # noqa: PLC0415

    run, summary = motion_run
    assert set(summary["stages"].values()) == {"trained"}
    loaded = pipeline.load_run(run)
    val = random_model_data(24, seed=1)
    raw = []  # the refined trajectories before rounding: predict hands them to the heading rule
    heading = inference.headings_from_displacement
    monkeypatch.setattr(inference, "headings_from_displacement", lambda t: raw.append(t.copy()) or heading(t))
    p1 = pipeline.predict(loaded, val)
    p2 = pipeline.predict(loaded, val)
    assert p1 == p2
    assert len(raw) == 2 and raw[0].tobytes() == raw[1].tobytes()  # bit-identical
    assert len(p1) == 24 and len(next(iter(p1.values()))["trajectory"]) == 6
    # blanking the sweeps (the keyframe again: no motion) changes what the model predicts
    blank = random_model_data(24, seed=1)
    blank.sweep_image = blank.image.copy()
    blank.risky_sweep_image = blank.risky_image.copy()
    p3 = pipeline.predict(loaded, blank)
    traj = np.array([p1[t]["trajectory"] for t in val.tokens])
    traj3 = np.array([p3[t]["trajectory"] for t in val.tokens])
    assert np.abs(traj - traj3).max() > 1e-3
    # the data without sweeps are refused, naming the key
    bare = random_model_data(24, seed=1)
    bare.sweep_image = None
    with pytest.raises(InputError, match=r"data\.camera_sweep"):
        pipeline.predict(loaded, bare)


def test_run_records_the_doubled_channels(motion_run):
    run, _ = motion_run
    loaded = pipeline.load_run(run)
    assert loaded.info["image_shape"][0] == 6
    assert loaded.cfg["vla"]["motion"] and loaded.cfg["data"]["camera_sweep"]
