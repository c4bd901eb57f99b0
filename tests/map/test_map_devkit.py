"""The map reader (no devkit) against nuscenes-devkit's ``NuScenesMap`` on map-expansion files.

Per keyframe ego pose of the reference dataroot (and of a synthetic dataset with maps), the layers
``gt build`` stores are compared with what the devkit extracts for the same patch: the drivable
area (symmetric difference), the dividers (Hausdorff distance), the road boundary (rebuilt here from
the devkit's own road_segment / lane polygons) and OmniDrive's drivable raster (the devkit's
``get_map_mask`` vs our rendering of the stored polygons, pixel for pixel). Our unions are on a
1e-6 m grid and without slivers narrower than 1 cm (``union_polygons``), hence the tolerances.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.conftest import data_path
from vdrive_eval.io.groundtruth import groundtruth_from_dict
from vdrive_eval.io.nuscenes import build_groundtruth
from vdrive_eval.io.nuscenes_map import MAP_HALF_M, SLIVER_WIDTH_M, NuScenesMap, _polygons_of, float32_pose, map_path

nusc_map = pytest.importorskip("nuscenes.map_expansion.map_api", reason="nuscenes-devkit is not installed")
nuscenes = pytest.importorskip("nuscenes.nuscenes", reason="nuscenes-devkit is not installed")
shapely = pytest.importorskip("shapely")
from shapely import ops  # noqa: E402
from shapely.geometry import LineString, MultiLineString, MultiPolygon, Polygon  # noqa: E402

ROOT = data_path("map-reference", "dataroot")
ROOTS: dict[int, object] = {}  # ground truth -> the dataroot its maps come from
VERSION = "v1.0-trainval"


@pytest.fixture(scope="module", params=["reference", "synthetic"])
def setup(request, tmp_path_factory):
    root, version, split = ROOT, VERSION, "val"
    if request.param == "synthetic":  # synth's own map files: straight, turns, a stop, a curve, a lane change
        from vdrive_eval.synth.dataset import write_dataset  # noqa: PLC0415

        root, version, split = tmp_path_factory.mktemp("synth-maps"), "v1.0-mini", "all"
        write_dataset(root, 6, seed=7, version=version, val_fraction=0.0, scene_length=(12, 14))
    nusc = nuscenes.NuScenes(version=version, dataroot=str(root), verbose=False)
    gt = groundtruth_from_dict(build_groundtruth(root, version, split, frame="ego"), "ref")
    ROOTS[id(gt)] = root
    poses = {}
    for s in nusc.sample:
        sd = nusc.get("sample_data", s["data"]["LIDAR_TOP"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        w, x, y, z = pose["rotation"]
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        poses[s["token"]] = (pose["translation"][0], pose["translation"][1], yaw)
    return nusc, gt, poses


def _devkit(location, root=ROOT):
    m = nusc_map.NuScenesMap(dataroot=str(root), map_name=location)
    return m, nusc_map.NuScenesMapExplorer(m)


def _ours_polygon(sample_map):
    polys = [Polygon(r[0], list(r[1:])) for r in sample_map.drivable_area]
    return MultiPolygon(polys) if polys else Polygon()


def test_drivable_area_and_dividers_equal_the_devkit(setup):
    nusc, gt, poses = setup
    side = 2 * MAP_HALF_M
    checked = 0
    for i in range(0, len(gt), 7):
        x, y, yaw = poses[gt.tokens[i]]
        m = gt.maps[i]
        _, explorer = _devkit(m.location, ROOTS[id(gt)])
        patch = (x, y, side, side)
        dk = ops.unary_union(explorer._get_layer_polygon(patch, math.degrees(yaw), "drivable_area"))
        ours = _ours_polygon(m)
        # ours is the devkit's union without its slivers (union_polygons: seams filled, strips
        # dropped): every piece of the difference is a strip narrower than SLIVER_WIDTH_M
        diff = ours.symmetric_difference(dk)
        assert diff.area < 1e-3, gt.tokens[i]
        for piece in _polygons_of(diff):
            assert 2 * piece.area / piece.length < SLIVER_WIDTH_M, (gt.tokens[i], piece.wkt[:80])
        for layer in ("lane_divider", "road_divider"):
            dk_lines = explorer._get_layer_line(patch, math.degrees(yaw), layer)
            mine = getattr(m, layer)
            dk_geom = ops.unary_union(dk_lines) if dk_lines else LineString()
            my_geom = MultiLineString([ln for ln in mine]) if mine else LineString()
            assert dk_geom.is_empty == my_geom.is_empty, (gt.tokens[i], layer)
            if not dk_geom.is_empty:
                assert dk_geom.hausdorff_distance(my_geom) < 1e-6, (gt.tokens[i], layer)
        checked += 1
    assert checked >= 10


def test_road_boundary_from_the_devkits_polygons(setup):
    """The boundary rebuilt from the devkit's road_segment and lane polygons (BEV-Planner's steps)."""
    from shapely.geometry import box  # noqa: PLC0415

    nusc, gt, poses = setup
    for i in range(0, len(gt), 9):
        x, y, yaw = poses[gt.tokens[i]]
        m = gt.maps[i]
        _, explorer = _devkit(m.location, ROOTS[id(gt)])
        px, py, deg = float32_pose(x, y, yaw)  # BEV-Planner centres the patch on its float32 ego pose
        assert abs(px - x) < 1e-3 and abs(deg - math.degrees(yaw)) < 1e-4
        patch = (px, py, 50.0, 102.4)
        roads = explorer._get_layer_polygon(patch, deg, "road_segment")
        lanes = explorer._get_layer_polygon(patch, deg, "lane")
        union = ops.unary_union([ops.unary_union(roads), ops.unary_union(lanes)])
        contour = union.boundary.intersection(box(-51.0, -24.8, 51.0, 24.8))
        mine = MultiLineString([ln for ln in m.road_boundary]) if m.road_boundary else LineString()
        assert contour.is_empty == mine.is_empty
        if not contour.is_empty:
            # the union is computed on a 1e-6 m grid (snap-rounding moves vertices by a few 1e-6 m)
            assert contour.hausdorff_distance(mine) < 1e-5, gt.tokens[i]
            # and each segment's length by at most twice a vertex's move
            segments = sum(len(ln) - 1 for ln in m.road_boundary)
            assert abs(contour.length - mine.length) < 1.5e-6 * segments, gt.tokens[i]


def test_omnidrive_drivable_raster_equals_get_map_mask(setup):
    pytest.importorskip("cv2")
    from vdrive_eval.openloop.metrics.fine_raster import SIZE, drivable_mask  # noqa: PLC0415

    nusc, gt, poses = setup
    canvas = np.zeros((SIZE, SIZE), dtype=np.uint8)
    for i in range(0, len(gt), 11):
        x, y, yaw = poses[gt.tokens[i]]
        m = gt.maps[i]
        dk_map, _ = _devkit(m.location, ROOTS[id(gt)])
        want = dk_map.get_map_mask((x, y, 100, 100), math.degrees(yaw), ["drivable_area"], canvas_size=(SIZE, SIZE))[0]
        got = drivable_mask(m.drivable_area if m.drivable_parts is None else m.drivable_parts, canvas)
        assert want.sum() > 0
        assert int((want != got).sum()) == 0, gt.tokens[i]


def test_reader_rejects_bad_files(tmp_path):
    from vdrive_eval.errors import InputError  # noqa: PLC0415

    bad = tmp_path / "old.json"
    bad.write_text('{"version": "1.2", "node": [], "line": [], "polygon": []}')
    with pytest.raises(InputError, match="older than 1.3"):
        NuScenesMap(bad)
    import json  # noqa: PLC0415

    raw = json.loads(map_path(ROOT, "boston-seaport").read_text())
    raw["polygon"][0]["exterior_node_tokens"][0] = "nope"
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps(raw))
    with pytest.raises(InputError, match="which is not in 'node'"):
        NuScenesMap(broken).layer_geometries("drivable_area")


def test_a_patch_without_map_vectors_gets_bev_planners_substitute_boundary():
    from vdrive_eval.io.nuscenes_map import FALLBACK_POSE, load_map, sample_map  # noqa: PLC0415

    nmap = load_map(ROOT, "boston-seaport")
    far = (5000.0, 5000.0, 0.3)  # nothing of the map within 100 m
    m = sample_map(nmap, "boston-seaport", *far, fallback=nmap)
    assert m["road_boundary_substituted"] is True and m["drivable_area"] == []
    assert m["road_boundary"] == [ln.tolist() for ln in nmap.road_boundary(*FALLBACK_POSE)]
    bare = sample_map(nmap, "boston-seaport", *far)
    assert bare["road_boundary"] == [] and "road_boundary_substituted" not in bare
    # on the road nothing is substituted
    x, y = 650.0, 690.0
    on = sample_map(nmap, "boston-seaport", x, y, 0.0, fallback=nmap)
    assert "road_boundary_substituted" not in on
