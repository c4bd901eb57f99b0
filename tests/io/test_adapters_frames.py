"""convert_frame: per-sample lidar_top <-> ego with the ground truth's lidar_to_ego."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import shared_path
from vdrive_eval.errors import InputError
from vdrive_eval.io.adapters import convert_frame
from vdrive_eval.io.files import read_json

TOK_A = "0123456789abcdef0123456789abcdef"
TOK_B = "fedcba9876543210fedcba9876543210"
NUSC_L2E = {"x": 0.985793, "y": 0.0, "yaw": -math.pi / 2}


def preds(frame, trajs, headings=None):
    out = {"format": "vdrive-eval/predictions", "version": 1, "method": "m", "frame": frame,
           "source": {"format": "vad", "frame": "lidar_top", "file": "r.pkl"}, "predictions": {}}
    for i, (tok, traj) in enumerate(trajs.items()):
        out["predictions"][tok] = {"trajectory": traj}
        if headings is not None:
            out["predictions"][tok]["heading"] = headings[i]
    return out


def gt_of(**l2e_by_token):
    return {"format": "vdrive-eval/groundtruth", "samples": [
        {"token": tok, "lidar_to_ego": l2e} for tok, l2e in l2e_by_token.items()]}


GT = gt_of(**{TOK_A: NUSC_L2E, TOK_B: {"x": 1.0, "y": 2.0, "yaw": 0.0}})


def test_golden_lidar_to_ego():
    # lidar (0, 10) is 10 m ahead of the sensor, which sits 0.985793 m ahead of the rear axle
    p = preds("lidar_top", {TOK_A: [[0.0, 10.0]] * 6, TOK_B: [[3.0, -1.0]] * 6})
    out = convert_frame(p, "ego", GT)
    assert out["frame"] == "ego"
    np.testing.assert_allclose(out["predictions"][TOK_A]["trajectory"], [[10.985793, 0.0]] * 6, atol=1e-12)
    # yaw 0, translation (1, 2): a pure shift
    np.testing.assert_allclose(out["predictions"][TOK_B]["trajectory"], [[4.0, 1.0]] * 6, atol=1e-12)
    assert out["source"] == p["source"]  # still says where it came from


def test_golden_lidar_right_is_ego_minus_y():
    out = convert_frame(preds("lidar_top", {TOK_A: [[3.0, 0.0]] * 6}), "ego", GT)
    np.testing.assert_allclose(out["predictions"][TOK_A]["trajectory"], [[0.985793, -3.0]] * 6, atol=1e-12)


def test_golden_ego_to_lidar():
    out = convert_frame(preds("ego", {TOK_A: [[10.985793, 0.0]] * 6}), "lidar_top", GT)
    np.testing.assert_allclose(out["predictions"][TOK_A]["trajectory"], [[0.0, 10.0]] * 6, atol=1e-12)


def test_heading_converted():
    # straight ahead is pi/2 in lidar_top and 0 in ego
    p = preds("lidar_top", {TOK_A: [[0.0, 1.0]] * 6}, headings=[[math.pi / 2] * 6])
    out = convert_frame(p, "ego", GT)
    np.testing.assert_allclose(out["predictions"][TOK_A]["heading"], [0.0] * 6, atol=1e-12)


def test_input_not_modified():
    p = preds("lidar_top", {TOK_A: [[0.0, 10.0]] * 6})
    before = copy.deepcopy(p)
    convert_frame(p, "ego", GT)
    assert p == before


def test_same_frame_needs_no_gt():
    p = preds("lidar_top", {TOK_A: [[0.0, 10.0]] * 6})
    out = convert_frame(p, "lidar_top", None)
    assert out == p and out is not p


def test_missing_token_in_gt():
    p = preds("lidar_top", {TOK_A: [[0.0, 10.0]] * 6, TOK_B: [[0.0, 1.0]] * 6})
    with pytest.raises(InputError, match=rf"prediction '{TOK_B}': is not in the ground truth \(1 samples\)"):
        convert_frame(p, "ego", gt_of(**{TOK_A: NUSC_L2E}))


def test_converting_without_gt():
    with pytest.raises(InputError, match="from lidar_top to ego needs the ground truth"):
        convert_frame(preds("lidar_top", {TOK_A: [[0.0, 1.0]] * 6}), "ego", None)


def test_gt_without_lidar_to_ego():
    with pytest.raises(InputError, match="ground truth sample 0: has no 'lidar_to_ego'"):
        convert_frame(preds("lidar_top", {TOK_A: [[0.0, 1.0]] * 6}), "ego", {"samples": [{"token": TOK_A}]})


finite = st.floats(-100, 100, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=6, max_size=6), finite, finite, st.floats(-math.pi, math.pi))
def test_round_trip_and_distances_preserved(points, tx, ty, yaw):
    gt = gt_of(**{TOK_A: {"x": tx, "y": ty, "yaw": yaw}})
    p = preds("lidar_top", {TOK_A: [list(xy) for xy in points]})
    ego = convert_frame(p, "ego", gt)
    back = convert_frame(ego, "lidar_top", gt)
    np.testing.assert_allclose(back["predictions"][TOK_A]["trajectory"], points, atol=1e-9)
    # a rigid transform keeps the distances between waypoints (what L2 between two files measures)
    a, b = np.array(points), np.array(ego["predictions"][TOK_A]["trajectory"])
    np.testing.assert_allclose(np.linalg.norm(np.diff(a, axis=0), axis=1),
                               np.linalg.norm(np.diff(b, axis=0), axis=1), atol=1e-9)


def test_reference_predictions_round_trip():
    gt = read_json(shared_path("data", "openloop-reference", "gt.json"))
    p = read_json(shared_path("data", "openloop-reference", "preds.json"))
    ego = convert_frame(p, "ego", gt)
    back = convert_frame(ego, "lidar_top", gt)
    for tok, pred in p["predictions"].items():
        np.testing.assert_allclose(back["predictions"][tok]["trajectory"], pred["trajectory"], atol=1e-9)
    # cross-check the first sample by hand: ego = (y_lidar + 0.985793, -x_lidar) for yaw -pi/2
    tok, pred = next(iter(p["predictions"].items()))
    sample = next(s for s in gt["samples"] if s["token"] == tok)
    assert sample["lidar_to_ego"] == {"x": 0.985793, "y": 0.0, "yaw": -math.pi / 2}
    expected = [[y + 0.985793, -x] for x, y in pred["trajectory"]]
    np.testing.assert_allclose(ego["predictions"][tok]["trajectory"], expected, atol=1e-9)
