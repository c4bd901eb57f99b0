"""Lane centrelines from the map expansion's ``arcline_path_3`` (v1.3), without the devkit.

A nuScenes lane (or lane connector) is a list of *arcline paths*, each a Dubins-like curve of three
segments from ``start_pose`` [x, y, yaw] (global metres, radians): ``shape`` names each segment's turn
(``L`` left, ``R`` right, ``S`` straight; one of ``LSL``, ``LSR``, ``RSL``, ``RSR``, ``LRL``, ``RLR``),
``radius`` (m) is the radius of every turning segment and ``segment_length`` [3] (m) their lengths;
``end_pose`` is stored but not used. Real files write a straight lane as ``LSR`` with
``segment_length`` [0, L, 0] and radius 999.

:func:`discretize_lane` gives the poses nuscenes-devkit's ``arcline_path_utils.discretize_lane(lane,
resolution_meters)`` gives, float for float: each path is cut into ``ceil(length / resolution) + 1``
equally spaced poses (both ends included, so consecutive paths repeat their shared pose), and the
devkit's stepping is kept as it is (it moves on by at most one segment per step and restarts a
segment from the pose at the first step past its start). The maths is scalar ``math`` on purpose:
the same operations in the same order as the devkit give the same bits, on every CPU (numpy's
vectorised sin/cos differ by an ulp between its AVX-512 and AVX2 code paths); a map's lanes are
discretised once per ``gt build`` (:class:`vdrive_eval.io.nuscenes_map.NuScenesMap` caches them).

:func:`check_arcline_paths` validates the records (an InputError names the map file, the lane token
and the field).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vdrive_eval.errors import input_error

#: the six Dubins words nuScenes writes
SHAPES = ("LSL", "LSR", "RSL", "RSR", "LRL", "RLR")

Pose = tuple[float, float, float]


def segment_signs(shape: str) -> tuple[int, int, int]:
    """The turn of each segment of ``shape``: 1 left, -1 right, 0 straight (the devkit's
    ``compute_segment_sign``: the first and last letters are L or R, the middle S unless LRL / RLR)."""
    first = 1 if shape in ("LRL", "LSL", "LSR") else -1
    middle = 1 if shape == "RLR" else -1 if shape == "LRL" else 0
    last = 1 if shape in ("LRL", "LSL", "RSL") else -1
    return first, middle, last


_TWO_PI = 2 * math.pi


def principal_value(angle: float) -> float:
    """``angle`` (rad) wrapped into [-pi, pi) as the devkit wraps it."""
    return (angle - -math.pi) % _TWO_PI + -math.pi


def _step(curvature: float, s: float) -> Pose:
    """The motion (dx, dy, dyaw) of ``s`` metres along a segment of signed ``curvature`` (1/m),
    in the segment's start frame (the devkit's ``get_transformation_at_step`` of (1, 0, curvature))."""
    theta = curvature * s
    c, sn = math.cos(theta), math.sin(theta)
    if abs(curvature) < 1e-6:
        return 1.0 * s, 0.0 * s, theta
    return (0.0 * (c - 1.0) + 1.0 * sn) / curvature, (1.0 * (1.0 - c) + 0.0 * sn) / curvature, theta


def _apply(pose: Pose, motion: Pose) -> Pose:
    """``motion`` (in the frame of ``pose``) applied to ``pose``: the devkit's ``apply_affine_transformation``."""
    x = math.cos(pose[2]) * motion[0] - math.sin(pose[2]) * motion[1] + pose[0]
    y = math.sin(pose[2]) * motion[0] + math.cos(pose[2]) * motion[1] + pose[1]
    return x, y, principal_value(pose[2] + motion[2])


def _curvatures(path: dict[str, Any]) -> list[float]:
    return [sign / path["radius"] for sign in segment_signs(path["shape"])]


def _start(path: dict[str, Any]) -> Pose:
    p = path["start_pose"]
    return p[0], p[1], p[2]


def pose_at_length(path: dict[str, Any], s: float) -> Pose:
    """The pose ``s`` metres along one arcline path (clamped to [0, its length]; the devkit's ``pose_at_length``)."""
    lengths = path["segment_length"]
    s = max(0.0, min(s, sum(lengths)))
    pose = _start(path)
    for k, length in zip(_curvatures(path), lengths):
        if s <= length:
            return _apply(pose, _step(k, s))
        pose = _apply(pose, _step(k, length))
        s -= length
    return pose


def discretize(path: dict[str, Any], resolution_m: float) -> list[Pose]:
    """Equally spaced poses along one arcline path, both ends included (see the module docstring)."""
    lengths = path["segment_length"]
    total = sum(lengths)
    n = int(max(math.ceil(total / resolution_m) + 1.5, 2))
    step = total / (n - 1)
    ends = [lengths[0], lengths[0] + lengths[1], total + step]
    curv = _curvatures(path)
    seg, seg_start = 0, 0.0
    # _apply(base, _step(k, s - seg_start)) written out, with the cos and sin of the base's yaw taken
    # once per segment (the devkit takes them at every step: the same floats)
    bx, by, byaw = _start(path)
    cb, sb, k = math.cos(byaw), math.sin(byaw), curv[0]
    out = []
    for i in range(n):
        s = i * step
        if s > ends[seg]:  # into the next segment: restart it from the pose here
            bx, by, byaw = pose_at_length(path, s)
            seg_start = s
            seg += 1
            cb, sb, k = math.cos(byaw), math.sin(byaw), curv[seg]
        ds = s - seg_start
        theta = k * ds
        if abs(k) < 1e-6:
            dx, dy = 1.0 * ds, 0.0 * ds
        else:
            c, sn = math.cos(theta), math.sin(theta)
            dx, dy = (0.0 * (c - 1.0) + 1.0 * sn) / k, (1.0 * (1.0 - c) + 0.0 * sn) / k
        out.append((cb * dx - sb * dy + bx, sb * dx + cb * dy + by, (byaw + theta - -math.pi) % _TWO_PI + -math.pi))
    return out


def discretize_lane(paths: list[dict[str, Any]], resolution_m: float) -> np.ndarray:
    """Poses [P, 3] (x, y, yaw) along a lane's arcline paths in their order, every path's poses of
    :func:`discretize` one after the other ([0, 3] for a lane without paths)."""
    poses = [p for path in paths for p in discretize(path, resolution_m)]
    return np.asarray(poses, dtype=np.float64).reshape(-1, 3)


def _finite(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def check_arcline_paths(raw: Any, file: object) -> dict[str, list[dict[str, Any]]]:
    """The ``arcline_path_3`` object of a map file, validated: lane token -> its list of paths, each
    with ``start_pose`` / ``end_pose`` 3 finite numbers, a ``shape`` of :data:`SHAPES`, a finite
    positive ``radius`` and ``segment_length`` 3 finite numbers >= 0."""
    if not isinstance(raw, dict):
        raise input_error("expected an object: lane token -> list of arcline paths", file, field="arcline_path_3")
    for token, paths in raw.items():
        rec = f"arcline_path_3 {token!r}"
        if not isinstance(paths, list):
            raise input_error("expected a list of arcline paths", file, rec)
        for i, p in enumerate(paths):
            if not isinstance(p, dict):
                raise input_error("expected an object", file, rec, f"[{i}]")
            for name in ("start_pose", "end_pose"):
                v = p.get(name)
                if not isinstance(v, list) or len(v) != 3 or not all(map(_finite, v)):
                    raise input_error(f"expected [x, y, yaw] (3 finite numbers), got {v!r}", file, rec, f"[{i}].{name}")
            if p.get("shape") not in SHAPES:
                raise input_error(f"{p.get('shape')!r} is not one of {', '.join(SHAPES)}", file, rec, f"[{i}].shape")
            r: Any = p.get("radius")
            if not _finite(r) or r <= 0:
                raise input_error(f"expected a finite positive radius (m), got {r!r}", file, rec, f"[{i}].radius")
            v = p.get("segment_length")
            if not isinstance(v, list) or len(v) != 3 or not all(_finite(x) and x >= 0 for x in v):
                raise input_error(f"expected 3 finite lengths >= 0 (m), got {v!r}", file, rec, f"[{i}].segment_length")
    return raw
