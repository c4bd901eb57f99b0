"""``metrics.map.rectangles`` (one from_ragged_array call) builds the very geometries ``shapely.polygons``
builds from the same corners, and the map test on them decides what it decided: a box that touches the
drivable edge is covered, one 1 cm over is not."""

from __future__ import annotations

import numpy as np
import shapely
from hypothesis import given, strategies as st
from hypothesis.extra.numpy import arrays

from vdrive_eval.geometry.boxes import box_corners
from vdrive_eval.openloop.metrics.map import multipolygons, off_map, rectangles

FINITE = st.floats(-1e4, 1e4, allow_nan=False, width=64)


@given(arrays(np.float64, st.tuples(st.integers(0, 30), st.just(4), st.just(2)), elements=FINITE))
def test_rectangles_equal_shapely_polygons(corners):
    got, want = rectangles(corners), shapely.polygons(corners) if len(corners) else np.empty(0, dtype=object)
    assert len(got) == len(want)
    assert shapely.to_wkb(got).tolist() == shapely.to_wkb(want).tolist()


def test_touching_is_covered_and_one_cm_over_is_not():
    square = [[np.array([[0.0, -5.0], [20.0, -5.0], [20.0, 5.0], [0.0, 5.0]])]]
    drivable = multipolygons([square, square])
    # a 4 x 2 box centred 2 m in: its rear edge on x = 0 (touching), then 1 cm further back
    fp = np.array([[[2.0, 0.0, 0.0, 4.0, 2.0]], [[1.99, 0.0, 0.0, 4.0, 2.0]]])
    assert off_map(fp, drivable, np.ones((2, 1), dtype=bool)).tolist() == [[False], [True]]
    assert box_corners(fp[1, 0])[:, 0].min() < 0  # the second box does reach past x = 0
