"""The nuScenes table writer and the vdrive_world.json sidecar."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from vdrive_eval.errors import InputError
from vdrive_eval.synth.dataset import write_dataset
from vdrive_eval.synth.roads import RoadNetwork
from vdrive_eval.synth.sidecar import load_world
from vdrive_eval.synth.tables import CATEGORIES, TABLE_NAMES

VERSION = "v1.0-mini"
HEX32 = re.compile(r"^[0-9a-f]{32}$")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("tables")
    info = write_dataset(root, 3, seed=4, version=VERSION, val_fraction=0.34, scene_length=(12, 15))
    tables = {n: json.loads((root / VERSION / f"{n}.json").read_text()) for n in TABLE_NAMES}
    return root, info, tables


def test_all_tables_with_the_v1_schema(dataset):
    root, info, t = dataset
    assert sorted(p.stem for p in (root / VERSION).glob("*.json")) == sorted([*TABLE_NAMES, "vdrive_world"])
    assert [c["name"] for c in t["category"]] == list(CATEGORIES) and len(CATEGORIES) == 23
    assert len(t["attribute"]) == 8 and [v["token"] for v in t["visibility"]] == ["1", "2", "3", "4"]
    assert [s["channel"] for s in t["sensor"]] == ["LIDAR_TOP"]
    for cs in t["calibrated_sensor"]:
        assert cs["translation"] == [0.985793, 0.0, 1.84019]
        assert cs["rotation"] == pytest.approx([np.sqrt(0.5), 0.0, 0.0, -np.sqrt(0.5)])
    assert len(t["scene"]) == info.n_scenes == 3 and len(t["sample"]) == info.n_samples
    assert len(t["sample_annotation"]) == info.n_annotations and len(t["instance"]) == info.n_instances
    keys = {"scene": {"token", "log_token", "nbr_samples", "first_sample_token", "last_sample_token", "name",
                      "description"},
            "sample": {"token", "timestamp", "prev", "next", "scene_token"},
            "sample_data": {"token", "sample_token", "ego_pose_token", "calibrated_sensor_token", "timestamp",
                            "fileformat", "is_key_frame", "height", "width", "filename", "prev", "next"},
            "ego_pose": {"token", "timestamp", "rotation", "translation"},
            "sample_annotation": {"token", "sample_token", "instance_token", "visibility_token", "attribute_tokens",
                                  "translation", "size", "rotation", "prev", "next", "num_lidar_pts",
                                  "num_radar_pts"},
            "instance": {"token", "category_token", "nbr_annotations", "first_annotation_token",
                         "last_annotation_token"},
            "log": {"token", "logfile", "vehicle", "date_captured", "location"},
            "map": {"token", "log_tokens", "category", "filename"}}
    for name, wanted in keys.items():
        assert all(set(r) == wanted for r in t[name]), name
    for m in t["map"]:
        assert (root / m["filename"]).read_bytes().startswith(b"\x89PNG")
    logs_in_maps = {lt for m in t["map"] for lt in m["log_tokens"]}
    assert logs_in_maps == {lg["token"] for lg in t["log"]}


def test_tokens_are_unique_32_hex(dataset):
    _root, _info, t = dataset
    seen = set()
    for name in TABLE_NAMES:
        if name in ("visibility", "ego_pose"):  # visibility tokens are "1".."4"; ego_pose = sample_data tokens
            continue
        for r in t[name]:
            assert HEX32.match(r["token"]), (name, r["token"])
            assert r["token"] not in seen
            seen.add(r["token"])
    assert {e["token"] for e in t["ego_pose"]} == {sd["token"] for sd in t["sample_data"]}


def test_links_prev_next_first_last_are_consistent(dataset):
    _root, _info, t = dataset
    sample = {s["token"]: s for s in t["sample"]}
    for sc in t["scene"]:
        chain, tok = [], sc["first_sample_token"]
        while tok:
            chain.append(tok)
            assert sample[tok]["scene_token"] == sc["token"]
            tok = sample[tok]["next"]
        assert len(chain) == sc["nbr_samples"] and chain[-1] == sc["last_sample_token"]
        stamps = [sample[c]["timestamp"] for c in chain]
        assert np.all(np.diff(stamps) == 500_000)
    ann = {a["token"]: a for a in t["sample_annotation"]}
    for inst in t["instance"]:
        chain, tok = [], inst["first_annotation_token"]
        while tok:
            assert ann[tok]["instance_token"] == inst["token"]
            chain.append(tok)
            nxt = ann[tok]["next"]
            if nxt:
                assert ann[nxt]["prev"] == tok
            tok = nxt
        assert len(chain) == inst["nbr_annotations"] and chain[-1] == inst["last_annotation_token"]
    for a in t["sample_annotation"]:
        assert np.linalg.norm(a["rotation"]) == pytest.approx(1.0)
        w, l, h = a["size"]
        assert min(w, l, h) > 0


def test_vehicle_boxes_are_longer_than_wide_and_at_ground_height(dataset):
    _root, _info, t = dataset
    cat = {c["token"]: c["name"] for c in t["category"]}
    inst_cat = {i["token"]: cat[i["category_token"]] for i in t["instance"]}
    cars = [a for a in t["sample_annotation"] if inst_cat[a["instance_token"]] == "vehicle.car"]
    assert cars and all(a["size"][1] > a["size"][0] for a in cars)
    assert all(a["translation"][2] == pytest.approx(a["size"][2] / 2) for a in cars)


def test_sidecar_matches_the_tables(dataset):
    root, _info, t = dataset
    world = load_world(root, VERSION)
    assert set(world.scenes) == {s["token"] for s in t["scene"]}
    assert set(world.samples) == {s["token"] for s in t["sample"]}
    assert set(world.instances) == {i["token"] for i in t["instance"]}
    n_val = sum(1 for info in world.scenes.values() if info.split == "val")
    assert 0 < world.val_fraction < 1 and n_val == int(len(world.scenes) * world.val_fraction + 0.5)
    scene_of = {s["token"]: s["scene_token"] for s in t["sample"]}
    for tok, ctrl in world.samples.items():
        assert ctrl.scene_token == scene_of[tok]
        assert -1 <= ctrl.u[0] <= 1 and 0 <= ctrl.u[1] <= 1 and 0 <= ctrl.u[2] <= 1 and ctrl.speed_mps >= 0
    names = {s["token"]: s["name"] for s in t["scene"]}
    for tok, info in world.scenes.items():
        assert info.name == names[tok]
        lanes = info.network.lanes()
        assert lanes and all(ln.left_border.shape == ln.centerline.shape == ln.right_border.shape for ln in lanes)
        # the borders are half a lane width either side of the centreline
        ln = lanes[0]
        np.testing.assert_allclose(np.hypot(*(ln.left_border - ln.right_border).T), ln.width_m, atol=0.01)
        assert info.network.drivable_polygons()
    # ego speed in the sidecar agrees with the ego_pose displacement per keyframe (within the drive's change)
    pose = {p["token"]: p for p in t["ego_pose"]}
    sd_of = {sd["sample_token"]: sd["ego_pose_token"] for sd in t["sample_data"]}
    first = t["scene"][0]["first_sample_token"]
    s0 = next(s for s in t["sample"] if s["token"] == first)
    p0, p1 = pose[sd_of[s0["token"]]], pose[sd_of[s0["next"]]]
    disp = np.hypot(*(np.array(p1["translation"][:2]) - p0["translation"][:2])) / 0.5
    v0, v1 = world.samples[s0["token"]].speed_mps, world.samples[s0["next"]].speed_mps
    assert min(v0, v1) - 0.2 <= disp <= max(v0, v1) + 0.2


def test_road_network_json_round_trip(dataset):
    root, _info, _t = dataset
    world = load_world(root, VERSION)
    net = next(iter(world.scenes.values())).network
    again = RoadNetwork.from_json(json.loads(json.dumps(net.to_json())))
    for a, b in zip(net.lanes(), again.lanes()):
        np.testing.assert_array_equal(a.centerline, b.centerline)
        assert (a.id, a.left_border_type, a.right_border_type) == (b.id, b.left_border_type, b.right_border_type)


def test_same_seed_writes_identical_files(tmp_path):
    for d in ("a", "b"):
        write_dataset(tmp_path / d, 1, seed=9, scene_length=(6, 8))
    for name in [*TABLE_NAMES, "vdrive_world"]:
        a = (tmp_path / "a" / VERSION / f"{name}.json").read_bytes()
        assert a == (tmp_path / "b" / VERSION / f"{name}.json").read_bytes(), name


def test_bad_requests_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="bad version name"):
        write_dataset(tmp_path, 1, version="../x")
    with pytest.raises(InputError, match="sidecar|file not found"):
        load_world(tmp_path, VERSION)
    (tmp_path / VERSION).mkdir()
    (tmp_path / VERSION / "vdrive_world.json").write_text('{"format": "other"}')
    with pytest.raises(InputError, match="vdrive_world.json: field 'format'"):
        load_world(tmp_path, VERSION)


def test_devkit_loads_and_walks_the_tables(dataset):
    nuscenes = pytest.importorskip("nuscenes.nuscenes", reason="nuscenes-devkit is not installed")
    root, info, _t = dataset
    nusc = nuscenes.NuScenes(version=VERSION, dataroot=str(root), verbose=False)
    walked = 0
    for scene in nusc.scene:
        tok = scene["first_sample_token"]
        while tok:
            sample = nusc.get("sample", tok)
            path, boxes, _ = nusc.get_sample_data(sample["data"]["LIDAR_TOP"])
            assert path.endswith(".pcd.bin") and len(boxes) == len(sample["anns"])
            walked += 1
            tok = sample["next"]
    assert walked == info.n_samples


@pytest.mark.parametrize("field", ["seed", "val_fraction"])
def test_a_sidecar_without_a_header_field_is_an_input_error(dataset, tmp_path, field):
    import json
    import shutil

    from vdrive_eval.errors import InputError

    root, _info, _t = dataset
    copy = tmp_path / "copy"
    shutil.copytree(root / VERSION, copy / VERSION)
    path = copy / VERSION / "vdrive_world.json"
    doc = json.loads(path.read_text())
    del doc[field]
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=rf"vdrive_world.json: malformed sidecar \(KeyError: '{field}'\)"):
        load_world(copy, VERSION)
