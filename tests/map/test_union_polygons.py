"""The unions the stored map is made of (drivable area, road-boundary polygons): seams and last bits.

Golden cases: a road cut in two whose halves leave a 1 mm seam (filled: no hole, no boundary
across the road) or a 2 cm gap (kept), halves that touch exactly (one polygon, no hole). Then the
property that made the embedded ground truth depend on the CPU: a pose one ulp away (numpy's
vectorised sin/cos differ by an ulp between AVX-512 and AVX2) gives the same stored map, to the
last character, for every keyframe of the default dataset.
"""

from __future__ import annotations

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")
from shapely.geometry import box  # noqa: E402

from vdrive_eval.io.nuscenes_map import SLIVER_WIDTH_M, load_map, sample_map, union_polygons  # noqa: E402


def _road(gap_m: float) -> list:
    """A 10 m x 10 m block of road: two side strips and a middle strip cut across at y = 5 with a gap."""
    return [box(0, 0, 4, 10), box(6, 0, 10, 10), box(4, 0, 6, 5), box(4, 5 + gap_m, 6, 10)]


def test_halves_that_touch_give_one_polygon_without_holes():
    (p,) = union_polygons(_road(0.0))
    assert len(p.interiors) == 0 and p.area == pytest.approx(100.0, abs=1e-9)


def test_a_1_mm_seam_is_filled():
    (p,) = union_polygons(_road(0.001))
    assert len(p.interiors) == 0 and p.area == pytest.approx(100.0, abs=1e-9)
    # without the cleanup the union has the seam as a hole of 2 m x 1 mm, two extra boundary lines
    raw = shapely.union_all(_road(0.001))
    assert len(raw.interiors) == 1 and raw.interiors[0].length == pytest.approx(4.002, abs=1e-9)


def test_a_2_cm_gap_is_a_hole_and_stays():
    (p,) = union_polygons(_road(0.02))
    assert len(p.interiors) == 1
    assert p.area == pytest.approx(100.0 - 2 * 0.02, abs=1e-9)
    assert 0.02 > SLIVER_WIDTH_M  # the case is on the kept side of the threshold


def test_a_strip_thinner_than_the_threshold_is_dropped_and_a_wider_one_kept():
    assert union_polygons([box(0, 0, 10, 0.005)]) == []
    (p,) = union_polygons([box(0, 0, 10, 0.05)])
    assert p.area == pytest.approx(0.5, abs=1e-9)


def test_no_input_gives_no_polygon():
    assert union_polygons([]) == []


@pytest.fixture(scope="module")
def default_poses(tmp_path_factory):
    from vdrive_eval.synth.default import DEFAULT_VERSION, write_default_dataset  # noqa: PLC0415
    from vdrive_eval.geometry.quaternion import quaternion_yaw  # noqa: PLC0415
    from vdrive_eval.io.files import read_json  # noqa: PLC0415

    root = tmp_path_factory.mktemp("default")
    write_default_dataset(root)
    tables = root / DEFAULT_VERSION
    location = read_json(tables / "log.json")[0]["location"]
    poses = [(p["translation"][0], p["translation"][1], quaternion_yaw(p["rotation"]))
             for p in read_json(tables / "ego_pose.json")]
    return load_map(root, location), location, poses


def _rounded(nested):
    """A layer's nested coordinate lists with every number at the stored 4 decimals."""
    return round(nested, 4) if isinstance(nested, float) else [_rounded(v) for v in nested]


def test_a_pose_one_ulp_away_stores_the_same_map(default_poses):
    nmap, location, poses = default_poses
    for x, y, yaw in poses[::3]:
        here = sample_map(nmap, location, x, y, yaw)
        there = sample_map(nmap, location, float(np.nextafter(x, np.inf)), float(np.nextafter(y, -np.inf)),
                           float(np.nextafter(yaw, np.inf)))
        for layer in ("drivable_area", "road_boundary"):
            assert _rounded(here[layer]) == _rounded(there[layer]), (x, y, yaw, layer)
