"""``parse_sample_map`` converts a map's lines at once (``_Lines``) and falls back to the line-by-line
reading when anything is off: a property that both give the same map, or the same first error, on maps
with spoilt lines (too short, a point of 3 numbers, a string, NaN, infinity, a huge integer, not a list)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, strategies as st

from vdrive_eval.errors import InputError
from vdrive_eval.io.gt_fields import _sample_map, parse_sample_map

from tests.io.conftest import same_values

RING = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]]


def _map() -> dict:
    return {"location": "x", "drivable_area": [[RING, [[1.0, 1.0], [2, 1], [2.0, 2.0]]]],
            "road_boundary": [[[0.0, -1.0], [5.0, -1.0]]], "lane_divider": [], "road_divider": [[[0, 3], [5, 3.5]]],
            "lanes": [{"token": "l", "kind": "lane", "polygons": [[RING]], "centerline": [[[0.0, 2.0], [4.0, 2.0]]]}],
            "intersections": []}


PLACES = [("drivable_area", 0, 0), ("drivable_area", 0, 1), ("road_boundary", 0, None), ("road_divider", 0, None),
          ("lane_centerline", 0, None), ("lane_polygon", 0, 0)]
SPOILS = st.sampled_from(["short", "triple", "string", "nan", "inf", "huge", "dict", "empty", "ok"])


def _line(m: dict, place: tuple) -> list:
    layer, i, j = place
    if layer == "lane_centerline":
        return m["lanes"][0]["centerline"][i]
    if layer == "lane_polygon":
        return m["lanes"][0]["polygons"][i][j]
    return m[layer][i] if j is None else m[layer][i][j]


def _set(m: dict, place: tuple, value) -> None:
    layer, i, j = place
    if layer == "lane_centerline":
        m["lanes"][0]["centerline"][i] = value
    elif layer == "lane_polygon":
        m["lanes"][0]["polygons"][i][j] = value
    elif j is None:
        m[layer][i] = value
    else:
        m[layer][i][j] = value


def _spoil(line: list, how: str):
    if not isinstance(line, list) or not line or not isinstance(line[0], list):
        return line  # spoilt already
    line = copy.deepcopy(line)
    return {"short": line[:1], "triple": [line[0] + [0.0]] + line[1:], "string": [["1.5", 2.0]] + line[1:],
            "nan": [[float("nan"), 0.0]] + line[1:], "inf": line[:-1] + [[float("inf"), 0.0]],
            "huge": [[10**400, 0.0]] + line[1:], "dict": {"a": 1}, "empty": [], "ok": line}[how]


def _outcome(fn):
    try:
        return "map", fn()
    except InputError as exc:
        return "error", str(exc)


@given(st.lists(st.tuples(st.sampled_from(range(len(PLACES))), SPOILS), max_size=3))
def test_at_once_equals_line_by_line(spoils):
    m = _map()
    for k, how in spoils:
        _set(m, PLACES[k], _spoil(_line(m, PLACES[k]), how))
    fast = _outcome(lambda: parse_sample_map(copy.deepcopy(m), "f", "r", 4))
    slow = _outcome(lambda: _sample_map(copy.deepcopy(m), "f", "r", 4, None))
    assert fast[0] == slow[0]
    if fast[0] == "error":
        assert fast[1] == slow[1]
    else:
        assert same_values(fast[1], slow[1])


def test_the_lines_are_float_views_of_the_points_in_order():
    got = parse_sample_map(_map(), "f", "r", 4)
    np.testing.assert_array_equal(got.drivable_area[0][1], [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0]])
    np.testing.assert_array_equal(got.road_divider[0], [[0.0, 3.0], [5.0, 3.5]])
    np.testing.assert_array_equal(got.lanes[0].centerline[0], [[0.0, 2.0], [4.0, 2.0]])
    assert got.road_divider[0].dtype == np.float64 and got.lane_divider == ()


@pytest.mark.parametrize("how, message", [("short", "at least 3"), ("nan", "at least 3"), ("dict", "at least 3")])
def test_a_bad_ring_is_named(how, message):
    m = _map()
    m["drivable_area"][0][1] = _spoil(m["drivable_area"][0][1], how)
    with pytest.raises(InputError, match=rf"r: field 'map.drivable_area\[0\]': expected a list of {message}"):
        parse_sample_map(m, "f", "r", 4)
