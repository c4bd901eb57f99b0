"""Comfortness: our Savitzky-Golay against scipy's, window/chunk rules, bounds, metric_info.json files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vdrive_eval.closedloop.comfort import (
    MAX_LON_ACC,
    comfortness,
    phase_unwrap,
    read_metric_info,
    route_comfort,
    savgol,
    window_passes,
)
from vdrive_eval.closedloop.records import parse_record
from vdrive_eval.errors import InputError

from .factories import raw_record


def steady(n, lon_acc=0.5, yaw_rate=0.1):
    """n steps driving along +x with constant longitudinal acceleration and yaw rate (rad/s)."""
    acc = np.tile([lon_acc, 0.0, 0.0], (n, 1))
    ang = np.tile([0.0, 0.0, yaw_rate], (n, 1))
    fwd = np.tile([1.0, 0.0, 0.0], (n, 1))
    right = np.tile([0.0, 1.0, 0.0], (n, 1))
    return acc, ang, fwd, right


@settings(max_examples=80, deadline=None)
@given(
    st.integers(3, 30),
    st.integers(0, 1),
    st.lists(st.floats(-50, 50), min_size=30, max_size=30),
)
def test_savgol_matches_scipy_default_mode(n, deriv, values):
    signal = pytest.importorskip("scipy.signal")
    y = np.array(values[:n])
    w = min(7, n)
    ours = savgol(y, w, 2, deriv=deriv, delta=0.1)
    ref = signal.savgol_filter(y, window_length=w, polyorder=2, deriv=deriv, delta=0.1)
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-8)


def test_savgol_is_exact_on_a_parabola():
    t = np.arange(12) * 0.1
    y = 3 * t**2 - t + 2
    np.testing.assert_allclose(savgol(y, 7, 2), y, atol=1e-12)
    np.testing.assert_allclose(savgol(y, 7, 2, deriv=1, delta=0.1), 6 * t - 1, atol=1e-9)


def test_phase_unwrap():
    out = phase_unwrap(np.array([3.0, -3.0, 3.1]))
    np.testing.assert_allclose(out, [3.0, -3.0 + 2 * np.pi, 3.1])


@pytest.mark.parametrize(
    "lon_acc, yaw_rate, passes",
    [
        (0.5, 0.1, True),
        (MAX_LON_ACC - 0.01, 0.0, True),
        (MAX_LON_ACC, 0.0, False),  # strict bound
        (-4.05, 0.0, False),
        (-4.04, 0.0, True),
        (0.0, 0.95, False),  # yaw rate bound is strict too
        (0.0, 0.94, True),
    ],
)
def test_window_bounds(lon_acc, yaw_rate, passes):
    assert window_passes(*steady(20, lon_acc, yaw_rate)) is passes


def test_lateral_acceleration_uses_the_right_vector():
    acc, ang, fwd, right = steady(20, lon_acc=0.0)
    acc[:, 1] = 5.0  # 5 m/s^2 sideways > 4.89
    assert window_passes(acc, ang, fwd, right) is False
    right[:] = [0.0, 0.0, 1.0]  # a right vector orthogonal to the acceleration: no lateral part
    acc[:, 1] = 5.0
    # |a| = 5 is constant so no jerk; lon = 0; lat = 0 -> passes
    assert window_passes(acc, ang, fwd, right) is True


def test_route_score_chunks_and_short_routes():
    acc, ang, fwd, right = steady(50)
    assert route_comfort(acc, ang, fwd, right) == 1.0  # 2 full chunks pass; last 10 steps dropped
    acc[5, 0] = 10.0  # spoil chunk 0 only
    assert route_comfort(acc, ang, fwd, right) == 0.5
    acc2, ang2, fwd2, right2 = steady(50)
    acc2[45, 0] = 10.0  # inside the dropped partial chunk: no effect
    assert route_comfort(acc2, ang2, fwd2, right2) == 1.0
    s_acc, s_ang, s_fwd, s_right = steady(15)
    s_acc[3, 0] = 10.0
    assert route_comfort(s_acc, s_ang, s_fwd, s_right) == 0.0  # <= 20 steps: one pass/fail window
    assert route_comfort(*steady(4)) == 1.0  # window shrinks to the 4 steps


def _write_metric_info(path, arrays):
    acc, ang, fwd, right = arrays
    data = {
        str(i): {
            "acceleration": acc[i].tolist(), "angular_velocity": ang[i].tolist(),
            "forward_vector": fwd[i].tolist(), "right_vector": right[i].tolist(),
            "location": [0, 0, 0], "rotation": [0, 0, 0],
        }
        for i in range(acc.shape[0])
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


def test_comfortness_over_records(tmp_path):
    good = parse_record(raw_record(1, save_name="r1"), "a.json")
    half = parse_record(raw_record(2, save_name="r2"), "a.json")
    _write_metric_info(tmp_path / "r1" / "metric_info.json", steady(40))
    arrays = steady(40)
    arrays[0][25, 0] = 9.0
    _write_metric_info(tmp_path / "r2" / "metric_info.json", arrays)
    value, scores = comfortness([good, half], tmp_path)
    assert scores == [1.0, 0.5] and value == 75.0


def test_missing_metric_info_names_route_and_path(tmp_path):
    r = parse_record(raw_record(1, save_name="r1"), "a.json")
    with pytest.raises(InputError, match=r"r1/metric_info.json: route RouteScenario_1_rep0: no metric_info.json"):
        comfortness([r], tmp_path)


def test_bad_metric_info(tmp_path):
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"0": {"acceleration": [1, 2, 3]}}))
    with pytest.raises(InputError, match="step 0: field 'angular_velocity'"):
        read_metric_info(p, "RouteScenario_1_rep0")
    _write_metric_info(p, steady(2))
    with pytest.raises(InputError, match="has 2 step"):
        read_metric_info(p, "RouteScenario_1_rep0")
