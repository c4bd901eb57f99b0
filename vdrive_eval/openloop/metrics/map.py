"""Exact map compliance: is the ego footprint inside the drivable area? (``vdrive`` v2)

Definition (also in METRICS.md, "Map compliance"): at each counted step the exact ego footprint
(the same rectangle, offset and heading rule as the exact collision test) is *off the map* when the
drivable area of that sample (the union of the map's ``drivable_area`` polygons, holes excluded)
does not cover it: any part of the rectangle outside, boundary contact allowed. Steps where the
ground-truth footprint is itself off the map are left out, as for collision.

Vectorised with shapely 2: one prepared (Multi)Polygon per sample, one rectangle per (sample,
step), one ``covers`` call for all of them.
"""

from __future__ import annotations

import numpy as np

from vdrive_eval.geometry.boxes import box_corners


def drivable_geometries(maps) -> np.ndarray:
    """[N] object array: each sample's drivable area as one prepared shapely MultiPolygon (None: no map)."""
    return multipolygons([None if m is None else m.drivable_area for m in maps])


def multipolygons(polygon_lists) -> np.ndarray:
    """[N] object array of prepared shapely MultiPolygons, one per entry of ``polygon_lists`` (each a
    sequence of polygons, a polygon a sequence of rings [P, 2], exterior first; None or empty: None).

    Built in one ``from_ragged_array`` call (rings closed here), not polygon by polygon.
    """
    import shapely  # noqa: PLC0415

    out = np.empty(len(polygon_lists), dtype=object)
    coords, ring_off, poly_off, geom_off, rows = [], [0], [0], [0], []
    n_pts = n_rings = n_polys = 0
    for i, polys in enumerate(polygon_lists):
        if not polys:
            continue
        rows.append(i)
        for rings in polys:
            for r in rings:
                coords.append(r)
                coords.append(r[:1])  # close the ring
                n_pts += len(r) + 1
                ring_off.append(n_pts)
            n_rings += len(rings)
            poly_off.append(n_rings)
        n_polys += len(polys)
        geom_off.append(n_polys)
    if rows:
        geoms = shapely.from_ragged_array(
            shapely.GeometryType.MULTIPOLYGON, np.concatenate(coords).astype(np.float64),
            (np.array(ring_off), np.array(poly_off), np.array(geom_off)))
        shapely.prepare(geoms)
        out[np.array(rows)] = geoms
    return out


def multilinestrings(line_lists) -> np.ndarray:
    """[N] object array of shapely MultiLineStrings, one per entry of ``line_lists`` (each a sequence
    of lines [P >= 2, 2]; None or empty: None), built in one ``from_ragged_array`` call."""
    import shapely  # noqa: PLC0415

    out = np.empty(len(line_lists), dtype=object)
    coords, line_off, geom_off, rows = [], [0], [0], []
    n_pts = n_lines = 0
    for i, lines in enumerate(line_lists):
        if not lines:
            continue
        rows.append(i)
        for ln in lines:
            coords.append(ln)
            n_pts += len(ln)
            line_off.append(n_pts)
        n_lines += len(lines)
        geom_off.append(n_lines)
    if rows:
        out[np.array(rows)] = shapely.from_ragged_array(
            shapely.GeometryType.MULTILINESTRING, np.concatenate(coords).astype(np.float64),
            (np.array(line_off), np.array(geom_off)))
    return out


def off_map(footprints: np.ndarray, drivable: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """[N, T] whether each footprint [N, T, 5] (x, y, yaw, length, width) is not covered by its
    sample's drivable geometry; only computed where ``counted`` [N, T] (False elsewhere)."""
    import shapely  # noqa: PLC0415

    n, t = footprints.shape[:2]
    have = np.array([g is not None for g in drivable], dtype=bool)
    todo = counted & have[:, None]
    out = np.zeros((n, t), dtype=bool)
    rows, steps = np.nonzero(todo)
    if len(rows) == 0:
        return out
    corners = box_corners(footprints[rows, steps])  # [K, 4, 2]
    out[rows, steps] = ~shapely.covers(drivable[rows], rectangles(corners))
    return out


def rectangles(corners: np.ndarray) -> np.ndarray:
    """[K] shapely Polygons of the quadrilaterals ``corners`` [K, 4, 2] (each ring closed here): the
    geometries ``shapely.polygons(corners)`` gives, built in one ``from_ragged_array`` call (half the time)."""
    import shapely  # noqa: PLC0415

    k = len(corners)
    if k == 0:
        return np.empty(0, dtype=object)
    corners = np.asarray(corners, dtype=np.float64)
    closing = ~(corners[:, 0] == corners[:, -1]).all(axis=1)  # a ring already closed is not closed again
    keep = np.ones((k, 5), dtype=bool)
    keep[:, 4] = closing
    coords = np.concatenate([corners, corners[:, :1]], axis=1)[keep]
    ends = np.concatenate([[0], np.cumsum(4 + closing)])
    return shapely.from_ragged_array(shapely.GeometryType.POLYGON, coords, (ends, np.arange(k + 1)))
