"""Planning ground truth from nuScenes tables, read with plain ``json`` (no devkit at run time).

``build_groundtruth(dataroot, version, split, frame)`` reads ``dataroot/<version>/*.json`` (scene,
sample, sample_data, ego_pose, calibrated_sensor, sensor, sample_annotation, instance, category) and
returns the ``vdrive-eval/groundtruth`` dict (issue 2, METRICS.md). Per keyframe sample, in the frame
``F`` of the *current* sample (``ego``: the ego_pose frame, x forward, y left, origin at the rear axle;
``lidar_top``: the LIDAR_TOP frame, x right, y forward), following UniAD/VAD:

- ``ego_future`` [6, 3]: the future frame origin (ego: the future ego_pose; lidar_top: the future
  LIDAR_TOP origin) at the next 6 keyframes, x, y and the ego's forward heading (0 straight ahead in
  ``ego``, pi/2 in ``lidar_top``); rows past the scene end are [0, 0, 0] with ``ego_future_valid`` false.
- ``command``: from the last *valid* future LIDAR_TOP origin in the current LIDAR_TOP frame: ``right``
  if x >= 2 m, ``left`` if x <= -2 m, else ``straight`` (also when no step is valid), whatever ``F``.
- ``ego_past`` [2, 2]: the frame origin at keyframes t-2 and t-1; a row before the scene's first
  keyframe is [0, 0] and ``ego_past_valid`` (2 booleans) says which rows are real.
- ``ego_status`` (from time t and earlier only; ground truth v3): ``vx, vy`` (m/s) = velocity of the
  frame origin, the backward difference of the last two known poses; ``ax, ay`` (m/s^2) = the
  (non-uniform) second difference of the last three; ``yaw_rate`` (rad/s) = the wrapped change of the
  ego heading over the same pair as the velocity; all in ``F`` of the current sample. The known poses at
  keyframe k are the scene's keyframes 0..k, preceded by the LIDAR_TOP sweeps (non-keyframe
  ``sample_data`` along ``prev``) before its first keyframe when the dataroot has them. A value with too
  few known poses (without sweeps: the velocity and yaw rate at a scene's first keyframe, the
  acceleration at its first two) is 0 and ``ego_status_valid`` (an object of the same five keys) says
  false. Nothing is mirrored from the future or extrapolated.
- ``agents``: every instance annotated at the current keyframe or at any of the next 6 keyframes of
  the same scene, in order of first appearance: ``length_m``/``width_m`` from its first annotation in
  that window, ``present`` [x, y, yaw] of the box centre (yaw = heading of the box's length axis) or
  null, ``future`` 6 entries, null where the instance is not annotated at that keyframe (even if it is
  annotated again later); ``num_lidar_pts`` / ``num_radar_pts``: 1 + 6 entries (now, then each future
  keyframe) from ``sample_annotation``, null where the box is absent (left out when the table has none).
- ``map`` (when ``dataroot/maps/expansion/*.json`` exists; the scene's location from ``log.json``):
  drivable area, road boundary, dividers, lanes / lane connectors (polygons and centrelines in the
  driving direction) and intersection areas around the keyframe's ego pose, in ``F``
  (:func:`vdrive_eval.io.nuscenes_map.sample_map`; lanes and intersections since ground truth v4), cut at
  the heading of the ego x axis; where the ego pose has pitch and roll, also
  ``pyquaternion_yaw_offset_rad`` (:func:`pyquaternion_yaw_offset`, OmniDrive's patch angle minus that heading).

All maths is 3-D (quaternions [w, x, y, z], ``ego_pose`` = ego -> global, ``calibrated_sensor`` =
sensor -> ego), then x, y and the heading of the rotated x axis are kept.

Memory: ``sample_annotation`` (samples x agents records) is read a batch at a time into columns, and
``write_groundtruth_file`` (``gt build``) writes the ground truth scene by scene, so that neither the
table's records nor the built samples exist whole (:mod:`vdrive_eval.io.nuscenes_stream`); the
header's footprint offset (a mean over all samples) comes from a first pass over the calibrations.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from vdrive_eval.errors import InputError, input_error
from vdrive_eval.geometry.heading import wrap_angle
from vdrive_eval.geometry.quaternion import quaternion_to_matrix
from vdrive_eval.geometry.vehicle import EGO_LENGTH_M, EGO_WIDTH_M, LIDAR_FOOTPRINT_OFFSET_M
from vdrive_eval.io.nuscenes_schema import check_table
from vdrive_eval.io.files import read_json, write_text_atomic
from vdrive_eval.io.json_fast import collector_paused
from vdrive_eval.io.nuscenes_stream import Annotations
from vdrive_eval.io.splits import scene_filter
from vdrive_eval.types import Frame

GT_FORMAT = "vdrive-eval/groundtruth"
GT_VERSION = 4
#: the ego_status keys, in the order of the ego-status vector
STATUS_KEYS = ("vx", "vy", "ax", "ay", "yaw_rate")
HORIZON = 6
DT_S = 0.5
COMMAND_THRESHOLD_M = 2.0
LIDAR_CHANNEL = "LIDAR_TOP"
#: the tables the ground truth reads (a nuScenes folder has 13; the others are not needed here).
REQUIRED_TABLES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor",
                   "sample_annotation", "instance", "category")
#: tables read a batch of records at a time and held as columns (the others as records).
STREAMED_TABLES = ("sample_annotation",)


class _Tables:
    """The tables, indexed by token, with lookups that raise InputError naming file, record, field.

    ``sample_annotation`` (the one table that grows with samples x agents) is held as columns,
    :attr:`annotations` (:class:`vdrive_eval.io.nuscenes_stream.Annotations`), not as records."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.rows: dict[str, list[dict[str, Any]]] = {}
        self.by_token: dict[str, dict[str, dict[str, Any]]] = {}
        for name in REQUIRED_TABLES:
            path = folder / f"{name}.json"
            if not path.exists():
                raise input_error(f"missing nuScenes table (needed: {', '.join(REQUIRED_TABLES)})", path)
            if name in STREAMED_TABLES:  # read a batch at a time into columns, checked as below
                sample_ids = {tok: i for i, tok in enumerate(self.by_token["sample"])}
                self.annotations = Annotations.read(path, sample_ids)
                continue
            rows = read_json(path)
            if not isinstance(rows, list):
                raise input_error(f"expected a JSON list of records, got {type(rows).__name__}", path)
            index: dict[str, dict[str, Any]] = {}
            for i, rec in enumerate(rows):
                if not isinstance(rec, dict) or not isinstance(rec.get("token"), str):
                    raise input_error("record without a string 'token'", path, f"record #{i}", "token")
                index[rec["token"]] = rec
            check_table(name, rows, path)  # every field the reader uses has nuScenes' type
            self.rows[name] = rows
            self.by_token[name] = index

    def file(self, table: str) -> Path:
        return self.folder / f"{table}.json"

    def field(self, table: str, rec: dict[str, Any], name: str) -> Any:
        try:
            return rec[name]
        except KeyError:
            raise input_error("missing field", self.file(table), f"{table} {rec.get('token')!r}", name) from None

    def ref(self, table: str, rec: dict[str, Any], name: str, target: str) -> dict[str, Any]:
        """Follow ``rec[name]`` (a token) into table ``target``."""
        token = self.field(table, rec, name)
        try:
            return self.by_token[target][token]
        except (KeyError, TypeError):
            raise input_error(f"refers to {token!r}, which is not in {target}.json", self.file(table),
                              f"{table} {rec.get('token')!r}", name) from None

    def vector(self, table: str, rec: dict[str, Any], name: str, n: int) -> list[float]:
        v = self.field(table, rec, name)
        if not isinstance(v, list) or len(v) != n or not all(isinstance(x, (int, float)) for x in v):
            raise input_error(f"expected {n} numbers, got {v!r}", self.file(table),
                              f"{table} {rec.get('token')!r}", name)
        return v


def _round(a: np.ndarray, decimals: int | None) -> list:
    """``a`` rounded to ``decimals`` as lists of floats, each finite (json.dumps' error otherwise: the
    sample lines are written by orjson, which would write ``null``, see ``json_fast.dumps_compact``)."""
    a = np.asarray(a, dtype=np.float64)
    if not np.isfinite(a).all():  # cannot happen from the checked tables (finite, within +-1e7 m)
        raise ValueError("Out of range float values are not JSON compliant")
    return (a if decimals is None else np.round(a, decimals) + 0.0).tolist()  # + 0.0: no -0.0


def _scene_samples(t: _Tables, scene: dict[str, Any]) -> list[dict[str, Any]]:
    """The keyframe samples of a scene, walked from ``first_sample_token`` along ``next``."""
    out, seen = [], set()
    sample = t.ref("scene", scene, "first_sample_token", "sample")
    while True:
        if sample["token"] in seen:
            raise input_error("the 'next' chain loops back", t.file("sample"), f"sample {sample['token']!r}", "next")
        seen.add(sample["token"])
        out.append(sample)
        nxt = t.field("sample", sample, "next")
        if nxt == "":
            return out
        sample = t.ref("sample", sample, "next", "sample")


def _lidar_keyframes(t: _Tables) -> dict[str, dict[str, Any]]:
    """sample token -> its keyframe LIDAR_TOP sample_data record."""
    channel_of_calib: dict[str, str] = {}
    for calib in t.rows["calibrated_sensor"]:
        sensor = t.ref("calibrated_sensor", calib, "sensor_token", "sensor")
        channel_of_calib[calib["token"]] = t.field("sensor", sensor, "channel")
    out: dict[str, dict[str, Any]] = {}
    for sd in t.rows["sample_data"]:
        calib = sd.get("calibrated_sensor_token")
        if calib not in channel_of_calib:
            t.ref("sample_data", sd, "calibrated_sensor_token", "calibrated_sensor")  # raises
        if channel_of_calib[calib] == LIDAR_CHANNEL and t.field("sample_data", sd, "is_key_frame"):
            out[t.field("sample_data", sd, "sample_token")] = sd
    return out


@dataclass(frozen=True)
class _ScenePoses:
    """The keyframe poses of one scene (n keyframes) and the frame ``F_k`` each sample is written in.

    ``R_e``/``T_e``: ego -> global, ``R_c``/``T_c``: lidar -> ego, ``R_l``/``T_l``: lidar -> global,
    ``R_f``/``T_f``: the output frame's -> global ([n, 3, 3] / [n, 3]); ``forward``: ego +x in global
    [n, 3]; ``ts``: timestamps (s) [n]; ``stamps``: the same in integer microseconds.
    """

    samples: list[dict[str, Any]]
    stamps: list[int]
    R_e: np.ndarray
    T_e: np.ndarray
    R_c: np.ndarray
    T_c: np.ndarray
    R_l: np.ndarray
    T_l: np.ndarray
    R_f: np.ndarray
    T_f: np.ndarray
    forward: np.ndarray
    ts: np.ndarray

    @property
    def n(self) -> int:
        return len(self.samples)

    def in_frame(self, k: int, p: np.ndarray) -> np.ndarray:
        """Global points [..., 3] -> F_k."""
        return (p - self.T_f[k]) @ self.R_f[k]

    def heading(self, k: int, axis: np.ndarray) -> np.ndarray:
        """Global directions [..., 3] -> yaw in F_k."""
        d = axis @ self.R_f[k]
        return np.arctan2(d[..., 1], d[..., 0])

    def pos(self, k: int, j: int) -> np.ndarray:
        """Position of the frame origin at keyframe ``j`` in F_k [2]."""
        return self.in_frame(k, self.T_f[j])[:2]


def _scene_poses(t: _Tables, samples: list[dict[str, Any]], lidar_sd: dict[str, dict[str, Any]],
                 frame: Frame) -> _ScenePoses:
    """Read the ego pose, lidar calibration and timestamp of every keyframe of a scene."""
    r_e, t_e, r_c, t_c, stamps = [], [], [], [], []
    for s in samples:
        sd = lidar_sd.get(s["token"])
        if sd is None:
            raise input_error(f"no keyframe {LIDAR_CHANNEL} sample_data refers to this sample",
                              t.file("sample"), f"sample {s['token']!r}")
        pose = t.ref("sample_data", sd, "ego_pose_token", "ego_pose")
        calib = t.ref("sample_data", sd, "calibrated_sensor_token", "calibrated_sensor")
        r_e.append(t.vector("ego_pose", pose, "rotation", 4))
        t_e.append(t.vector("ego_pose", pose, "translation", 3))
        r_c.append(t.vector("calibrated_sensor", calib, "rotation", 4))
        t_c.append(t.vector("calibrated_sensor", calib, "translation", 3))
        stamp = t.field("sample", s, "timestamp")
        if not isinstance(stamp, int):
            raise input_error(f"expected an integer (microseconds), got {stamp!r}", t.file("sample"),
                              f"sample {s['token']!r}", "timestamp")
        stamps.append(stamp)
    R_e = quaternion_to_matrix(np.array(r_e, float))          # ego -> global   [n, 3, 3]
    T_e = np.array(t_e, float)                                # [n, 3]
    R_c = quaternion_to_matrix(np.array(r_c, float))          # lidar -> ego    [n, 3, 3]
    T_c = np.array(t_c, float)
    R_l = R_e @ R_c                                           # lidar -> global
    T_l = np.einsum("nij,nj->ni", R_e, T_c) + T_e
    R_f, T_f = (R_e, T_e) if frame == Frame.EGO else (R_l, T_l)
    return _ScenePoses(samples=samples, stamps=stamps, R_e=R_e, T_e=T_e, R_c=R_c, T_c=T_c, R_l=R_l, T_l=T_l,
                       R_f=R_f, T_f=T_f, forward=R_e[:, :, 0], ts=np.array(stamps, dtype=np.float64) * 1e-6)


@dataclass(frozen=True)
class _SceneAnnotations:
    """A scene's annotations as arrays in keyframe order (so a window of keyframes is a slice):
    keyframe ``k`` [A], ``instance`` [A], global ``centres`` [A, 3] and length ``axes`` [A, 3],
    ``lengths``/``widths`` [A], point counts (None without), ``bounds[k]``: first row of keyframe k."""

    k: list[int]
    instance: list[str]
    centres: np.ndarray
    axes: np.ndarray
    lengths: list[float]
    widths: list[float]
    lidar_pts: list[int] | None
    radar_pts: list[int] | None
    bounds: list[int]

    @property
    def has_counts(self) -> bool:
        return self.lidar_pts is not None and self.radar_pts is not None


def _scene_annotations(t: _Tables, samples: list[dict[str, Any]], anns: Annotations,
                       category_of_instance: dict[str, str]) -> _SceneAnnotations:
    """Collect and check the annotations of every keyframe of a scene (``anns``: the table's columns;
    each check names the first record of the scene, keyframe by keyframe in file order, that fails it)."""
    file = t.file("sample_annotation")
    rows_of_k: list[np.ndarray] = []
    for s in samples:
        rows = anns.rows_of(s["token"])
        seen: set[int] = set()
        for j, inst in zip(rows.tolist(), anns.instance[rows].tolist()):
            if inst < 0:
                raise input_error("missing field", file, f"sample_annotation {anns.token(j)!r}", "instance_token")
            name = anns.instance_tokens[inst]
            if inst in seen:
                raise input_error(f"instance {name!r} is annotated twice in sample {s['token']!r}",
                                  file, f"sample_annotation {anns.token(j)!r}", "instance_token")
            seen.add(inst)
            if name not in category_of_instance:
                raise input_error(f"refers to {name!r}, which is not in instance.json", file,
                                  f"sample_annotation {anns.token(j)!r}", "instance_token")
        rows_of_k.append(rows)
    idx = np.concatenate(rows_of_k) if rows_of_k else np.zeros(0, dtype=np.int64)
    ann_k = np.repeat(np.arange(len(samples)), [len(r) for r in rows_of_k]).astype(np.int64)
    sizes = anns.vector("size", idx)
    centres = anns.vector("translation", idx)
    return _SceneAnnotations(
        k=ann_k.tolist(), instance=[anns.instance_tokens[i] for i in anns.instance[idx].tolist()], centres=centres,
        axes=quaternion_to_matrix(anns.vector("rotation", idx))[:, :, 0],
        lengths=sizes[:, 1].tolist(), widths=sizes[:, 0].tolist(),
        lidar_pts=anns.point_counts("num_lidar_pts", idx), radar_pts=anns.point_counts("num_radar_pts", idx),
        bounds=np.searchsorted(ann_k, np.arange(len(samples) + 1)).tolist())


def _ego_future(ps: _ScenePoses, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(future [HORIZON, 3] (x, y, yaw) in F_k, 0 past the scene's end; valid [HORIZON])."""
    steps = np.arange(1, HORIZON + 1)
    valid = k + steps < ps.n
    idx = np.minimum(k + steps, ps.n - 1)
    fut = np.column_stack([ps.in_frame(k, ps.T_f[idx])[:, :2], ps.heading(k, ps.forward[idx])])
    fut[~valid] = 0.0
    return fut, valid


def _command(ps: _ScenePoses, k: int, valid: np.ndarray) -> str:
    """From the last valid future LIDAR_TOP origin in the current LIDAR_TOP frame (x right, +-2 m)."""
    if not valid.any():
        return "straight"
    last = k + int(np.flatnonzero(valid)[-1]) + 1
    x_lat = float(((ps.T_l[last] - ps.T_l[k]) @ ps.R_l[k])[0])
    if x_lat >= COMMAND_THRESHOLD_M:
        return "right"
    if x_lat <= -COMMAND_THRESHOLD_M:
        return "left"
    return "straight"


#: LIDAR_TOP sweeps before a scene's first keyframe that the ego status may use (velocity needs 1,
#: acceleration 2).
STATUS_SWEEPS = 2


def _sweeps_before(t: _Tables, sd: dict[str, Any], t0_us: int, frame: Frame) -> tuple[np.ndarray, np.ndarray,
                                                                                      np.ndarray]:
    """The LIDAR_TOP sweeps (non-keyframe sample_data) just before a scene's first keyframe ``sd`` (taken at
    ``t0_us``), walked back along ``prev`` (at most STATUS_SWEEPS; the walk stops at the chain's start, at a
    keyframe, which belongs to another sample, or when the records carry no ``prev``), oldest first:
    (frame origin [m, 3] and ego +x [m, 3] in global, times [m] in integer microseconds). Empty for the
    synthetic data."""
    t_f, fwd, ts = [], [], []
    cur, after = sd, t0_us
    while len(ts) < STATUS_SWEEPS and cur.get("prev", "") != "":
        rec = t.ref("sample_data", cur, "prev", "sample_data")
        if t.field("sample_data", rec, "is_key_frame"):
            break
        calib = t.ref("sample_data", rec, "calibrated_sensor_token", "calibrated_sensor")
        channel = t.field("sensor", t.ref("calibrated_sensor", calib, "sensor_token", "sensor"), "channel")
        if channel != LIDAR_CHANNEL:
            raise input_error(f"the prev chain of a {LIDAR_CHANNEL} sample_data leads to a {channel} record",
                              t.file("sample_data"), f"sample_data {cur['token']!r}", "prev")
        stamp = t.field("sample_data", rec, "timestamp")
        if not isinstance(stamp, int) or isinstance(stamp, bool) or stamp >= after:
            raise input_error(f"expected an integer (microseconds) before {after}, got {stamp!r}",
                              t.file("sample_data"), f"sample_data {rec['token']!r}", "timestamp")
        pose = t.ref("sample_data", rec, "ego_pose_token", "ego_pose")
        r_e = quaternion_to_matrix(np.array(t.vector("ego_pose", pose, "rotation", 4), float))
        t_e = np.array(t.vector("ego_pose", pose, "translation", 3), float)
        if frame == Frame.EGO:
            t_f.append(t_e)
        else:
            t_f.append(r_e @ np.array(t.vector("calibrated_sensor", calib, "translation", 3), float) + t_e)
        fwd.append(r_e[:, 0])
        ts.append(stamp)
        cur, after = rec, stamp
    return (np.array(t_f[::-1], float).reshape(-1, 3), np.array(fwd[::-1], float).reshape(-1, 3),
            np.array(ts[::-1], dtype=np.int64))


def _ego_past(ps: _ScenePoses, k: int) -> np.ndarray:
    """[2, 2] positions of the frame origin at keyframes t-2 and t-1 in F_k; [0, 0] for a keyframe
    before the scene's first (``ego_past_valid`` false; nothing extrapolated)."""
    past = np.zeros((2, 2))
    for row, j in ((0, k - 2), (1, k - 1)):
        if j >= 0:
            past[row] = ps.pos(k, j)
    return past


def _ego_status(t: _Tables, ps: _ScenePoses, k: int,
                sweeps: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """((vx, vy, ax, ay, yaw_rate) in F_k, available [5]) from time t and earlier only.

    The poses known at keyframe k are the scene's keyframes 0..k, preceded by ``sweeps`` (the LIDAR_TOP
    sweeps before keyframe 0, :func:`_sweeps_before`). Velocity and yaw rate: backward difference of the
    last two; acceleration: second difference of the last three (non-uniform steps). A value with too
    few known poses is 0 and flagged unavailable."""
    if k >= 1 and ps.ts[k] - ps.ts[k - 1] <= 0:
        dt = ps.ts[k] - ps.ts[k - 1]
        raise input_error(f"timestamps do not increase along the scene ({dt * 1e6:.0f} us)",
                          t.file("sample"), f"sample {ps.samples[k]['token']!r}", "timestamp")
    s_pos, s_fwd, s_ts = sweeps
    pos = np.concatenate([s_pos, ps.T_f[:k + 1]])[-3:]      # the last (up to) three known poses
    fwd = np.concatenate([s_fwd, ps.forward[:k + 1]])[-3:]
    # time differences from the integer microseconds: as seconds since 1970 a float keeps ~0.2 us
    us = np.concatenate([s_ts, np.array(ps.stamps[:k + 1], dtype=np.int64)])[-3:]
    ts = (us - us[-1]) * 1e-6
    xy = ps.in_frame(k, pos)[:, :2]
    out, avail = np.zeros(5), np.zeros(5, dtype=bool)
    if len(ts) >= 2:
        dt = ts[-1] - ts[-2]
        out[0:2] = (xy[-1] - xy[-2]) / dt
        h = ps.heading(k, fwd[-2:])
        out[4] = float(wrap_angle(h[1] - h[0]) / dt)
        avail[[0, 1, 4]] = True
    if len(ts) >= 3:
        d1, d2 = ts[-2] - ts[-3], ts[-1] - ts[-2]
        out[2:4] = ((xy[-1] - xy[-2]) / d2 - (xy[-2] - xy[-3]) / d1) / ((d1 + d2) / 2)
        avail[2:4] = True
    return out, avail


def _agents(ps: _ScenePoses, an: _SceneAnnotations, category_of_instance: dict[str, str], k: int,
            decimals: int | None) -> list[dict[str, Any]]:
    """The agents annotated in the window k .. k+HORIZON, each with its present and future poses in F_k."""
    agents: list[dict[str, Any]] = []
    lo, hi = an.bounds[k], an.bounds[min(k + HORIZON + 1, ps.n)]
    if hi <= lo:
        return agents
    a_pose = np.empty((hi - lo, 3))
    a_pose[:, :2] = ps.in_frame(k, an.centres[lo:hi])[:, :2]
    a_pose[:, 2] = ps.heading(k, an.axes[lo:hi])
    counts = an.has_counts
    slot: dict[str, dict[str, Any]] = {}
    for i, row, inst, kk in zip(range(lo, hi), _round(a_pose, decimals), an.instance[lo:hi], an.k[lo:hi]):
        entry = slot.get(inst)
        if entry is None:
            entry = {"instance": inst, "category": category_of_instance[inst],
                     "length_m": an.lengths[i], "width_m": an.widths[i],
                     "present": None, "future": [None] * HORIZON}
            if counts:
                entry["num_lidar_pts"] = [None] * (HORIZON + 1)
                entry["num_radar_pts"] = [None] * (HORIZON + 1)
            slot[inst] = entry
            agents.append(entry)
        if kk == k:
            entry["present"] = row
        else:
            entry["future"][kk - k - 1] = row
        if counts:  # index 0: the current keyframe, then each future keyframe
            entry["num_lidar_pts"][kk - k] = an.lidar_pts[i]
            entry["num_radar_pts"][kk - k] = an.radar_pts[i]
    return agents


def _scene_groundtruth(t: _Tables, scene: dict[str, Any], lidar_sd: dict[str, dict[str, Any]],
                       anns_of_sample: dict[str, list[dict[str, Any]]], category_of_instance: dict[str, str],
                       frame: Frame, decimals: int | None, scene_map: tuple | None = None,
                       descriptions: bool = False) -> list[dict[str, Any]]:
    """The ground-truth sample records of one scene (see the module docstring for each field)."""
    samples = _scene_samples(t, scene)
    scene_name = t.field("scene", scene, "name")
    ps = _scene_poses(t, samples, lidar_sd, frame)
    an = _scene_annotations(t, samples, anns_of_sample, category_of_instance)
    sweeps = _sweeps_before(t, lidar_sd[samples[0]["token"]], ps.stamps[0], frame)
    status = [_ego_status(t, ps, k, sweeps) for k in range(ps.n)]
    out = []
    for k, s in enumerate(samples):
        fut, valid = _ego_future(ps, k)
        calib_yaw = float(np.arctan2(ps.R_c[k][1, 0], ps.R_c[k][0, 0]))
        extra: dict[str, Any] = {}
        if descriptions and isinstance(scene.get("description"), str):  # night / rain slices (openloop/slices.py)
            extra["scene_description"] = scene["description"]
        if scene_map is not None:
            extra["map"] = _sample_map(scene_map, ps.T_e[k], ps.R_e[k], frame, (ps.T_c[k, 0], ps.T_c[k, 1], calib_yaw),
                                       decimals)
        out.append({
            "token": s["token"], "scene": scene_name, "timestamp_us": ps.stamps[k],
            "lidar_to_ego": {"x": float(ps.T_c[k, 0]), "y": float(ps.T_c[k, 1]), "yaw": calib_yaw},
            "command": _command(ps, k, valid),
            "ego_future": _round(fut, decimals), "ego_future_valid": valid.tolist(),
            "ego_past": _round(_ego_past(ps, k), decimals), "ego_past_valid": [k >= 2, k >= 1],
            "ego_status": dict(zip(STATUS_KEYS, _round(status[k][0], decimals))),
            "ego_status_valid": dict(zip(STATUS_KEYS, status[k][1].tolist())),
            "agents": _agents(ps, an, category_of_instance, k, decimals),
        } | extra)
    return out


#: rad: a smaller offset is not written (it moves no point of the +-60 m patch by 1e-10 m, far below the
#: 1e-6 m grid of the stored unions); a pose without pitch or roll gives exactly 0
YAW_OFFSET_MIN_RAD = 1e-12


def pyquaternion_yaw_offset(r_e: np.ndarray) -> float:
    """Rad: the patch angle of OmniDrive's drivable mask minus the heading ``gt build`` cuts the map at,
    for an ego -> global rotation matrix ``r_e`` [3, 3].

    OmniDrive (``evaluation/planning_utils.py`` ``get_drivable_area``) takes
    ``Quaternion(matrix=R).yaw_pitch_roll[0]`` (pyquaternion: atan2(2 (w z - x y), 1 - 2 (y^2 + z^2)) =
    atan2(-R[0, 1], R[0, 0])); the heading of the rotated x axis is atan2(R[1, 0], R[0, 0]). They agree
    when the rotation is about z alone and otherwise differ by a second-order term in pitch and roll
    (-pitch x roll at yaw 0; sin y cos y (pitch^2 - roll^2) / 2 - cos^2 y pitch roll at yaw y). In [-pi, pi] (unchanged
    when already there).
    """
    return math.remainder(float(np.arctan2(-r_e[0, 1], r_e[0, 0]) - np.arctan2(r_e[1, 0], r_e[0, 0])), 2 * math.pi)


def _sample_map(scene_map: tuple, t_e: np.ndarray, r_e: np.ndarray, frame: Frame, l2e: tuple,
                decimals: int | None) -> dict[str, Any]:
    """The map layers around one keyframe's ego pose (:func:`vdrive_eval.io.nuscenes_map.sample_map`),
    moved into ``frame``. The patch angle is the ego pose's yaw (the heading of its rotated x axis); where
    pyquaternion's yaw of the rotation differs from it (:func:`pyquaternion_yaw_offset`), the difference is
    written as ``pyquaternion_yaw_offset_rad``."""
    from vdrive_eval.geometry.frames import inverse, transform_points  # noqa: PLC0415
    from vdrive_eval.io.groundtruth import YAW_OFFSET_KEY  # noqa: PLC0415
    from vdrive_eval.io.nuscenes_map import sample_map  # noqa: PLC0415

    nmap, location, fallback = scene_map
    yaw = float(np.arctan2(r_e[1, 0], r_e[0, 0]))
    m = sample_map(nmap, location, float(t_e[0]), float(t_e[1]), yaw, fallback, (float(r_e[0, 0]), float(r_e[1, 0])))
    offset = pyquaternion_yaw_offset(r_e)
    if abs(offset) > YAW_OFFSET_MIN_RAD:
        m[YAW_OFFSET_KEY] = offset  # an angle: full precision whatever ``decimals``
    to_frame = None if frame == Frame.EGO else inverse(*l2e)

    def move(pts: list) -> list:
        a = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if to_frame is not None:
            a = transform_points(a, *to_frame)
        return _round(a, decimals)

    for layer in ("drivable_area", "drivable_area_parts", "intersections"):
        if layer in m:
            m[layer] = [[move(r) for r in poly] for poly in m[layer]]
    for layer in ("road_boundary", "lane_divider", "road_divider"):
        m[layer] = [move(ln) for ln in m[layer]]
    for lane in m["lanes"]:
        lane["polygons"] = [[move(r) for r in poly] for poly in lane["polygons"]]
        lane["centerline"] = [move(p) for p in lane["centerline"]]
    return m


def _scene_maps(root: Path, folder: Path, scenes: list[dict[str, Any]]) -> dict[str, tuple]:
    """scene token -> (map, location) when the dataroot has ``maps/expansion``; else {} (no map layers)."""
    from vdrive_eval.io.nuscenes_map import has_map_expansion, load_map  # noqa: PLC0415

    if not has_map_expansion(root):
        return {}
    log_path = folder / "log.json"
    if not log_path.exists():
        raise input_error("the dataroot has maps/expansion but no log.json to name each scene's location", log_path)
    logs = read_json(log_path)
    if not isinstance(logs, list):
        raise input_error("expected a JSON list of records", log_path)
    location_of = {r.get("token"): r.get("location") for r in logs if isinstance(r, dict)}
    from vdrive_eval.io.nuscenes_map import FALLBACK_LOCATION, map_path  # noqa: PLC0415

    # BEV-Planner's substitute patch for samples whose patch has no map vector (when the map is here)
    fallback = load_map(root, FALLBACK_LOCATION) if map_path(root, FALLBACK_LOCATION).exists() else None
    out = {}
    for sc in scenes:
        loc = location_of.get(sc.get("log_token"))
        if not isinstance(loc, str):
            raise input_error(f"refers to {sc.get('log_token')!r}, which is not a log with a location", folder / "scene.json",
                              f"scene {sc.get('token')!r}", "log_token")
        out[sc["token"]] = (load_map(root, loc), loc, fallback)
    return out


@dataclass(frozen=True)
class _Build:
    """What is read and checked before the first scene is built: the tables, the selected scenes, the
    keyframe LIDAR_TOP record of each sample, each instance's category and each scene's map."""

    t: _Tables
    version: str
    split: str
    frame: Frame
    scenes: list[dict[str, Any]]
    lidar_sd: dict[str, dict[str, Any]]
    category_of_instance: dict[str, str]
    maps: dict[str, tuple]
    #: write each scene's ``description`` as ``scene_description`` in its sample records
    descriptions: bool = False


def _prepare(dataroot: str | os.PathLike, version: str, split: str, frame: Frame | str,
             descriptions: bool = False) -> _Build:
    try:
        frame = Frame(frame)
    except ValueError:
        raise input_error(f"unknown frame {frame!r}; expected ego or lidar_top", field="frame") from None
    wanted = scene_filter(split)
    root = Path(dataroot)
    if not root.is_dir():
        raise input_error("dataroot folder not found", root)
    folder = root / version
    if not folder.is_dir():
        present = sorted(p.name for p in root.iterdir() if p.is_dir() and (p / "scene.json").exists())
        raise input_error(f"version folder not found (versions here: {', '.join(present) or 'none'})", folder)
    t = _Tables(folder)
    lidar_sd = _lidar_keyframes(t)
    t.annotations.check_sample_refs()  # every annotation's sample_token is a sample
    category_of_instance = {}
    for inst in t.rows["instance"]:
        category_of_instance[inst["token"]] = t.field(
            "category", t.ref("instance", inst, "category_token", "category"), "name")
    scenes = [sc for sc in t.rows["scene"] if wanted is None or t.field("scene", sc, "name") in wanted]
    if not scenes:
        raise input_error(f"split {split!r} selects none of the {len(t.rows['scene'])} scenes in scene.json",
                          t.file("scene"), field="name")
    return _Build(t=t, version=version, split=split, frame=frame, scenes=scenes, lidar_sd=lidar_sd,
                  category_of_instance=category_of_instance, maps=_scene_maps(root, folder, scenes),
                  descriptions=descriptions)


def _iter_samples(b: _Build, decimals: int | None, progress: bool = False, jobs: int = 1,
                  finish: Callable[[list[dict[str, Any]]], list] | None = None) -> Iterator[Any]:
    """The ground-truth sample records, scene by scene (only a few scenes' records exist at a time);
    ``finish``: what each scene's records are turned into where they are built (their JSON lines, their
    compact-form chunk), given instead of the records.

    ``jobs`` > 1: the scenes are built (and finished) by that many forked worker processes and handed
    back in scene order, so the records (and the bytes written from them) are the same for every
    ``jobs``; the first error in scene order is raised, as with one process. Where ``fork`` is not
    available the scenes are built here."""
    scenes = _scenes_built(b, decimals, jobs, finish)
    if progress:
        from rich.progress import Progress

        with Progress(transient=True) as bar:
            task = bar.add_task("ground truth", total=len(b.scenes))
            for records in scenes:
                yield from records
                bar.advance(task)
    else:
        for records in scenes:
            yield from records


#: the build the forked workers read (set in the parent just before the pool forks)
_WORKER_BUILD: tuple | None = None


def _worker_scene(i: int) -> list[Any]:
    b, decimals, finish = _WORKER_BUILD  # type: ignore[misc]
    return _one_scene(b, b.scenes[i], decimals, finish)


def _one_scene(b: _Build, sc: dict[str, Any], decimals: int | None,
               finish: Callable[[list[dict[str, Any]]], list] | None = None) -> list[Any]:
    records = _scene_groundtruth(b.t, sc, b.lidar_sd, b.t.annotations, b.category_of_instance, b.frame, decimals,
                                 b.maps.get(sc["token"]), b.descriptions)
    return records if finish is None else finish(records)


def _scenes_built(b: _Build, decimals: int | None, jobs: int,
                  finish: Callable[[list[dict[str, Any]]], list] | None = None) -> Iterator[list[Any]]:
    """Each scene's records (or ``finish`` of them) in scene order, built here or by ``jobs`` forked
    workers (``finish`` runs in the worker: it is inherited by the fork, never pickled)."""
    import multiprocessing  # noqa: PLC0415

    jobs = min(max(1, int(jobs)), len(b.scenes))
    if jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        for sc in b.scenes:
            yield _one_scene(b, sc, decimals, finish)
        return
    global _WORKER_BUILD
    _WORKER_BUILD = (b, decimals, finish)
    try:
        with multiprocessing.get_context("fork").Pool(jobs) as pool:
            # in scene order; the workers run ahead of the writer only as far as it lags (it only writes bytes)
            yield from pool.imap(_worker_scene, range(len(b.scenes)), chunksize=1)
    finally:
        _WORKER_BUILD = None


def _lidar_x(b: _Build) -> list[float]:
    """``lidar_to_ego.x`` of every sample in output order, read without building the samples (the
    header's footprint offset is their mean, and a streamed file starts with the header)."""
    t, xs = b.t, []
    for sc in b.scenes:
        for s in _scene_samples(t, sc):
            sd = b.lidar_sd.get(s["token"])
            if sd is None:
                raise input_error(f"no keyframe {LIDAR_CHANNEL} sample_data refers to this sample",
                                  t.file("sample"), f"sample {s['token']!r}")
            calib = t.ref("sample_data", sd, "calibrated_sensor_token", "calibrated_sensor")
            xs.append(float(t.vector("calibrated_sensor", calib, "translation", 3)[0]))
    return xs


def _footprint_offset(frame: Frame, lidar_x: list[float]) -> float:
    """The header's footprint offset: in ``ego``, the LIDAR_TOP one plus the mean lidar x position."""
    if frame == Frame.EGO:
        return round(LIDAR_FOOTPRINT_OFFSET_M + float(np.mean(lidar_x)), 3)
    return LIDAR_FOOTPRINT_OFFSET_M


def _header(b: _Build, offset: float) -> dict[str, Any]:
    return {"format": GT_FORMAT, "version": GT_VERSION, "frame": b.frame.value, "dt_s": DT_S, "horizon": HORIZON,
            "ego": {"length_m": EGO_LENGTH_M, "width_m": EGO_WIDTH_M, "footprint_offset_m": offset},
            "source": {"nuscenes_version": b.version, "split": b.split}}


def build_groundtruth(dataroot: str | os.PathLike, version: str, split: str = "all", frame: Frame | str = "ego",
                      progress: bool = False, decimals: int | None = None,
                      scene_descriptions: bool = False) -> dict[str, Any]:
    """The ground-truth dict (format ``vdrive-eval/groundtruth``) of the scenes of ``split``.

    ``split``: ``all`` or an official split name (:mod:`vdrive_eval.io.splits`); ``frame``: ``ego`` or
    ``lidar_top``; ``decimals``: round every position, heading and status value (None: full
    precision); ``scene_descriptions``: also write each scene's ``description`` into its sample
    records as ``scene_description`` (what the night and rain slices read). Raises InputError for a missing folder or table, a broken token reference, an unknown
    split or frame, or a split that selects no scene of the tables. :func:`write_groundtruth_file`
    writes the same ground truth to a file without holding it whole.
    """
    with collector_paused():  # see write_groundtruth_file
        b = _prepare(dataroot, version, split, frame, scene_descriptions)
        samples = list(_iter_samples(b, decimals, progress))
        offset = _footprint_offset(b.frame, [s["lidar_to_ego"]["x"] for s in samples])
        return _header(b, offset) | {"samples": samples}


def write_groundtruth_file(dataroot: str | os.PathLike, version: str, out: str | os.PathLike, split: str = "all",
                           frame: Frame | str = "ego", decimals: int | None = None, progress: bool = False,
                           scene_descriptions: bool = False, jobs: int = 1):
    """Build the ground truth of ``split`` (as :func:`build_groundtruth`) and write it to ``out``: JSON
    (the bytes of :func:`write_groundtruth`), or the compact form when ``out`` ends in ``.npz`` (the
    file :func:`vdrive_eval.io.groundtruth.save_groundtruth_npz` writes), one scene at a time
    (:mod:`vdrive_eval.io.nuscenes_stream`), atomically; ``jobs``: scenes built by that many worker
    processes (the same bytes for every ``jobs``). Returns the counts written
    (:class:`vdrive_eval.io.nuscenes_stream.Counts`)."""
    from vdrive_eval.io import nuscenes_stream  # noqa: PLC0415

    # The cyclic garbage collector stays off (in the workers too, which inherit it): the records hold no
    # cycles, and with the tables' millions of objects alive each of its full passes (one every few scenes)
    # walked them all, a fifth of the CPU time at trainval size.
    with collector_paused():
        b = _prepare(dataroot, version, split, frame, scene_descriptions)
        try:
            offset = _footprint_offset(b.frame, _lidar_x(b)) if b.frame == Frame.EGO else LIDAR_FOOTPRINT_OFFSET_M
        except InputError as exc:
            for _ in _iter_samples(b, decimals):  # the first error in scene order, the one build_groundtruth raises
                pass
            raise exc
        head = _header(b, offset)
        if Path(out).suffix != ".npz":  # each sample's line encoded where it is built
            lines = _iter_samples(b, decimals, progress, jobs, lambda recs: [nuscenes_stream.sample_line(s) for s in recs])
            return nuscenes_stream.write_json(out, head, lines)

        def whole() -> dict[str, Any]:
            return head | {"samples": list(_iter_samples(b, decimals))}

        if jobs <= 1:
            return nuscenes_stream.write_npz(out, head, _iter_samples(b, decimals, progress), whole=whole)
        # each scene converted by its worker (one chunk per scene: any cut gives the same file)
        chunks = _iter_samples(b, decimals, progress, jobs,
                               lambda recs: [nuscenes_stream.chunk_or_error(head, recs, str(out))])
        return nuscenes_stream.write_npz_chunks(out, head, chunks, whole)


def groundtruth_text(gt: dict[str, Any]) -> str:
    """Strict JSON text of a ground-truth dict, one sample per line (compact and diff-friendly)."""
    head = {k: v for k, v in gt.items() if k != "samples"}
    head_text = json.dumps(head, separators=(",", ":"), allow_nan=False)
    lines = [json.dumps(s, separators=(",", ":"), allow_nan=False) for s in gt.get("samples", [])]
    return head_text[:-1] + ',"samples":[\n' + ",\n".join(lines) + "\n]}\n"


def write_groundtruth(gt: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write ``gt`` atomically as strict JSON (see :func:`groundtruth_text`)."""
    return write_text_atomic(path, groundtruth_text(gt))
