"""The renderer's ground texture: a fixed pattern in global coordinates that leaves the segmentation alone.

``ground_texture`` is checked against an independent evaluation of its definition (the lattice hash in
Python's unbounded integers wrapped to int64 by hand, the smoothstep value noise at hand-picked points),
for its range, its continuity (a Lipschitz bound derived from the octaves), its independence of how
the points are batched, and its 0.5 m scale; the renderer with and without it is compared pixel by
pixel on a tiny camera.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vdrive_eval.geometry.camera import PinholeCamera
from vdrive_eval.synth.render import (
    GRASS,
    HAZE,
    ROAD,
    TEXTURE_AMPLITUDE,
    TEXTURE_OCTAVES,
    AgentBox,
    FrameRenderer,
    SceneGeometry,
    ego_to_global,
    ground_texture,
)

CAM = PinholeCamera.front(width=64, height=32)
TEXTURED = FrameRenderer(CAM)
FLAT = FrameRenderer(CAM, texture=False)
XS = np.linspace(-100.0, 300.0, 81)


def line(y: float) -> np.ndarray:
    return np.stack([XS, np.full_like(XS, y)], axis=1)


# a straight road along +x, drivable |y| <= 4, one solid border at y = 0: road, white and grass in view
ROAD_GEOM = SceneGeometry([np.concatenate([line(-4.0), line(4.0)[::-1]])], [(line(0.0), "solid")])
GRASS_ONLY = SceneGeometry([])
POSE = (10.0, -1.5, 0.05)
CAR = AgentBox(center=np.array([22.0, -1.5, 0.8]), wlh=np.array([1.9, 4.5, 1.6]), yaw=0.0, category="vehicle.car")

coord = st.floats(-1e5, 1e5, allow_nan=False)


# --- an independent evaluation of the definition ------------------------------------------------

def _wrap(v: int) -> int:
    """Python int -> the int64 two's-complement value (numpy's wrap-around)."""
    v &= (1 << 64) - 1
    return v - (1 << 64) if v >= 1 << 63 else v


def lattice_ref(i: int, j: int, salt: int) -> float:
    h = _wrap(_wrap(i * 73856093) ^ _wrap(j * 19349663) ^ _wrap(salt * 83492791))
    h = _wrap((h ^ (h >> 13)) * 1274126177)
    h = h ^ (h >> 16)
    return (h & 0xFFFF) / 32768.0 - 1.0


def texture_ref(x: float, y: float) -> float:
    out = 0.0
    for k, (cell, weight) in enumerate(TEXTURE_OCTAVES):
        gx, gy = x / cell, y / cell
        i, j = int(np.floor(gx)), int(np.floor(gy))
        s = [(t * t * (3 - 2 * t)) for t in (gx - i, gy - j)]
        top = lattice_ref(i, j, k) + s[0] * (lattice_ref(i + 1, j, k) - lattice_ref(i, j, k))
        bottom = lattice_ref(i, j + 1, k) + s[0] * (lattice_ref(i + 1, j + 1, k) - lattice_ref(i, j + 1, k))
        out += weight * (top + s[1] * (bottom - top))
    return out


def test_octaves_are_the_documented_ones():
    # the rest of this file's hand computations assume these
    assert TEXTURE_OCTAVES == ((0.5, 0.6), (2.0, 0.4))


def test_golden_values_at_lattice_points():
    # the origin: the hash of (0, 0, salt 0) is 0 -> lattice value -1; octave 1's value is looked up
    assert lattice_ref(0, 0, 0) == -1.0
    assert ground_texture(np.array([0.0, 0.0])) == pytest.approx(0.6 * -1.0 + 0.4 * lattice_ref(0, 0, 1), abs=1e-12)
    # on a lattice point of both octaves (multiples of 2 m) the value is the weighted lattice values
    for x, y in ((2.0, 4.0), (-6.0, 10.0), (1000.0, -2.0)):
        expected = 0.6 * lattice_ref(int(x / 0.5), int(y / 0.5), 0) + 0.4 * lattice_ref(int(x / 2), int(y / 2), 1)
        assert ground_texture(np.array([x, y])) == pytest.approx(expected, abs=1e-12)
    # half-way between two fine lattice points the smoothstep weight is exactly 1/2; octave 1 at
    # x/2 = 0.125: smoothstep(0.125) = 0.125^2 (3 - 0.25) = 0.04296875
    v = ground_texture(np.array([0.25, 0.0]))
    fine = 0.5 * (lattice_ref(0, 0, 0) + lattice_ref(1, 0, 0))
    coarse = lattice_ref(0, 0, 1) + 0.04296875 * (lattice_ref(1, 0, 1) - lattice_ref(0, 0, 1))
    assert v == pytest.approx(0.6 * fine + 0.4 * coarse, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(coord, coord)
def test_matches_the_independent_evaluation(x, y):
    assert ground_texture(np.array([x, y])) == pytest.approx(texture_ref(x, y), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=40))
def test_range_and_determinism(points):
    xy = np.array(points, dtype=np.float64)
    t = ground_texture(xy)
    assert t.shape == (len(xy),)
    # lattice values lie in [-1, 1) and the weights sum to 1
    assert np.all(t >= -1.0) and np.all(t <= 1.0)
    np.testing.assert_array_equal(ground_texture(xy), t)
    np.testing.assert_array_equal(ground_texture(xy.copy()), t)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=6, max_size=6), st.permutations(range(6)))
def test_a_point_gets_its_value_whatever_the_batch(points, order):
    xy = np.array(points, dtype=np.float64)
    alone = np.array([float(ground_texture(p)) for p in xy])        # one at a time, shape [2]
    np.testing.assert_array_equal(ground_texture(xy), alone)          # [6, 2]
    np.testing.assert_array_equal(ground_texture(xy.reshape(2, 3, 2)), alone.reshape(2, 3))
    np.testing.assert_array_equal(ground_texture(xy[list(order)]), alone[list(order)])
    # a point sits among other points (a longer batch) and gets the same value
    big = np.concatenate([xy, xy + 0.37, xy[::-1]])
    np.testing.assert_array_equal(ground_texture(big)[:6], alone)


#: |d texture / dx| <= sum over octaves of weight * 1.5 (max smoothstep slope) * 2 (max lattice step) / cell
LIPSCHITZ_PER_AXIS = sum(w * 1.5 * 2.0 / c for c, w in TEXTURE_OCTAVES)  # 3.6 + 0.6 = 4.2 per m


@settings(max_examples=200, deadline=None)
@given(coord, coord, st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))
def test_continuous_across_cell_borders(x, y, dx, dy):
    # no seams where the floor() switches cells: a Lipschitz bound from the definition holds everywhere
    a, b = ground_texture(np.array([[x, y], [x + dx, y + dy]]))
    assert abs(a - b) <= LIPSCHITZ_PER_AXIS * (abs(dx) + abs(dy)) + 1e-9


def test_varies_at_the_half_metre_scale_and_is_not_constant():
    rng = np.random.default_rng(0)
    p = rng.uniform(-500.0, 500.0, (4000, 2))
    t = ground_texture(p)
    assert t.std() > 0.2
    for step in ((0.5, 0.0), (0.0, 0.5)):
        d = np.abs(ground_texture(p + np.array(step)) - t)
        # measured 0.97 of the pairs differ by more than 0.01 and 0.87 by more than 0.05
        assert (d > 0.01).mean() > 0.9
        assert (d > 0.05).mean() > 0.75
    # over a 20 m patch the pattern is far from flat
    g = np.stack(np.meshgrid(np.arange(0, 20, 0.1), np.arange(0, 20, 0.1)), -1)
    patch = ground_texture(g)
    assert patch.shape == g.shape[:2] and patch.max() - patch.min() > 1.0


# --- the renderer ---------------------------------------------------------------------------------

def _ground_index():
    """[H, W] index of each ground pixel into the renderer's per-ground-pixel arrays (-1 elsewhere)."""
    idx = np.full(TEXTURED.ground_mask.shape, -1)
    idx[TEXTURED.ground_mask] = np.arange(TEXTURED.ground_mask.sum())
    return idx


def test_texture_off_gives_exactly_the_flat_palette():
    frame = FLAT.render(ROAD_GEOM, POSE)
    idx = _ground_index()
    road = frame.seg[0] & ~frame.seg[1]
    grass = TEXTURED.ground_mask & ~frame.seg[0]
    assert road.sum() > 100 and grass.sum() > 100 and frame.seg[1].sum() > 10
    np.testing.assert_array_equal(frame.rgb[road], FLAT.palette[1, idx[road]])
    np.testing.assert_array_equal(frame.rgb[grass], FLAT.palette[0, idx[grass]])
    np.testing.assert_array_equal(frame.rgb[frame.seg[1]], FLAT.palette[2, idx[frame.seg[1]]])
    np.testing.assert_array_equal(frame.rgb[~TEXTURED.ground_mask], FLAT.background[~TEXTURED.ground_mask])
    # the palette is the fogged flat colour: ROAD / GRASS at the near rows (hardly any fog) within rounding
    near = idx[-1]
    np.testing.assert_allclose(FLAT.palette[1, near], ROAD * (1 - FLAT.ground_fog[near, None])
                               + HAZE * FLAT.ground_fog[near, None], atol=0.5)


def test_texture_changes_only_the_ground_colour():
    on = TEXTURED.render(ROAD_GEOM, POSE, [CAR])
    off = FLAT.render(ROAD_GEOM, POSE, [CAR])
    assert on.objects.sum() > 10
    np.testing.assert_array_equal(on.seg, off.seg)
    np.testing.assert_array_equal(on.objects, off.objects)
    sky = ~TEXTURED.ground_mask
    np.testing.assert_array_equal(on.rgb[sky], off.rgb[sky])
    np.testing.assert_array_equal(on.rgb[on.objects], off.rgb[on.objects])  # agents drawn over the ground
    ground = TEXTURED.ground_mask & ~on.objects
    differs = (on.rgb != off.rgb).any(-1)
    assert differs[ground].mean() > 0.5
    assert not differs[sky].any()


def test_textured_road_follows_the_pattern_at_its_global_point():
    # an independent route to each pixel's ground point (backproject its centre, move it by the pose):
    # near pixels (fade 1) show ROAD (1 + a_road t(xy)), fogged, rounded to the nearest level
    frame = TEXTURED.render(ROAD_GEOM, POSE)
    idx = _ground_index()
    road = frame.seg[0] & ~frame.seg[1] & (np.arange(CAM.height)[:, None] >= 26)
    r, c = np.nonzero(road)
    assert len(r) > 50
    g = idx[r, c]
    assert np.all(TEXTURED.texture_fade[g] == 1.0)
    ego = CAM.backproject_ground(np.stack([c + 0.5, r + 0.5], -1))
    t = ground_texture(ego_to_global(ego, POSE))
    fog = TEXTURED.ground_fog[g, None]
    expected = ROAD * (1 + TEXTURE_AMPLITUDE[1] * t[:, None]) * (1 - fog) + HAZE * fog
    assert np.abs(frame.rgb[r, c] - expected).max() <= 0.5 + 1e-9


def test_pattern_is_fixed_in_global_coordinates_not_to_the_camera():
    # the whole scene and the ego moved by the same offset: the segmentation is the same (the road
    # geometry relative to the camera is), the texture is not (it is tied to the global ground point)
    dx, dy = 37.3, -11.1
    moved = SceneGeometry([np.concatenate([line(-4.0), line(4.0)[::-1]]) + [dx, dy]], [(line(0.0) + [dx, dy], "solid")])
    a = TEXTURED.render(ROAD_GEOM, POSE)
    b = TEXTURED.render(moved, (POSE[0] + dx, POSE[1] + dy, POSE[2]))
    np.testing.assert_array_equal(a.seg, b.seg)
    np.testing.assert_array_equal(FLAT.render(ROAD_GEOM, POSE).rgb, FLAT.render(moved, (POSE[0] + dx, POSE[1] + dy, POSE[2])).rgb)
    near = TEXTURED.ground_mask & (np.arange(CAM.height)[:, None] >= 24)
    assert (a.rgb != b.rgb).any(-1)[near].mean() > 0.5


def test_texture_fades_toward_the_horizon():
    on = TEXTURED.render(GRASS_ONLY, POSE).rgb.astype(np.float64)
    off = FLAT.render(GRASS_ONLY, POSE).rgb.astype(np.float64)
    dev = np.abs(on - off).mean(-1)                           # [H, W] texture-induced change
    rows = np.nonzero(TEXTURED.ground_mask.any(1))[0]
    far, near = rows[:3], rows[-6:]                           # fade < 0.09 vs fade 1 (see texture_fade)
    idx = _ground_index()
    assert TEXTURED.texture_fade[idx[far]].max() < 0.1 and TEXTURED.texture_fade[idx[near]].min() == 1.0
    # near: 0.22 * 70 * |t| ~ 5 levels on average; far: under 0.1 * 0.22 * 195 (fully hazed) ~ 4 at most
    assert dev[near].mean() > 2.0
    assert dev[far].mean() < 0.5 * dev[near].mean()
    assert dev[near].std() > dev[far].std()
    # the grass without texture is one colour per row (fog depends on the distance only, here per row
    # up to the columns' distance), with texture it varies along the row
    assert np.ptp(on[near[-1]], axis=0).max() > np.ptp(off[near[-1]], axis=0).max() + 3
    assert np.all(np.abs(on[near] - off[near]) <= TEXTURE_AMPLITUDE[0] * GRASS.max() + 1)
