"""The compact ground truth (``vdrive-eval/groundtruth+npz``, ``vdrive-eval gt pack``): a numpy archive of
the arrays of :class:`~vdrive_eval.io.gt_model.GroundTruth` and the sample records (JSON, maps as their
text), written atomically by :func:`save_groundtruth_npz` and read and checked as strictly as the JSON
file by :func:`load_groundtruth_npz` (never unpickled: :func:`vdrive_eval.io.files.read_npz`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from vdrive_eval.errors import input_error
from vdrive_eval.io.files import require_file
from vdrive_eval.io.gt_fields import _num, check_ego_fields, ego_fields_plain
from vdrive_eval.io.gt_model import (
    GT_FORMAT, GT_VERSION, GT_VERSIONS, GroundTruth, MapText, _compact_json, record_map, shared_strings,
)
from vdrive_eval.io.gt_npz_records import (
    MAP_PLACEHOLDER, decode_strings, npz_json, records_layout1, records_layout2, split_maps,
)
from vdrive_eval.types import COMMANDS


_ARRAYS = ("tokens", "scenes", "commands", "timestamps_us", "lidar_to_ego", "ego_future", "ego_future_valid",
           "footprint_offset_m", "agent_sample", "agent_category", "agent_instance", "agent_size",
           "agent_present", "agent_future")

#: The archive's layout (``header.layout``; a file without it is layout 1, still read). Layout 2 keeps
#: each sample's map text apart from its record (``maps``: the texts one after the other, ``map_ends``:
#: where each sample's ends; its record holds ``"map":0`` in its place), so a cached run neither parses
#: nor re-encodes the maps' numbers to split them from the records; and it stores the agents' category
#: names and instance tokens, which repeat over the agents, as codes into their distinct values
#: (``agent_category_names`` + ``agent_category_codes``, the names in order of first appearance):
#: 4-byte codes, not a 4-byte-a-character fixed-width string per agent (at 20,000 samples of version 3,
#: 236 of layout 1's 591 MB).
NPZ_LAYOUT = 2
#: the string arrays stored as codes into their distinct values (layout 2)
_CODED = ("agent_category", "agent_instance")
def member_names(counted: bool) -> list[str]:
    """The arrays of a layout-2 archive after ``header`` and ``records``, in the order they are written
    (``counted``: with the agents' point counts)."""
    out = ["maps", "map_ends"]
    for k in _ARRAYS:
        out += [k + "_names", k + "_codes"] if k in _CODED else [k]
    return out + (["agent_lidar_pts", "agent_radar_pts"] if counted else [])


def npz_header(frame: str, dt_s: float, horizon: int, length_m: float, width_m: float, version: int) -> dict:
    """The ``header`` member's object (``version`` is the ground truth's own, kept as ``source_version``)."""
    return {"format": GT_FORMAT + "+npz", "version": GT_VERSION, "layout": NPZ_LAYOUT, "source_version": version,
            "frame": frame, "dt_s": dt_s, "horizon": horizon, "ego_length_m": length_m, "ego_width_m": width_m}


def record_parts(s: dict[str, Any], version: int) -> tuple[bytes, bytes]:
    """A sample record as layout 2 stores it: (its JSON without the agents, its map's text or b"").
    From version 2 on, a map (an object, or the :class:`MapText` it is kept as) is written apart and
    the record holds ``"map":0`` in its place; before, maps are not read, and a ``map`` key is an
    extra key written with the record."""
    m = s.get("map")
    if version >= 2 and m is not None:
        text = m if type(m) is MapText else _compact_json(m)
        rec = {k: MAP_PLACEHOLDER if k == "map" else v for k, v in s.items() if k != "agents"}
        return _record_bytes(rec), text.encode("utf-8")
    rec = {k: record_map(s) if type(v) is MapText else v for k, v in s.items() if k != "agents"}
    return _record_bytes(rec), b""


def _record_bytes(rec: dict[str, Any]) -> bytes:
    """A record's compact JSON: orjson's (UTF-8, each float its shortest exact form), or the standard
    library's for what orjson does not write (an integer beyond 64 bits) or where it is not installed."""
    from vdrive_eval.io.json_fast import orjson_dumps  # noqa: PLC0415

    if orjson_dumps is not None:
        try:
            return orjson_dumps(rec)
        except TypeError:
            pass
    return json.dumps(rec, separators=(",", ":")).encode("utf-8")


class StringCoder:
    """Codes of a string array into its distinct values, numbered in order of first appearance (over
    every array given to :meth:`codes`, in turn: the chunks of one column give the codes of the whole)."""

    def __init__(self) -> None:
        self.index: dict[str, int] = {}

    def codes(self, arr: Any) -> np.ndarray:
        index = self.index
        values = arr.tolist() if isinstance(arr, np.ndarray) else list(arr)
        for v in dict.fromkeys(values):  # the distinct values, in order of first appearance
            if v not in index:
                index[v] = len(index)
        return np.fromiter(map(index.__getitem__, values), dtype=np.int32, count=len(values))

    def names(self) -> np.ndarray:
        """The distinct values as a fixed-width string array (what ``np.savez`` makes of their list)."""
        return np.array(list(self.index), dtype=str) if self.index else np.array([], dtype="<U1")


def save_groundtruth_npz(gt: GroundTruth, path: str | Path) -> Path:
    """Write the compact binary form (``.npz``, layout :data:`NPZ_LAYOUT`) of a validated ground truth,
    atomically.

    It holds the arrays plus the sample records without their agents (JSON) and their maps (JSON, apart),
    uncompressed, and loads an order of magnitude faster than the JSON interchange file.
    """
    from vdrive_eval.io.files import write_bytes_atomic  # noqa: PLC0415

    header = npz_header(gt.frame, gt.dt_s, gt.horizon, gt.ego_length_m, gt.ego_width_m, gt.version)
    # the records as UTF-8 bytes: a numpy string array would take 4 bytes a character
    recs, maps = zip(*(record_parts(s, gt.version) for s in gt.samples)) if gt.samples else ((), ())
    arrays: dict[str, Any] = {"records": np.frombuffer(_json_list(recs), dtype=np.uint8),
                              "maps": np.frombuffer(b"".join(maps), dtype=np.uint8),
                              "map_ends": np.cumsum([len(m) for m in maps], dtype=np.int64)}
    del recs, maps
    for k in _ARRAYS:
        if k in _CODED:
            coder = StringCoder()
            codes = coder.codes(getattr(gt, k))
            arrays[k + "_names"], arrays[k + "_codes"] = coder.names(), codes
        elif k in ("tokens", "scenes", "commands"):
            arrays[k] = _AsStr(np.asarray(getattr(gt, k)))  # converted as np.savez reaches it
        else:
            arrays[k] = np.asarray(getattr(gt, k))
    if gt.has_point_counts:
        arrays["agent_lidar_pts"] = gt.agent_lidar_pts
        arrays["agent_radar_pts"] = gt.agent_radar_pts
    # stored, not deflated: inflating was a third of the load time, and the disk is cheaper than the CPU;
    # written straight into the temporary file (the bytes np.savez gives a BytesIO), not held in memory
    return write_bytes_atomic(path, lambda fh: np.savez(fh, header=np.array(json.dumps(header)), **arrays))


def _json_list(items: Any) -> bytes:
    """The JSON list of items that are each the JSON text (bytes) of one value, compact."""
    return b"[" + b",".join(items) + b"]"


class _AsStr:
    """An object array that ``np.asanyarray`` turns into its fixed-width string copy only when asked
    (``np.savez`` converts and writes its members one by one, so the copies are never all alive)."""

    def __init__(self, a: np.ndarray) -> None:
        self.a = a

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = self.a.astype(str)
        return out if dtype is None else out.astype(dtype)


def _load_npz(path: Path) -> GroundTruth:
    from vdrive_eval.io.files import read_npz  # noqa: PLC0415

    # archive-level checks (zip, sizes, object arrays) in read_npz; field checks in _check_npz
    plain = tuple(k for k in _ARRAYS if k not in _CODED)
    coded = tuple(k + e for k in _CODED for e in ("_names", "_codes"))
    z = read_npz(path, ("header", "records") + plain, ("maps", "map_ends") + coded + _CODED
                 + ("agent_lidar_pts", "agent_radar_pts"),
                 what="a vdrive-eval compact ground-truth file (vdrive-eval gt pack)")
    header = npz_json(z.pop("header"), path, "header")
    if not isinstance(header, dict):
        raise input_error("expected a JSON object", path, field="header")
    if header.get("format") != GT_FORMAT + "+npz" or header.get("version") not in GT_VERSIONS:
        raise input_error(f"format {header.get('format')!r} v{header.get('version')} is not supported", path, field="format")
    layout = header.get("layout", 1)
    if type(layout) is not int or layout not in (1, NPZ_LAYOUT):
        raise input_error(f"layout {layout!r} is not supported (1 or {NPZ_LAYOUT})", path, field="header.layout")
    for k in (("maps", "map_ends") + coded if layout == 2 else _CODED):
        if k not in z:
            raise input_error(f"not a vdrive-eval compact ground-truth file of layout {layout}: it has no array {k!r}",
                              path)
    version = header.get("source_version", header.get("version"))
    if layout == 1:
        # one record at a time, each map parsed and kept as its text: never all the records' nested lists at once
        records, maps, map_error = records_layout1(z.pop("records"), path, version if version in GT_VERSIONS else 1)
    else:
        records, maps, map_error = records_layout2(z.pop("records"), path), [], None
        map_text, map_ends = z.pop("maps"), z.pop("map_ends")
        strings = {k: (z.pop(k + "_names"), z.pop(k + "_codes")) for k in _CODED}
    arrays = z
    _check_npz(header, records, arrays, path)
    if layout == 2:
        for k, (names, codes) in strings.items():
            arrays[k] = decode_strings(names, codes, len(arrays["agent_sample"]), path, k)
        if version >= 2:
            maps, map_error = split_maps(records, map_text, map_ends, path, version)
        elif map_ends.shape != (len(records),) or map_text.size:
            raise input_error("a file of version 1 has no maps: expected none", path, field="maps")
    if map_error is not None:  # after the checks above, as when the maps were parsed after them
        raise map_error
    for k in ("tokens", "scenes", "commands"):
        arrays[k] = arrays[k].astype(object)
    if layout == 1:
        for k in _CODED:  # one object per category name, per instance token
            arrays[k] = shared_strings(arrays[k])
    version = int(version)
    return GroundTruth(source=str(path), frame=header["frame"], dt_s=header["dt_s"], horizon=header["horizon"],
                       ego_length_m=header["ego_length_m"], ego_width_m=header["ego_width_m"],
                       samples=tuple(records), version=version,
                       maps=tuple(maps) if any(m is not None for m in maps) else None, **arrays)


def _check_npz(header: dict, records: Any, a: dict[str, np.ndarray], path: Path) -> None:
    """Validate the compact form as strictly as the JSON reader: header fields, every array's dtype and
    shape, finiteness, NaN only as whole missing poses, index ranges and the records' tokens."""
    from vdrive_eval.types import FRAMES  # noqa: PLC0415

    f = str(path)
    if header.get("frame") not in FRAMES:
        raise input_error(f"unknown frame {header.get('frame')!r}, expected one of {FRAMES}", f, field="header.frame")
    for k in ("dt_s", "ego_length_m", "ego_width_m"):
        if _num(header.get(k), f, None, f"header.{k}") <= 0:
            raise input_error(f"must be positive, got {header.get(k)!r}", f, field=f"header.{k}")
    T = header.get("horizon")
    if type(T) is not int or T < 1:
        raise input_error(f"expected a positive integer, got {T!r}", f, field="header.horizon")
    if "source_version" in header and header["source_version"] not in GT_VERSIONS:
        raise input_error(f"version {header['source_version']!r} is not supported", f, field="header.source_version")
    source_version = header.get("source_version", header.get("version"))
    n, m = a["tokens"].shape[0] if a["tokens"].ndim == 1 else -1, a["agent_sample"].shape[0] if a["agent_sample"].ndim == 1 else -1
    if n < 1:
        raise input_error(f"expected a non-empty list of tokens, got shape {a['tokens'].shape}", f, field="tokens")
    spec = {  # array: (dtype kinds, shape)
        "tokens": ("U", (n,)), "scenes": ("U", (n,)), "commands": ("U", (n,)), "timestamps_us": ("iu", (n,)),
        "lidar_to_ego": ("f", (n, 3)), "ego_future": ("f", (n, T, 3)), "ego_future_valid": ("b", (n, T)),
        "footprint_offset_m": ("f", (n,)), "agent_sample": ("iu", (m,)), "agent_category": ("U", (m,)),
        "agent_instance": ("U", (m,)), "agent_size": ("f", (m, 2)), "agent_present": ("f", (m, 3)),
        "agent_future": ("f", (m, T, 3)), "agent_lidar_pts": ("iu", (m, T + 1)), "agent_radar_pts": ("iu", (m, T + 1)),
    }
    for k, (kinds, shape) in spec.items():
        if k not in a:
            continue
        if a[k].dtype.kind not in kinds or a[k].shape != shape:
            raise input_error(f"is {a[k].dtype} of shape {a[k].shape}, expected kind {kinds!r} of shape {shape}", f,
                              field=k)
    if ("agent_lidar_pts" in a) != ("agent_radar_pts" in a):
        raise input_error("has only one of agent_lidar_pts and agent_radar_pts", f)
    for k in ("lidar_to_ego", "ego_future", "footprint_offset_m", "agent_size"):
        lo = 0
        for block in _row_blocks(a[k]):
            bad = ~np.isfinite(block)
            if bad.any():
                i = lo + int(np.argwhere(bad)[0][0])
                raise input_error("holds NaN or infinite numbers", f, f"row {i}", k)
            lo += len(block)
    if not (a["agent_size"] > 0).all():
        raise input_error("box sizes must be positive", f, field="agent_size")
    from vdrive_eval.io.files import check_magnitude  # noqa: PLC0415

    for k in ("lidar_to_ego", "ego_future", "footprint_offset_m", "agent_size", "agent_present", "agent_future"):
        check_magnitude(a[k], f, None, k)
    for k in ("agent_present", "agent_future"):
        for block in _row_blocks(a[k]):  # blocks: no whole-array temporaries
            finite = np.isfinite(block)
            if (np.isinf(block).any()) or (finite.any(axis=-1) != finite.all(axis=-1)).any():
                raise input_error("a pose must be three finite numbers or all NaN (missing)", f, field=k)
    if m and (a["agent_sample"].min() < 0 or a["agent_sample"].max() >= n):
        raise input_error(f"sample index outside 0..{n - 1}", f, field="agent_sample")
    if m and (np.diff(a["agent_sample"].astype(np.int64)) < 0).any():
        raise input_error("agents must be grouped by sample in sample order", f, field="agent_sample")
    if len(set(a["tokens"].tolist())) != n or not all(a["tokens"]):
        raise input_error("tokens must be non-empty and unique", f, field="tokens")
    bad_cmd = sorted(set(a["commands"].tolist()) - set(COMMANDS))
    if bad_cmd:
        raise input_error(f"{bad_cmd[0]!r} is not one of {COMMANDS}", f, field="commands")
    for k in ("agent_lidar_pts", "agent_radar_pts"):
        if k in a and m and a[k].min() < -1:
            raise input_error("point counts must be >= 0 (-1: box absent)", f, field=k)
    if not isinstance(records, list) or len(records) != n:
        raise input_error(f"expected a list of {n} sample records", f, field="records")
    tokens = a["tokens"].tolist()
    if (all(type(r) is dict and r.get("token") == tok for r, tok in zip(records, tokens))
            and (source_version < 3 or ego_fields_plain(records))):
        return
    for i, (r, tok) in enumerate(zip(records, tokens)):  # one by one: the first error, named
        if not isinstance(r, dict) or r.get("token") != tok:
            raise input_error(f"record {i} does not belong to sample {tok!r}", f, field="records")
        if source_version >= 3:
            check_ego_fields(r, f, f"sample '{tok}'")


def _row_blocks(arr: np.ndarray, elements: int = 1 << 20):
    """Consecutive row slices (views) of ``arr`` of about ``elements`` entries each (one block when 0-d or empty)."""
    if arr.ndim == 0 or arr.shape[0] == 0:
        yield arr
        return
    step = max(1, elements // max(1, arr[:1].size))
    for lo in range(0, arr.shape[0], step):
        yield arr[lo:lo + step]


def load_groundtruth_npz(path: str | Path) -> GroundTruth:
    """Read and validate the compact ``.npz`` form (:func:`vdrive_eval.io.gt_load.load_groundtruth` reads either form)."""
    from vdrive_eval.io.json_fast import collector_paused  # noqa: PLC0415

    with collector_paused():  # what it builds holds no cycles: a fifth of the time went to walking it
        return _load_npz(require_file(Path(path), "a .npz ground truth"))
