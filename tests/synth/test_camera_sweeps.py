"""Camera sweeps of the camera world: the CAM_FRONT frame ``sweep_s`` (1/12 s) before each keyframe.

Hand-computed poses of :func:`sweep_pose` / :func:`risky_sweep_pose` / :func:`sweep_boxes`, the
Hermite error bound on circular arcs, and a tiny rendered world read back through nuscenes-devkit,
cross-checked against a world rendered without sweeps.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from vdrive_eval.cli import main
from vdrive_eval.errors import InputError
from vdrive_eval.geometry.quaternion import quaternion_yaw
from vdrive_eval.synth.camera import (
    CAMERA_VERSION,
    CHANNEL,
    INDEX_NAME,
    SCENE_ARRAYS,
    SCENE_FOLDER,
    STEP_S,
    SWEEP_ARRAYS,
    _Dataset,
    _load_tables,
    decode_png,
    load_camera_index,
    load_camera_scene,
    load_camera_world,
    render_camera,
    risky_sweep_pose,
    sweep_boxes,
    sweep_pose,
)
from vdrive_eval.synth.dataset import write_dataset
from vdrive_eval.synth.render import AgentBox, FrameRenderer, SceneGeometry, ego_to_global
from vdrive_eval.synth.sidecar import load_world

VERSION = "v1.0-mini"
H, W = 32, 64
SWEEP_US = 83333  # round(1e6 / 12): the sweep's offset before its keyframe in the tables


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


# ----------------------------------------------------------------------------------------------
# sweep_pose


def test_sweep_pose_reproduces_uniform_straight_motion_exactly():
    # keyframes 0.5 s apart at 4 m/s along +x; u = 1 - 0.125 / 0.5 = 0.75 is dyadic, so exact
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    out = sweep_pose(poses, np.array([4.0, 4.0]), 1, 0.125)
    assert out.tolist() == [1.5, 0.0, 0.0]  # 4 * (0.5 - 0.125)


@settings(max_examples=60, deadline=None)
@given(v=st.floats(0.1, 30.0), d=st.floats(0.005, 0.49), heading=st.floats(-math.pi, math.pi),
       x0=st.floats(-500, 500), y0=st.floats(-500, 500))
def test_sweep_pose_on_any_straight_line_at_constant_speed(v, d, heading, x0, y0):
    c, s = math.cos(heading), math.sin(heading)
    poses = np.array([[x0, y0, heading], [x0 + 0.5 * v * c, y0 + 0.5 * v * s, heading]])
    out = sweep_pose(poses, np.array([v, v]), 1, d)
    np.testing.assert_allclose(out[:2], [x0 + v * (0.5 - d) * c, y0 + v * (0.5 - d) * s], rtol=0, atol=1e-9)
    assert abs(_wrap(out[2] - heading)) < 1e-9


def test_sweep_pose_reproduces_uniformly_accelerated_motion():
    # x(t) = 2 t + 4 t^2 (v = 2 + 8 t): x(0.5) = 2, v(0.5) = 6; the cubic Hermite is exact on it.
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    out = sweep_pose(poses, np.array([2.0, 6.0]), 1, 0.125)  # t = 0.375
    assert out.tolist() == [1.3125, 0.0, 0.0]  # 0.75 + 4 * 0.140625


def test_sweep_pose_before_the_first_keyframe_moves_back_along_the_heading():
    # heading +y at 6 m/s: 1/12 s earlier the ego was 0.5 m further down y; keyframe 1 plays no part
    poses = np.array([[3.0, 4.0, math.pi / 2], [100.0, -50.0, 2.0]])
    out = sweep_pose(poses, np.array([6.0, 1.0]), 0, 1 / 12)
    np.testing.assert_allclose(out, [3.0, 3.5, math.pi / 2], rtol=0, atol=1e-12)
    # standing still at the first keyframe: the same pose
    assert sweep_pose(poses, np.array([0.0, 1.0]), 0, 1 / 12).tolist() == [3.0, 4.0, math.pi / 2]


def test_sweep_pose_standing_still_keeps_the_position_and_interpolates_the_yaw():
    poses = np.array([[2.0, -1.0, 0.2], [2.0, -1.0, 0.6]])
    out = sweep_pose(poses, np.zeros(2), 1, 0.125)
    assert out[:2].tolist() == [2.0, -1.0]
    assert out[2] == pytest.approx(0.2 + 0.75 * 0.4, abs=1e-15)  # 0.5
    # across the +-pi cut: 3.0 -> -3.0 turns by 2 pi - 6 (0.283 rad), not by -6
    poses = np.array([[2.0, -1.0, 3.0], [2.0, -1.0, -3.0]])
    out = sweep_pose(poses, np.zeros(2), 1, 0.125)
    assert out[:2].tolist() == [2.0, -1.0]
    assert abs(_wrap(out[2] - (3.0 + 0.75 * (2 * math.pi - 6.0)))) < 1e-12


def _arc_case(radius, speed, d, turn, theta0, centre):
    """Keyframes k-1, k on a circle driven at constant speed; the sweep's pose and the true one."""
    h, omega = STEP_S, speed / radius
    th = [theta0, theta0 + turn * omega * h]
    poses = np.array([[centre[0] + radius * math.cos(t), centre[1] + radius * math.sin(t), t + turn * math.pi / 2]
                      for t in th])
    got = sweep_pose(poses, np.array([speed, speed]), 1, d)
    t = th[1] - turn * omega * d
    true = np.array([centre[0] + radius * math.cos(t), centre[1] + radius * math.sin(t), t + turn * math.pi / 2])
    return got, true, poses


def _arc_bounds(radius, speed, d):
    """Error bounds of the cubic Hermite on the arc (curve f(t), |f''''| = R w^4 per component, w = v / R).

    Position (pointwise Hermite remainder): |f_i - H_i| <= max|f_i''''| / 4! (t - t0)^2 (t - t1)^2,
    with t - t0 = h - d and t1 - t = d, for each of the two components: |e| <= sqrt(2) R w^4
    (d (h - d))^2 / 24. Heading: the derivative error of the cubic Hermite is at most
    sqrt(3) / 216 h^3 max|f''''| per component (Birkhoff & Priver 1967, the constant attained by
    f = t^4), so the velocity is off by |e'| <= sqrt(6) / 216 h^3 R w^4 and its direction by at most
    asin(|e'| / v). Plus 1e-9 for rounding at coordinates of a few hundred metres."""
    h, omega = STEP_S, speed / radius
    pos = math.sqrt(2) * radius * omega ** 4 * (d * (h - d)) ** 2 / 24
    vel = math.sqrt(6) / 216 * h ** 3 * radius * omega ** 4
    return pos + 1e-9, math.asin(min(1.0, vel / speed)) + 1e-9


@settings(max_examples=80, deadline=None)
@given(radius=st.floats(5.0, 300.0), speed_frac=st.floats(0.02, 1.0), d=st.floats(0.005, 0.49),
       turn=st.sampled_from([1, -1]), theta0=st.floats(-math.pi, math.pi),
       cx=st.floats(-300, 300), cy=st.floats(-300, 300))
def test_sweep_pose_on_a_circular_arc_is_within_the_hermite_bound(radius, speed_frac, d, turn, theta0, cx, cy):
    # sensible driving: up to 20 m/s and 9 m/s^2 of lateral acceleration (w h <= 0.67 rad at R = 5 m)
    speed = speed_frac * min(20.0, math.sqrt(9.0 * radius))
    got, true, _ = _arc_case(radius, speed, d, turn, theta0, (cx, cy))
    pos_tol, yaw_tol = _arc_bounds(radius, speed, d)
    assert math.hypot(*(got[:2] - true[:2])) <= pos_tol
    assert abs(_wrap(got[2] - true[2])) <= yaw_tol


def test_arc_bound_is_tight_and_linear_interpolation_would_fail_it():
    """The tolerance above is no formality: on a tight turn (R 5 m, 6.7 m/s, 1/12 s) the Hermite's
    error is 70 % of its bound, and the chord (linear interpolation) misses the arc by 30x the bound."""
    got, true, poses = _arc_case(5.0, 6.7, 1 / 12, 1, 0.3, (5.0, -2.0))
    pos_tol, yaw_tol = _arc_bounds(5.0, 6.7, 1 / 12)
    err = math.hypot(*(got[:2] - true[:2]))
    assert 0.5 * pos_tol < err <= pos_tol
    assert 0.5 * yaw_tol < abs(_wrap(got[2] - true[2])) <= yaw_tol
    u = 1 - (1 / 12) / STEP_S
    chord = poses[0, :2] + u * (poses[1, :2] - poses[0, :2])
    assert math.hypot(*(chord - true[:2])) > 30 * pos_tol


# ----------------------------------------------------------------------------------------------
# risky_sweep_pose, sweep_boxes

RXY = np.array([[4.0, 0.5], [8.0, 1.5], [12.0, 3.0], [16.0, 5.0], [19.0, 7.5], [22.0, 10.0]])
RYAW = np.array([0.1, 0.3, 0.5, 0.6, 0.7, 0.8])


def test_risky_sweep_pose_of_view_1_starts_from_the_sample_pose():
    # between the sample's own pose (origin, heading 0) and step 1 (4, 0.5, 0.1), 3/4 of the way;
    # the sample faces +y at (10, 20): ego (3, 0.375) -> global (10 - 0.375, 20 + 3)
    out = risky_sweep_pose(RXY, RYAW, 1, np.array([10.0, 20.0, math.pi / 2]), 0.125)
    np.testing.assert_allclose(out, [9.625, 23.0, math.pi / 2 + 0.075], rtol=0, atol=1e-12)


def test_risky_sweep_pose_of_a_later_view_interpolates_its_two_steps():
    # view 2: from step 1 (4, 0.5, 0.1) to step 2 (8, 1.5, 0.3), 3/4 of the way: (7, 1.25, 0.25)
    out = risky_sweep_pose(RXY, RYAW, 2, np.array([1.0, 2.0, 0.0]), 0.125)
    np.testing.assert_allclose(out, [8.0, 3.25, 0.25], rtol=0, atol=1e-12)
    # view 6 with 1/12 s: steps 5 (19, 7.5, 0.7) and 6 (22, 10, 0.8), 5/6 of the way
    out = risky_sweep_pose(RXY, RYAW, 6, np.array([0.0, 0.0, 0.0]), 1 / 12)
    np.testing.assert_allclose(out, [21.5, 10.0 - 2.5 / 6, 0.7 + 0.1 * 5 / 6], rtol=0, atol=1e-12)


@pytest.mark.parametrize("view", range(1, 7))
def test_risky_sweep_pose_without_offset_is_the_risky_view_pose(view):
    pose = np.array([-3.0, 7.0, 2.5])
    want = [*ego_to_global(RXY[view - 1], pose), pose[2] + RYAW[view - 1]]
    np.testing.assert_allclose(risky_sweep_pose(RXY, RYAW, view, pose, 0.0), want, rtol=0, atol=1e-12)


def _box(x, y, yaw, cat="vehicle.car"):
    return AgentBox(np.array([x, y, 1.0]), np.array([2.0, 4.5, 1.6]), yaw, cat)


def test_sweep_boxes_interpolate_agents_seen_at_both_keyframes():
    before = [("a", _box(0.0, 0.0, 0.0, "vehicle.truck")), ("gone", _box(50.0, 50.0, 1.0))]
    only_now = _box(-5.0, 3.0, 1.2, "human.pedestrian.adult")
    now = [("a", _box(4.0, 2.0, 0.4)), ("new", only_now)]
    out = sweep_boxes(before, now, 0.75)
    assert len(out) == 2  # the agent of the earlier keyframe only is not drawn
    a, new = out
    assert a.center.tolist() == [3.0, 1.5, 1.0] and a.yaw == pytest.approx(0.3, abs=1e-15)
    assert a.wlh.tolist() == [2.0, 4.5, 1.6] and a.category == "vehicle.car"  # size and category of now
    assert new is only_now  # annotated only now: as now


def test_sweep_boxes_turn_the_short_way_across_pi():
    out = sweep_boxes([("a", _box(0.0, 0.0, 3.0))], [("a", _box(2.0, 0.0, -3.0))], 0.5)
    assert out[0].center.tolist() == [1.0, 0.0, 1.0]
    assert abs(_wrap(out[0].yaw - math.pi)) < 1e-12  # half of the 0.283 rad turn through pi
    assert sweep_boxes([], [], 0.5) == []


# ----------------------------------------------------------------------------------------------
# a tiny rendered world, with and without sweeps


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    """The same tables rendered with the default sweeps and with ``sweep_s=0``."""
    base = tmp_path_factory.mktemp("camsweeps")
    roots = {}
    for name, sweep in (("sweeps", None), ("none", 0)):
        root = base / name
        write_dataset(root, n_scenes=2, seed=3, version=VERSION, scene_length=(6, 8))
        kwargs = {} if sweep is None else {"sweep_s": sweep}
        render_camera(root, VERSION, height=H, width=W, **kwargs)
        roots[name] = root
    return roots


@pytest.fixture(scope="module")
def nusc(worlds):
    from nuscenes.nuscenes import NuScenes

    return NuScenes(VERSION, str(worlds["sweeps"]), verbose=False)


def test_index_and_scene_arrays_have_the_documented_shapes(worlds):
    index = load_camera_index(worlds["sweeps"], VERSION)
    assert index["version"] == CAMERA_VERSION == 2 and index["sweep_s"] == 1 / 12
    assert load_camera_index(worlds["none"], VERSION)["sweep_s"] == 0
    assert sum(s["n_samples"] for s in index["scenes"]) >= 10
    for sc in index["scenes"]:
        n = sc["n_samples"]
        z = load_camera_scene(worlds["sweeps"], VERSION, sc["name"])
        assert z["sweep_files"].shape == (n,) and z["sweep_files"].dtype.kind == "U"
        assert z["sweep_pose"].shape == (n, 3) and z["sweep_pose"].dtype == np.float64
        assert z["risky_sweep_rgb"].shape == (n, H, W, 3) and z["risky_sweep_rgb"].dtype == np.uint8
        assert z["risky_sweep_pose"].shape == (n, 3) and z["risky_sweep_pose"].dtype == np.float64
        with np.load(worlds["sweeps"] / VERSION / sc["file"]) as raw:
            assert set(raw.files) == set(SCENE_ARRAYS) | set(SWEEP_ARRAYS)
        with np.load(worlds["none"] / VERSION / sc["file"]) as raw:
            assert set(raw.files) == set(SCENE_ARRAYS)  # no sweep arrays without sweeps


def test_npz_sweep_poses_are_the_functions_of_the_keyframes(worlds):
    root = worlds["sweeps"]
    cw = load_camera_world(root, VERSION)
    a = cw.arrays
    assert set(SWEEP_ARRAYS) <= set(a)
    for sc in cw.index["scenes"]:
        rows = np.flatnonzero(a["scene_name"] == sc["name"])
        for k, r in enumerate(rows):
            want = sweep_pose(a["ego_pose"][rows], a["speed_mps"][rows], k, 1 / 12)
            np.testing.assert_array_equal(a["sweep_pose"][r], want)
            rwant = risky_sweep_pose(a["risky_xy"][r], a["risky_yaw"][r], int(a["risky_view_step"][r]),
                                     a["ego_pose"][r], 1 / 12)
            np.testing.assert_array_equal(a["risky_sweep_pose"][r], rwant)


def test_devkit_sees_each_keyframe_preceded_by_its_sweep(worlds, nusc):
    root = worlds["sweeps"]
    speed = {t: c.speed_mps for t, c in load_world(root, VERSION).samples.items()}
    cam_sd = [sd for sd in nusc.sample_data if sd["channel"] == CHANNEL]
    assert len(cam_sd) == 2 * len(nusc.sample)
    checked = 0
    for scene in nusc.scene:
        z = load_camera_scene(root, VERSION, scene["name"])
        tokens, poses, speeds = [], [], []
        tok = scene["first_sample_token"]
        while tok:
            sample = nusc.get("sample", tok)
            lidar_pose = nusc.get("ego_pose", nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["ego_pose_token"])
            tokens.append(tok)
            poses.append([*lidar_pose["translation"][:2], quaternion_yaw(lidar_pose["rotation"])])
            speeds.append(speed[tok])
            tok = sample["next"]
        assert list(z["tokens"]) == tokens
        poses = np.array(poses)
        for k, tok in enumerate(tokens):
            key = nusc.get("sample_data", nusc.get("sample", tok)["data"][CHANNEL])
            assert key["is_key_frame"]
            sweep = nusc.get("sample_data", key["prev"])
            assert not sweep["is_key_frame"] and sweep["channel"] == CHANNEL
            assert sweep["sample_token"] == tok and sweep["ego_pose_token"] == sweep["token"]
            assert sweep["timestamp"] == key["timestamp"] - SWEEP_US
            assert sweep["filename"] == z["sweep_files"][k] == \
                f"sweeps/{CHANNEL}/{scene['name']}__{CHANNEL}__{sweep['timestamp']}.png"
            assert (root / sweep["filename"]).is_file()
            ep = nusc.get("ego_pose", sweep["ego_pose_token"])
            assert ep["timestamp"] == sweep["timestamp"]
            got = np.array([*ep["translation"][:2], quaternion_yaw(ep["rotation"])])
            want = sweep_pose(poses, np.array(speeds), k, 1 / 12)
            np.testing.assert_array_equal(got[:2], want[:2])   # JSON keeps a float exactly
            assert abs(_wrap(got[2] - want[2])) < 1e-12        # the yaw through its quaternion
            np.testing.assert_array_equal(z["sweep_pose"][k], want)
            assert ep["translation"][2] == 0.0
            checked += 1
    assert checked == len(nusc.sample)


def test_camera_chain_is_complete_and_alternates(nusc):
    cam = {sd["token"]: sd for sd in nusc.sample_data if sd["channel"] == CHANNEL}
    seen = set()
    for scene in nusc.scene:
        keys = []
        tok = scene["first_sample_token"]
        while tok:
            sample = nusc.get("sample", tok)
            keys.append(sample["data"][CHANNEL])
            tok = sample["next"]
        first = cam[cam[keys[0]]["prev"]]
        assert first["prev"] == "" and first["timestamp"] < nusc.get("sample", scene["first_sample_token"])["timestamp"]
        chain, tok = [], first["token"]
        while tok:
            chain.append(cam[tok])
            tok = cam[tok]["next"]
        assert [sd["is_key_frame"] for sd in chain] == [False, True] * len(keys)
        assert [sd["token"] for sd in chain[1::2]] == keys
        for a, b in zip(chain, chain[1:]):
            assert b["prev"] == a["token"] and b["timestamp"] > a["timestamp"]
        for sweep, key in zip(chain[::2], chain[1::2]):
            assert key["timestamp"] - sweep["timestamp"] == SWEEP_US and sweep["sample_token"] == key["sample_token"]
        seen.update(sd["token"] for sd in chain)
    assert seen == set(cam)


def test_sweep_images_are_the_frames_of_their_poses(worlds):
    """Each sweep PNG (and risky sweep) equals a fresh render at its pose with the interpolated agents."""
    root = worlds["sweeps"]
    cw = load_camera_world(root, VERSION)
    data = _Dataset(_load_tables(root / VERSION))
    sidecar = load_world(root, VERSION)
    renderer = FrameRenderer(cw.camera)
    a = cw.arrays
    for sc in cw.index["scenes"]:
        geom = SceneGeometry.from_network(sidecar.scenes[sc["token"]].network)
        rows = np.flatnonzero(a["scene_name"] == sc["name"])
        tokens = list(a["tokens"][rows])
        for k, r in enumerate(rows):
            before = data.boxes.get(tokens[k - 1], []) if k else []
            boxes = sweep_boxes(before, data.boxes.get(tokens[k], []), 1 - (1 / 12) / STEP_S)
            frame = renderer.render(geom, a["sweep_pose"][r], boxes)
            assert np.array_equal(decode_png(root / a["sweep_files"][r], (H, W)), frame.rgb)
            view = int(a["risky_view_step"][r])
            view_boxes = [b for _, b in data.boxes.get(tokens[min(k + view, len(rows) - 1)], [])]
            assert np.array_equal(renderer.render(geom, a["risky_sweep_pose"][r], view_boxes).rgb,
                                  a["risky_sweep_rgb"][r])


def test_sweep_image_differs_from_its_keyframe_when_the_ego_moves(worlds):
    root = worlds["sweeps"]
    cw = load_camera_world(root, VERSION)
    a = cw.arrays
    moving = np.flatnonzero(a["speed_mps"] > 1.0)
    assert len(moving) >= 5
    for r in moving:
        # the sweep pose is about v / 12 behind (within 0.3 m on these gentle scenes)
        back = math.hypot(*(a["ego_pose"][r, :2] - a["sweep_pose"][r, :2]))
        assert back == pytest.approx(a["speed_mps"][r] / 12, abs=0.3)
        key = decode_png(root / a["image_files"][r])
        sweep = decode_png(root / a["sweep_files"][r])
        assert not np.array_equal(key, sweep)
    # the risky sweep too, where the agent it drives at fills the view (an off-road drift's end
    # may see only untextured grass and sky, the same from 0.7 m further back)
    toward = moving[a["risky_kind"][moving] == "toward_agent"]
    assert len(toward) >= 3
    for r in toward:
        assert not np.array_equal(a["risky_rgb"][r], a["risky_sweep_rgb"][r])


def test_sweeps_change_neither_the_ground_truth_nor_the_keyframes(worlds):
    from vdrive_eval.io.nuscenes import build_groundtruth

    with_, without = worlds["sweeps"], worlds["none"]
    for frame in ("ego", "lidar_top"):
        assert build_groundtruth(with_, VERSION, frame=frame) == build_groundtruth(without, VERSION, frame=frame)
    index = load_camera_index(with_, VERSION)
    n_png = 0
    for sc in index["scenes"]:
        z1 = load_camera_scene(with_, VERSION, sc["name"])
        z0 = load_camera_scene(without, VERSION, sc["name"])
        for key in SCENE_ARRAYS:
            assert np.array_equal(z1[key], z0[key], equal_nan=z1[key].dtype.kind == "f"), key
        for name in z1["image_files"]:
            assert (with_ / name).read_bytes() == (without / name).read_bytes()
            n_png += 1
    assert n_png == sum(s["n_samples"] for s in index["scenes"])
    assert not (without / "sweeps").exists()


def test_rerendering_replaces_the_camera_records(tmp_path):
    write_dataset(tmp_path, n_scenes=1, seed=5, version=VERSION, scene_length=(6, 6))
    folder = tmp_path / VERSION

    def counts():
        return (len(json.loads((folder / "sample_data.json").read_text())),
                len(json.loads((folder / "ego_pose.json").read_text())))

    sd0, ep0 = counts()
    n = render_camera(tmp_path, VERSION, height=H, width=W).n_samples
    assert counts() == (sd0 + 2 * n, ep0 + n)  # a keyframe and a sweep each; the sweeps' own poses
    tables = {name: (folder / f"{name}.json").read_bytes() for name in ("sample_data", "ego_pose")}
    render_camera(tmp_path, VERSION, height=H, width=W)
    assert counts() == (sd0 + 2 * n, ep0 + n)
    assert tables == {name: (folder / f"{name}.json").read_bytes() for name in tables}  # the same records
    render_camera(tmp_path, VERSION, height=H, width=W, sweep_s=0)
    assert counts() == (sd0 + n, ep0)  # the sweeps and their poses go
    render_camera(tmp_path, VERSION, height=H, width=W)
    assert tables == {name: (folder / f"{name}.json").read_bytes() for name in tables}


# ----------------------------------------------------------------------------------------------
# errors


def _index_copy(worlds, tmp_path, edit):
    doc = json.loads((worlds["sweeps"] / VERSION / INDEX_NAME).read_text())
    edit(doc)
    (tmp_path / VERSION).mkdir(exist_ok=True)
    path = tmp_path / VERSION / INDEX_NAME
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("bad", [-1, "x", 0.5, 0.7, True, None])
def test_index_with_a_bad_sweep_s_is_refused(worlds, tmp_path, bad):
    path = _index_copy(worlds, tmp_path, lambda d: d.__setitem__("sweep_s", bad))
    with pytest.raises(InputError) as exc:
        load_camera_index(tmp_path, VERSION)
    assert str(path) in str(exc.value) and "field 'sweep_s'" in str(exc.value)


def test_index_sweep_s_is_checked_against_its_own_step_s(worlds, tmp_path):
    _index_copy(worlds, tmp_path, lambda d: d.update(step_s=1.0, sweep_s=0.7))
    assert load_camera_index(tmp_path, VERSION)["sweep_s"] == 0.7
    # a bad step_s is refused as such (not a TypeError from comparing sweep_s with it)
    _index_copy(worlds, tmp_path, lambda d: d.update(step_s="x", sweep_s=0))
    with pytest.raises(InputError, match="field 'step_s'"):
        load_camera_index(tmp_path, VERSION)


def test_version_1_index_reads_as_without_sweeps(worlds, tmp_path):
    def v1(doc):
        doc["version"] = 1
        del doc["sweep_s"]

    _index_copy(worlds, tmp_path, v1)
    assert load_camera_index(tmp_path, VERSION)["sweep_s"] == 0.0
    _index_copy(worlds, tmp_path, lambda d: d.__setitem__("version", 3))
    with pytest.raises(InputError, match="unsupported version 3, expected one of 1, 2"):
        load_camera_index(tmp_path, VERSION)


def _copy_world(root, tmp_path):
    shutil.copytree(root / VERSION / SCENE_FOLDER, tmp_path / VERSION / SCENE_FOLDER)
    shutil.copy(root / VERSION / INDEX_NAME, tmp_path / VERSION / INDEX_NAME)


def test_npz_without_sweep_arrays_is_refused_when_the_index_has_sweeps(worlds, tmp_path):
    _copy_world(worlds["sweeps"], tmp_path)
    index = load_camera_index(tmp_path, VERSION)
    sc = index["scenes"][0]
    path = tmp_path / VERSION / sc["file"]
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "sweep_files"}
    np.savez_compressed(path, **arrays)
    with pytest.raises(InputError) as exc:
        load_camera_scene(tmp_path, VERSION, sc["name"])
    assert str(path) in str(exc.value) and "'sweep_files'" in str(exc.value)
    # the same file is a whole scene of a world without sweeps
    (tmp_path / VERSION / INDEX_NAME).write_text(json.dumps(index | {"sweep_s": 0}))
    assert "sweep_pose" not in load_camera_scene(tmp_path, VERSION, sc["name"])


def test_npz_with_a_bad_sweep_array_is_refused(worlds, tmp_path):
    _copy_world(worlds["sweeps"], tmp_path)
    sc = load_camera_index(tmp_path, VERSION)["scenes"][0]
    path = tmp_path / VERSION / sc["file"]
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["sweep_pose"][0, 1] = np.nan
    arrays["risky_sweep_rgb"] = arrays["risky_sweep_rgb"][:, :, :-1]
    np.savez_compressed(path, **arrays)
    with pytest.raises(InputError, match="field 'risky_sweep_rgb': has shape"):
        load_camera_scene(tmp_path, VERSION, sc["name"])
    arrays["risky_sweep_rgb"] = np.zeros((len(arrays["tokens"]), H, W, 3), np.uint8)
    np.savez_compressed(path, **arrays)
    with pytest.raises(InputError, match="field 'sweep_pose': holds NaN"):
        load_camera_scene(tmp_path, VERSION, sc["name"])


@pytest.mark.parametrize("bad", [0.5, -0.01, float("nan"), True, "1/12"])
def test_render_camera_refuses_a_bad_sweep_s_before_reading_anything(tmp_path, bad):
    with pytest.raises(InputError, match=r"field 'sweep_s': sweep_s must be a number in \[0, 0.5\)"):
        render_camera(tmp_path, "no-such-version", sweep_s=bad)


@pytest.mark.parametrize("value", ["0.6", "0.5", "-0.1"])
def test_cli_refuses_a_sweep_outside_its_range(tmp_path, value):
    result = CliRunner().invoke(main, ["synth", "--out", str(tmp_path / "out"), "--scenes", "1", "--camera",
                                       "--camera-sweep-s", value])
    assert result.exit_code == 2, result.output
    assert "--camera-sweep-s" in result.output and value in result.output
    assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
    assert not (tmp_path / "out").exists()  # refused before anything is written
