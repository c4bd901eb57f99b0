"""The checks of one ground-truth record's fields that both readers share (the JSON reader
:mod:`vdrive_eval.io.gt_json` and the compact form :mod:`vdrive_eval.io.gt_npz`): finite numbers, the
version-3 ego fields (:func:`check_ego_fields`) and a sample's map (:func:`parse_sample_map`), each
error naming the file, the record and the field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vdrive_eval.errors import InputError, input_error
from vdrive_eval.io.gt_model import (
    EGO_STATUS_KEYS, GT_VERSION, LANE_KINDS, MAX_YAW_OFFSET_RAD, YAW_OFFSET_KEY, MapLane, SampleMap,
)


def _num(value: Any, file: str, record: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise input_error(f"expected a number, got {type(value).__name__}", file, record, field)
    try:
        value = float(value)
    except OverflowError:  # an integer beyond any float (given from Python: the JSON readers refuse it)
        raise input_error(f"integer of {value.bit_length()} bits is too large for a number", file, record,
                          field) from None
    if not math.isfinite(value):
        raise input_error(f"{value} is not a finite number", file, record, field)
    return value


def _vec(value: Any, n: int, file: str, record: str, field: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        got = f"length {len(value)}" if isinstance(value, list) else type(value).__name__
        raise input_error(f"expected a list of {n} numbers, got {got}", file, record, field)
    return [_num(v, file, record, field) for v in value]


def _bounded(v: float, file: str, record: str, field: str) -> float:
    """``v`` when within MAX_ABS_VALUE (io/files.py) in magnitude: beyond it, its square in the metrics
    and the slices overflows."""
    from vdrive_eval.io.files import MAX_ABS_VALUE  # noqa: PLC0415

    if abs(v) > MAX_ABS_VALUE:
        raise input_error(f"{v:g} is beyond {MAX_ABS_VALUE:g} in magnitude", file, record, field)
    return v


def check_ego_fields(s: dict[str, Any], file: str, record: str) -> None:
    """Check a version-3 sample's ``ego_status`` / ``ego_status_valid`` (objects of exactly
    EGO_STATUS_KEYS: finite numbers / booleans, an unavailable value 0) and ``ego_past`` /
    ``ego_past_valid`` (2 rows [x, y] / 2 booleans, a row that is not valid [0, 0])."""
    st, sv = s.get("ego_status"), s.get("ego_status_valid")
    for name, obj in (("ego_status", st), ("ego_status_valid", sv)):
        if not isinstance(obj, dict) or set(obj) != set(EGO_STATUS_KEYS):
            raise input_error(f"expected an object with the keys {', '.join(EGO_STATUS_KEYS)}", file, record, name)
    for k in EGO_STATUS_KEYS:
        v = _bounded(_num(st[k], file, record, f"ego_status.{k}"), file, record, f"ego_status.{k}")
        if not isinstance(sv[k], bool):
            raise input_error(f"expected true or false, got {sv[k]!r}", file, record, f"ego_status_valid.{k}")
        if not sv[k] and v != 0:
            raise input_error(f"is {v!r} but ego_status_valid.{k} is false (an unavailable value is 0)", file,
                              record, f"ego_status.{k}")
    past, pv = s.get("ego_past"), s.get("ego_past_valid")
    if not isinstance(past, list) or len(past) != 2:
        raise input_error("expected 2 rows [x, y] (keyframes t-2 and t-1)", file, record, "ego_past")
    if not isinstance(pv, list) or len(pv) != 2 or not all(isinstance(v, bool) for v in pv):
        raise input_error("expected 2 booleans", file, record, "ego_past_valid")
    for j, row in enumerate(past):
        xy = [_bounded(v, file, record, f"ego_past[{j}]") for v in _vec(row, 2, file, record, f"ego_past[{j}]")]
        if not pv[j] and xy != [0.0, 0.0]:
            raise input_error(f"is {row!r} but ego_past_valid[{j}] is false (a missing row is [0, 0])", file,
                              record, f"ego_past[{j}]")


def ego_fields_plain(records: list) -> bool:
    """Whether every record's ego fields pass :func:`check_ego_fields`, judged for all of them at once
    (types by a pass over the values, the rest with numpy). True: they all do; False: something may be
    wrong, and the caller checks the records one by one, which names the first error."""
    from vdrive_eval.io.files import MAX_ABS_VALUE  # noqa: PLC0415

    keys, keyset, n = EGO_STATUS_KEYS, set(EGO_STATUS_KEYS), len(records)
    try:
        st = [r["ego_status"] for r in records]
        sv = [r["ego_status_valid"] for r in records]
        past = [r["ego_past"] for r in records]
        pv = [r["ego_past_valid"] for r in records]
    except (KeyError, TypeError):
        return False
    if not all(type(d) is dict and d.keys() == keyset for d in st + sv):
        return False
    if not all(type(p) is list and len(p) == 2 for p in past + pv):
        return False
    rows = [row for p in past for row in p]
    if not all(type(r) is list and len(r) == 2 for r in rows):
        return False
    vals = [d[k] for d in st for k in keys]
    xy = [v for r in rows for v in r]
    flags = [d[k] for d in sv for k in keys] + [v for p in pv for v in p]
    if not set(map(type, vals + xy)) <= {int, float} or not set(map(type, flags)) <= {bool}:
        return False
    try:
        a = np.array(vals, dtype=np.float64).reshape(n, len(keys))
        b = np.array(xy, dtype=np.float64).reshape(n, 2, 2)
    except OverflowError:
        return False
    ok = np.array(flags, dtype=bool)
    ok_st, ok_past = ok[:n * len(keys)].reshape(n, len(keys)), ok[n * len(keys):].reshape(n, 2)
    for x in (a, b):
        if not np.isfinite(x).all() or (np.abs(x) > MAX_ABS_VALUE).any():
            return False
    return not ((~ok_st & (a != 0)).any() or (~ok_past[:, :, None] & (b != 0)).any())


class _Lines:
    """The lines of one map converted at once: the checking pass over the map (:func:`_sample_map`)
    gathers every line as it is (:meth:`take`), :meth:`convert` turns them all into one [P, 2] array
    when each is a plain list of at least its minimum of [x, y] pairs of finite numbers, and
    :func:`_built` gives each line its rows (a view) in the same order. Anything else leaves the map to
    the line-by-line path."""

    def __init__(self) -> None:
        self.values: list = []
        self.mins: list[int] = []
        self.filled: list[np.ndarray] | None = None

    def take(self, value: Any, min_points: int) -> None:
        self.values.append(value)
        self.mins.append(min_points)

    def convert(self) -> bool:
        values = self.values
        if not all(type(v) is list and len(v) >= m for v, m in zip(values, self.mins)):
            return False
        points = [p for v in values for p in v]
        if not points:
            self.filled = [np.empty((0, 2)) for _ in values]
            return True
        try:
            a = np.array(points, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            return False
        if a.ndim != 2 or a.shape[1] != 2 or not np.isfinite(a).all():
            return False
        ends = np.cumsum([len(v) for v in values]).tolist()
        self.filled = [a[lo:hi] for lo, hi in zip([0] + ends[:-1], ends)]
        return True


def _points(value: Any, f: str, rec: str, field: str, min_points: int, lines: _Lines | None = None) -> Any:
    """The [x, y] points ``value`` as an array (with ``lines``: as :class:`_Lines` gives them)."""
    if lines is not None:
        return lines.take(value, min_points)
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        a = None
    if a is None or a.ndim != 2 or a.shape[1] != 2 or len(a) < min_points or not np.isfinite(a).all():
        raise input_error(f"expected a list of at least {min_points} [x, y] points", f, rec, field)
    return a


def _polygons(polys: Any, f: str, rec: str, field: str, conv: _Lines | None = None) -> tuple:
    """A list of polygons (each a non-empty list of rings of >= 3 points), checked."""
    if not isinstance(polys, list):
        raise input_error("expected a list of polygons (lists of rings)", f, rec, field)
    out = []
    for i, poly in enumerate(polys):
        if not isinstance(poly, list) or not poly:
            raise input_error("expected a polygon: a list of rings, exterior first", f, rec, f"{field}[{i}]")
        out.append(tuple(_points(r, f, rec, f"{field}[{i}]", 3, conv) for r in poly))
    return tuple(out)


def _lanes(raw: Any, f: str, rec: str, conv: _Lines | None = None) -> tuple[MapLane, ...]:
    """A version-4 map's ``lanes``, checked field by field (``map.lanes[i].centerline[j]`` on error)."""
    if not isinstance(raw, list):
        raise input_error("expected a list of lanes (required since version 4)", f, rec, "map.lanes")
    out, seen = [], set()
    for i, ln in enumerate(raw):
        name = f"map.lanes[{i}]"
        if not isinstance(ln, dict):
            raise input_error("expected an object {token, kind, polygons, centerline}", f, rec, name)
        tok = ln.get("token")
        if not isinstance(tok, str) or not tok:
            raise input_error(f"expected a lane token, got {tok!r}", f, rec, f"{name}.token")
        if tok in seen:
            raise input_error(f"lane {tok!r} is listed twice", f, rec, f"{name}.token")
        seen.add(tok)
        if ln.get("kind") not in LANE_KINDS:
            raise input_error(f"{ln.get('kind')!r} is not one of {LANE_KINDS}", f, rec, f"{name}.kind")
        polys = _polygons(ln.get("polygons"), f, rec, f"{name}.polygons", conv)
        pieces = ln.get("centerline")
        if not isinstance(pieces, list):
            raise input_error("expected a list of centreline pieces (lists of [x, y] points)", f, rec,
                              f"{name}.centerline")
        out.append(MapLane(tok, ln["kind"], polys,
                           tuple(_points(p, f, rec, f"{name}.centerline[{j}]", 2, conv)
                                 for j, p in enumerate(pieces))))
    return tuple(out)


def parse_sample_map(raw: Any, f: str, rec: str, version: int = GT_VERSION) -> SampleMap:
    """Validate one sample's ``map`` object (see :class:`SampleMap`) of a file of ``version``: from
    version 4 on ``lanes`` and ``intersections`` are required and read; before, they are not read.

    The points of all its lines are converted and checked at once (:class:`_Lines`); when anything is
    wrong, the map is read again line by line, so that the error named is the first in the map's order."""
    lines = _Lines()
    try:
        _sample_map(raw, f, rec, version, lines)
        if lines.convert():
            return _built(raw, version, iter(lines.filled or ()).__next__)
    except InputError:
        pass
    return _sample_map(raw, f, rec, version, None)  # raises the first error


def _built(raw: dict, version: int, line: Any) -> SampleMap:
    """The SampleMap of a map :func:`_sample_map` has checked, each line the next of ``line()``: the
    same walk, in the same order, without the checks."""
    def polygons(polys: list) -> tuple:
        return tuple([tuple([line() for _ in poly]) for poly in polys])

    drivable = polygons(raw["drivable_area"])
    parts = polygons(raw["drivable_area_parts"]) if "drivable_area_parts" in raw else None
    boundary, lane_div, road_div = (tuple([line() for _ in raw.get(name, [])])
                                    for name in ("road_boundary", "lane_divider", "road_divider"))
    lanes = intersections = None
    if version >= 4:
        lanes = tuple([MapLane(ln["token"], ln["kind"], polygons(ln["polygons"]),
                               tuple([line() for _ in ln["centerline"]])) for ln in raw["lanes"]])
        intersections = polygons(raw["intersections"])
    return SampleMap(raw["location"], drivable, boundary, lane_div, road_div, parts, lanes, intersections,
                     float(raw.get(YAW_OFFSET_KEY, 0.0)))


def _sample_map(raw: Any, f: str, rec: str, version: int, conv: _Lines | None) -> SampleMap:
    if not isinstance(raw, dict):
        raise input_error("expected an object", f, rec, "map")
    loc = raw.get("location")
    if not isinstance(loc, str):
        raise input_error("expected the map location name", f, rec, "map.location")
    drivable = _polygons(raw.get("drivable_area"), f, rec, "map.drivable_area", conv)
    parts = (_polygons(raw["drivable_area_parts"], f, rec, "map.drivable_area_parts", conv)
             if "drivable_area_parts" in raw else None)
    layers = {}
    for name in ("road_boundary", "lane_divider", "road_divider"):
        lines = raw.get(name, [])
        if not isinstance(lines, list):
            raise input_error("expected a list of lines", f, rec, f"map.{name}")
        layers[name] = tuple(_points(ln, f, rec, f"map.{name}[{i}]", 2, conv) for i, ln in enumerate(lines))
    lanes = intersections = None
    if version >= 4:
        lanes = _lanes(raw.get("lanes"), f, rec, conv)
        if "intersections" not in raw:
            raise input_error("expected a list of polygons (required since version 4)", f, rec, "map.intersections")
        intersections = _polygons(raw["intersections"], f, rec, "map.intersections", conv)
    offset = raw.get(YAW_OFFSET_KEY, 0.0)
    if type(offset) not in (int, float) or not math.isfinite(offset) or abs(offset) > MAX_YAW_OFFSET_RAD:
        raise input_error(f"expected a finite angle in radians of at most pi in magnitude, "
                          f"got {offset!r}", f, rec, f"map.{YAW_OFFSET_KEY}")
    return SampleMap(loc, drivable, layers["road_boundary"], layers["lane_divider"], layers["road_divider"], parts,
                     lanes, intersections, float(offset))
