"""render_camera on a small synthetic dataset: devkit loading, geometry agreement, risky counterfactuals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vdrive_eval.errors import InputError
from vdrive_eval.model.rewards import rule_reward
from vdrive_eval.synth.camera import (
    CHANNEL,
    COMMANDS,
    _bicycle,
    decode_png,
    encode_png,
    find_camera_version,
    load_camera_index,
    load_camera_scene,
    load_camera_world,
    render_camera,
    simulate_controls,
)
from vdrive_eval.synth.dataset import write_dataset
from vdrive_eval.synth.render import FrameRenderer, SceneGeometry, ego_to_global, global_to_ego
from vdrive_eval.synth.sidecar import load_world

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("camworld")
    write_dataset(root, n_scenes=3, seed=3, version=VERSION, scene_length=(20, 22))
    info = render_camera(root, VERSION)
    return root, info


def test_counts_and_index(world):
    root, info = world
    index = load_camera_index(root, VERSION)
    assert info.n_scenes == 3 == len(index["scenes"])
    assert info.n_samples == sum(s["n_samples"] for s in index["scenes"])
    assert sum(info.risky_kinds.values()) == info.n_samples
    assert index["width"] == 192 and index["height"] == 96 and index["seg_channels"] == ["drivable", "lane_border"]
    z = load_camera_scene(root, VERSION, index["scenes"][0]["name"])
    n = index["scenes"][0]["n_samples"]
    assert z["seg"].shape == (n, 2, 96, 192) and z["seg"].dtype == bool
    assert z["risky_rgb"].shape == (n, 96, 192, 3) and z["risky_rgb"].dtype == np.uint8
    assert z["future_u"].shape == (n, 7, 3) and z["agents_xy"].shape[:2] == (n, 7)
    assert set(np.unique(z["risky_kind"])) <= {"offroad_drift", "toward_agent", "late_brake"}
    assert np.array_equal(z["command_onehot"].argmax(1), z["command"])


def test_devkit_loads_camera_records_and_projects_boxes_onto_object_pixels(world):
    root, _ = world
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.geometry_utils import view_points

    nusc = NuScenes(VERSION, str(root), verbose=False)
    cam_sd = [sd for sd in nusc.sample_data if sd["channel"] == CHANNEL]
    # one keyframe and one camera sweep (1/12 s before it, the default) per sample
    assert sum(sd["is_key_frame"] for sd in cam_sd) == len(nusc.sample) == len(cam_sd) // 2
    assert len(cam_sd) == 2 * len(nusc.sample)
    hits = total = 0
    for sample in nusc.sample[::3]:
        sd_token = sample["data"][CHANNEL]
        path, boxes, intrinsic = nusc.get_sample_data(sd_token)
        assert path.endswith(".png") and (root / nusc.get("sample_data", sd_token)["filename"]).exists()
        scene = nusc.get("scene", sample["scene_token"])
        z = load_camera_scene(root, VERSION, scene["name"])
        k = list(z["tokens"]).index(sample["token"])
        for box in boxes:  # the devkit's own transform chain: global -> ego -> camera
            if box.center[2] <= 2.0:
                continue
            u, v = view_points(box.center[:, None], np.asarray(intrinsic), normalize=True)[:2, 0]
            if 0 <= u < 192 and 0 <= v < 96:
                total += 1
                hits += bool(z["objects"][k, int(v), int(u)])
    assert total > 5 and hits == total


def test_rerender_is_idempotent(world, tmp_path):
    root, _ = world
    before = json.loads((root / VERSION / "sample_data.json").read_text())
    render_camera(root, VERSION)
    after = json.loads((root / VERSION / "sample_data.json").read_text())
    assert len(after) == len(before)
    sensors = json.loads((root / VERSION / "sensor.json").read_text())
    assert [s["channel"] for s in sensors].count(CHANNEL) == 1


def test_masks_agree_with_world_geometry(world):
    """Known road points: lane-centre points ahead land on drivable pixels, far-off points do not."""
    root, _ = world
    sidecar = load_world(root, VERSION)
    cw = load_camera_world(root, VERSION)
    cam = cw.camera
    agree, on_road = [], []
    for sc in cw.index["scenes"]:
        network = sidecar.scenes[sc["token"]].network
        geom = SceneGeometry.from_network(network)
        rows = np.flatnonzero(cw.arrays["scene_name"] == sc["name"])
        for r in rows[::2]:
            pose = cw.arrays["ego_pose"][r]
            seg = cw.arrays["seg"][r, 0]
            for lane in network.lanes():
                ego = global_to_ego(lane.centerline, pose)
                uv = cam.project_ego_ground(ego)
                ok = cam.in_image(uv) & (ego[:, 0] > 6) & (ego[:, 0] < 25)
                for u, v in uv[ok][::5]:
                    c, rr = int(np.floor(u)), int(np.floor(v))
                    # the pixel is judged at its centre: recompute that point's drivability directly
                    centre = cam.backproject_ground(np.array([c + 0.5, rr + 0.5]))
                    expected = bool(geom.is_drivable(ego_to_global(centre, pose)))
                    agree.append(seg[rr, c] == expected)
                    on_road.append(bool(seg[rr, c]))
            for p in (np.array([15.0, 40.0]), np.array([15.0, -40.0])):  # ego frame, far to the side
                uv = cam.project_ego_ground(p)
                if cam.in_image(uv) and not geom.is_drivable(ego_to_global(p, pose)):
                    assert not seg[int(uv[1]), int(uv[0])]
    assert len(agree) > 50 and all(agree)
    assert np.mean(on_road) > 0.95  # lane centres are inside the road


def test_png_matches_a_fresh_render(world):
    root, _ = world
    sidecar = load_world(root, VERSION)
    cw = load_camera_world(root, VERSION, images=True)
    r = len(cw) // 2
    scene_token = [s["token"] for s in cw.index["scenes"] if s["name"] == cw.arrays["scene_name"][r]][0]
    geom = SceneGeometry.from_network(sidecar.scenes[scene_token].network)
    frame = FrameRenderer(cw.camera).render(geom, cw.arrays["ego_pose"][r])  # no agents
    no_agent = ~cw.arrays["objects"][r]
    assert np.array_equal(frame.seg, cw.arrays["seg"][r])
    assert np.array_equal(frame.rgb[no_agent], cw.images[r][no_agent])


def test_recorded_controls_replay_to_the_trajectories(world):
    root, _ = world
    cw = load_camera_world(root, VERSION)
    params = _bicycle(load_world(root, VERSION).ego_model)
    a = cw.arrays
    errs = []
    for r in range(len(cw)):
        xy, yaw, _ = simulate_controls(a["speed_mps"][r], a["risky_u"][r], params)
        np.testing.assert_allclose(xy, a["risky_xy"][r], atol=1e-9)
        np.testing.assert_allclose(yaw, a["risky_yaw"][r], atol=1e-9)
        if a["future_valid"][r].all():
            gt, _, _ = simulate_controls(a["speed_mps"][r], a["future_u"][r][:6], params)
            errs.append(np.abs(gt - a["future_xy"][r]).max())
    # replaying the recorded u_mean reproduces the ground-truth future (the world's own dynamics)
    assert np.median(errs) < 0.2


def test_risky_trajectories_are_risky(world):
    root, _ = world
    cw = load_camera_world(root, VERSION)
    a, cam = cw.arrays, cw.camera
    drift = np.flatnonzero(a["risky_kind"] == "offroad_drift")
    off = [rule_reward(a["seg"][r, 0], cam.project_ego_ground(a["risky_xy"][r])).p_off > 0 for r in drift]
    assert len(drift) > 0 and np.mean(off) > 0.5
    brake = np.flatnonzero(a["risky_kind"] == "late_brake")
    for r in brake:
        assert (a["risky_u"][r, 4:, 2] == 1.0).all() and (a["risky_u"][r, :4, 2] == 0.0).all()
    assert (a["risky_view_step"] >= 1).all() and (a["risky_view_step"] <= 6).all()


def test_png_codec_round_trip(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 256, size=(5, 7, 3), dtype=np.uint8)
    path = tmp_path / "x.png"
    path.write_bytes(encode_png(rgb))
    assert np.array_equal(decode_png(path), rgb)


def test_futures_and_commands_match_the_open_loop_ground_truth(world):
    """Cross-check against the independent table reader of the open-loop core."""
    from vdrive_eval.io.nuscenes import build_groundtruth

    root, _ = world
    cw = load_camera_world(root, VERSION)
    gt = {s["token"]: s for s in build_groundtruth(root, VERSION, frame="ego")["samples"]}
    a = cw.arrays
    for r in range(len(cw)):
        g = gt[a["tokens"][r]]
        fut = np.asarray(g["ego_future"], float)
        valid = np.asarray(g["ego_future_valid"], bool)
        assert np.array_equal(valid, a["future_valid"][r])
        np.testing.assert_allclose(a["future_xy"][r][valid], fut[valid, :2], atol=1e-6)
        assert COMMANDS[a["command"][r]] == g["command"]


def test_missing_dataset_and_index_raise_input_error(tmp_path):
    with pytest.raises(InputError, match="no such dataset folder"):
        render_camera(tmp_path, "nope")
    with pytest.raises(InputError, match="synth --camera"):
        load_camera_index(tmp_path, "nope")


def test_find_camera_version_names_the_folder_or_says_why_not(world, tmp_path):
    root, _ = world
    assert find_camera_version(root) == VERSION
    missing = tmp_path / "absent"
    with pytest.raises(InputError, match="dataset folder not found") as e:
        find_camera_version(missing)
    assert str(missing) in str(e.value)
    with pytest.raises(InputError, match=r"no camera world here \(no \*/vdrive_camera.json\)"):
        find_camera_version(tmp_path)
    for v in ("v1.0-a", "v1.0-b"):
        (tmp_path / v).mkdir()
        (tmp_path / v / "vdrive_camera.json").write_text("{}")
    with pytest.raises(InputError, match=r"several camera worlds \(v1.0-a, v1.0-b\); choose one"):
        find_camera_version(tmp_path, several="choose one with --version")
