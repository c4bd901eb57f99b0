"""The plane sweep reads the ego's forward displacement from two rendered frames of a textured road.

The frames come from the renderer itself (``FrameRenderer``, texture on): the camera sweep from pose
``(0, 0, yaw)`` and its keyframe ``d`` metres further along the heading, ``(d cos yaw, d sin yaw, yaw)``.
The ground is a wide flat road without lines, so only the ground texture shows the motion.

Tolerance of the speed: the candidate shifts are 5 cm apart and the parabola refinement moves the
estimate by at most half a step around the argmin; when the argmin is the true shift's bin (asserted
first) the error is therefore at most 0.025 m, i.e. 0.025 / sweep_s = 0.3 m/s. For a displacement between
two candidates the argmin is one of the two bracketing bins, and that bin's centre +- half a step
lies at most 0.055 m from any point between them (0.05 + 0.025 - the 0.02 to the nearer end, worst case).
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vdrive_eval.geometry.camera import PinholeCamera  # noqa: E402
from vdrive_eval.model.motion import DEFAULT_SHIFTS_M, PlaneSweep  # noqa: E402
from vdrive_eval.synth.render import FrameRenderer, SceneGeometry  # noqa: E402

SWEEP_S = 1.0 / 12.0
STEP = 0.05
CAM = PinholeCamera.front()  # 192 x 96: the grid's 5 cm steps stay well resolved
XS = np.linspace(-100.0, 300.0, 81)
# a road 60 m wide along +x, no painted lines: the whole ground grid lies on textured asphalt
WIDE_ROAD = SceneGeometry([np.concatenate([np.stack([XS, np.full_like(XS, -30.0)], 1),
                                           np.stack([XS, np.full_like(XS, 30.0)], 1)[::-1]])])


@pytest.fixture(scope="module")
def renderer():
    return FrameRenderer(CAM)


@pytest.fixture(scope="module")
def sweep():
    return PlaneSweep(CAM, SWEEP_S)


def image(renderer, pose) -> np.ndarray:
    return renderer.render(WIDE_ROAD, pose).rgb.transpose(2, 0, 1).astype(np.float32) / 255.0


def pair(renderer, d: float, yaw: float, start=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(keyframe [1, 3, H, W], sweep [1, 3, H, W]) of a drive of ``d`` m along ``yaw``."""
    x0, y0 = start
    key = image(renderer, (x0 + d * np.cos(yaw), y0 + d * np.sin(yaw), yaw))
    return key[None], image(renderer, (x0, y0, yaw))[None]


def test_default_shifts():
    assert DEFAULT_SHIFTS_M[0] == 0.0 and DEFAULT_SHIFTS_M[-1] == 2.0 and len(DEFAULT_SHIFTS_M) == 41
    np.testing.assert_allclose(np.diff(DEFAULT_SHIFTS_M), STEP, atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.4, -1.2])
@pytest.mark.parametrize("d", [0.35, 0.8, 1.3])
def test_recovers_the_displacement(one_thread, renderer, sweep, d, yaw):
    key, swp = pair(renderer, d, yaw, start=(3.0, -2.0))
    costs = sweep.costs(key, swp)
    assert costs.shape == (1, len(DEFAULT_SHIFTS_M)) and np.isfinite(costs).all()
    true = int(round(d / STEP))
    assert int(np.argmin(costs[0])) == true
    # the true shift is a clear minimum: every shift 0.3 m or more away costs more (by a margin)
    far = np.abs(DEFAULT_SHIFTS_M - d) >= 0.3 - 1e-9
    assert costs[0, far].min() > 1.5 * costs[0, true]
    v = float(sweep.speed(costs)[0])
    assert v == pytest.approx(d / SWEEP_S, abs=0.5 * STEP / SWEEP_S + 1e-6)  # 0.3 m/s, module docstring


@pytest.mark.parametrize("d", [0.52, 1.17])
def test_displacement_between_candidates(one_thread, renderer, sweep, d):
    key, swp = pair(renderer, d, 0.25)
    costs = sweep.costs(key, swp)
    lo = int(np.floor(d / STEP))
    assert int(np.argmin(costs[0])) in (lo, lo + 1)
    assert float(sweep.speed(costs)[0]) * SWEEP_S == pytest.approx(d, abs=0.055)


def test_standing_still_reads_zero(one_thread, renderer, sweep):
    key, swp = pair(renderer, 0.0, 0.7, start=(-12.0, 5.0))
    costs = sweep.costs(key, swp)
    # the same image sampled at the same points: no difference at all at shift 0
    assert costs[0, 0] == 0.0 and (costs[0, 1:] > 0).all()
    assert sweep.speed(costs)[0] == 0.0


def test_batches_and_speeds_per_row(one_thread, renderer, sweep):
    ds = (0.0, 0.35, 0.8, 1.3)
    pairs = [pair(renderer, d, 0.1 * i) for i, d in enumerate(ds)]
    key = np.concatenate([k for k, _ in pairs])
    swp = np.concatenate([s for _, s in pairs])
    costs = sweep.costs(key, swp, batch=3)  # two batches, one of them partial
    for i, (k, s) in enumerate(pairs):
        np.testing.assert_allclose(costs[i], sweep.costs(k, s)[0], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(sweep.speed(costs) * SWEEP_S, ds, atol=0.5 * STEP + 1e-6)
    f = sweep.features(costs)
    assert f.dtype == np.float32 and f.shape == costs.shape
    np.testing.assert_array_equal(f.min(1), 0.0)
    np.testing.assert_allclose(f.max(1), 1.0, atol=1e-6)
    assert ((f >= 0) & (f <= 1)).all()
    np.testing.assert_array_equal(f.argmin(1), np.round(np.array(ds) / STEP).astype(int))


def test_features_by_hand():
    f = PlaneSweep.features(np.array([[3.0, 1.0, 2.0, 5.0], [2.0, 2.0, 2.0, 2.0]]))
    np.testing.assert_allclose(f, [[0.5, 0.0, 0.25, 1.0], [0.0, 0.0, 0.0, 0.0]], atol=1e-7)


def test_speed_by_hand():
    ps = PlaneSweep(CAM, 0.5, shifts_m=np.array([0.0, 1.0, 2.0, 3.0]))
    # a parabola with its vertex at 1.25 sampled at 0..3: refined exactly; an argmin at an end is not refined
    c = np.array([[(s - 1.25) ** 2 for s in range(4)], [0.0, 1.0, 4.0, 9.0], [9.0, 4.0, 1.0, 0.5]])
    np.testing.assert_allclose(ps.speed(c), [1.25 / 0.5, 0.0, 3.0 / 0.5], atol=1e-6)


def test_unseen_shifts_are_nan_and_handled(one_thread, renderer):
    # shifts of 50 m and 100 m put every keyframe sample behind the camera
    ps = PlaneSweep(CAM, SWEEP_S, shifts_m=np.array([0.0, 0.4, 0.8, 1.2, 50.0, 100.0]))
    assert ps.valid.any(1).tolist() == [True, True, True, True, False, False]
    key = np.concatenate([pair(renderer, d, 0.0)[0] for d in (0.4, 0.8)])
    swp = np.concatenate([pair(renderer, d, 0.0)[1] for d in (0.4, 0.8)])
    costs = ps.costs(key, swp)
    assert np.isnan(costs[:, 4:]).all() and np.isfinite(costs[:, :4]).all()
    np.testing.assert_allclose(ps.speed(costs) * SWEEP_S, [0.4, 0.8], atol=0.2)
    f = ps.features(costs)
    assert np.isfinite(f).all() and ((f >= 0) & (f <= 1)).all()
    np.testing.assert_array_equal(f.min(1), 0.0)
    np.testing.assert_array_equal(f[:, 4:], 1.0)  # unseen: as bad as the row's worst
    # each row is scaled on its own: the same row alone or beside another gives the same features
    for i in range(2):
        np.testing.assert_array_equal(ps.features(costs[i:i + 1])[0], f[i])
    scaled = costs.copy()
    scaled[1] *= 10.0
    np.testing.assert_array_equal(ps.features(scaled)[0], f[0])


def test_a_camera_that_sees_no_grid_point(one_thread):
    # pitched up: no pixel looks at the ground, every cost is NaN; speed 0, features 0, nothing raises
    cam = PinholeCamera.front(width=16, height=8, pitch_down_deg=-40.0)
    ps = PlaneSweep(cam, SWEEP_S)
    assert not ps.valid.any()
    rng = np.random.default_rng(0)
    costs = ps.costs(rng.random((2, 3, 8, 16)), rng.random((2, 3, 8, 16)))
    assert np.isnan(costs).all()
    np.testing.assert_array_equal(ps.speed(costs), 0.0)
    np.testing.assert_array_equal(ps.features(costs), 0.0)


def test_a_tiny_camera_still_reads_the_motion(one_thread):
    # 64 x 32: the whole grid is seen, coarsely; the argmin still lands within a few candidates
    cam = PinholeCamera.front(width=64, height=32)
    r = FrameRenderer(cam)
    ps = PlaneSweep(cam, SWEEP_S)
    assert ps.valid.any(1).all()
    key, swp = pair(r, 0.8, 0.0)
    v = float(ps.speed(ps.costs(key, swp))[0]) * SWEEP_S
    assert v == pytest.approx(0.8, abs=0.15)


def test_refuses_a_non_positive_sweep_offset():
    for s in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="sweep_s"):
            PlaneSweep(CAM, s)
