"""The records, maps and coded strings of the compact ground truth (:mod:`vdrive_eval.io.gt_npz`), read
from the archive's members as strictly as the JSON reader reads them, for either layout: layout 2's
records, its maps' texts (``maps`` / ``map_ends``) and its ``*_names`` / ``*_codes``; layout 1's records
with their maps inside, read one record at a time. Each error names the file, the record and the field.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from vdrive_eval.errors import InputError, input_error
from vdrive_eval.io.gt_fields import parse_sample_map
from vdrive_eval.io.gt_model import MapText, _compact_json

#: what a record of layout 2 holds in place of its map (whose text is in ``maps``)
MAP_PLACEHOLDER = 0


def records_layout2(arr: np.ndarray, path: Path) -> Any:
    """Layout 2's records (small: no maps, no agents), parsed without the number hooks when
    :func:`suspect_numbers` finds nothing they would refuse (orjson refuses NaN and Infinity as they
    do); anything else, or anything the fast parse refuses, by :func:`npz_json`, which names it."""
    from vdrive_eval.io.json_fast import _orjson_loads, suspect_numbers  # noqa: PLC0415

    if arr.dtype == np.uint8 and arr.ndim == 1 and _orjson_loads is not None:
        raw = arr.tobytes()
        if not suspect_numbers(raw):
            try:
                return _orjson_loads(raw)
            except ValueError:
                pass
    return npz_json(arr, path, "records")


def decode_strings(names: np.ndarray, codes: np.ndarray, m: int, path: Path, key: str) -> np.ndarray:
    """The object array (one object per distinct value) of layout 2's ``key_names`` + ``key_codes``."""
    if names.dtype.kind != "U" or names.ndim != 1:
        raise input_error(f"is {names.dtype} of shape {names.shape}, expected kind 'U' of shape (k,)", path,
                          field=key + "_names")
    if codes.dtype.kind not in "iu" or codes.shape != (m,):
        raise input_error(f"is {codes.dtype} of shape {codes.shape}, expected kind 'iu' of shape {(m,)}", path,
                          field=key + "_codes")
    if m and (codes.min() < 0 or codes.max() >= len(names)):
        raise input_error(f"code outside 0..{len(names) - 1}", path, field=key + "_codes")
    if len(set(names.tolist())) != len(names):
        raise input_error("names must be distinct", path, field=key + "_names")
    return names.astype(object)[codes]


def split_maps(records: list, text: np.ndarray, ends: np.ndarray, path: Path, version: int
                ) -> tuple[list, Exception | None]:
    """Layout 2's maps: each record holding ``"map":0`` gets its map's text (``maps`` up to its
    ``map_ends``) as its :class:`MapText`, parsed into its SampleMap; the first map's InputError is
    given back (raised after the record checks), a wrong ``maps`` / ``map_ends`` at once. The texts are
    parsed without the strict reader's number hooks when :func:`suspect_numbers` finds nothing they
    would refuse in them; their finiteness is checked as the maps are read."""
    from vdrive_eval.io.json_fast import suspect_numbers  # noqa: PLC0415

    f, n = str(path), len(records)
    if text.dtype != np.uint8 or text.ndim != 1:
        raise input_error(f"is {text.dtype} of shape {text.shape}, expected uint8 of shape (bytes,)", f, field="maps")
    if ends.dtype.kind not in "iu" or ends.shape != (n,):
        raise input_error(f"is {ends.dtype} of shape {ends.shape}, expected kind 'iu' of shape {(n,)}", f,
                          field="map_ends")
    ends = ends.astype(np.int64)
    if n and (ends[0] < 0 or (np.diff(ends) < 0).any() or ends[-1] != text.size):
        raise input_error(f"must rise from 0 to the {text.size} bytes of 'maps'", f, field="map_ends")
    raw = text.tobytes()
    strict = suspect_numbers(raw)
    try:
        whole = raw.decode("ascii")  # compact JSON is ASCII (json.dumps escapes the rest)
    except UnicodeDecodeError as exc:
        raise input_error(f"is not ASCII JSON text: byte 0x{raw[exc.start]:02x} at offset {exc.start}", f,
                          field="maps") from None
    del raw
    starts = np.concatenate([[0], ends[:-1]]).tolist()
    maps: list = []
    error = None
    for r, lo, hi in zip(records, starts, ends.tolist()):
        rec = f"sample '{r.get('token')}'"
        held = r.get("map")
        placeholder = type(held) is int and held == MAP_PLACEHOLDER
        if held is not None and not placeholder:
            raise input_error(f"expected 0 (the map's text is in 'maps') or null, got {type(held).__name__}", f, rec,
                              "map")
        if placeholder != (hi > lo):
            raise input_error("a record holds \"map\":0 exactly when 'maps' holds its map's text", f, rec, "map")
        if hi == lo:
            maps.append(None)
            continue
        piece = whole[lo:hi]
        r["map"] = MapText(piece)
        if error is not None:
            continue
        try:
            obj = _fast_loads(piece) if not strict else None
        except (ValueError, RecursionError):
            obj = None  # parsed again the strict way, which names what is wrong as the JSON reader does
        if obj is None:
            try:
                obj = _strict_loads(piece)
            except (ValueError, RecursionError) as exc:
                error = input_error(f"malformed JSON: {exc}", f, rec, "map")
                continue
        try:
            maps.append(parse_sample_map(obj, f, rec, version))
        except InputError as exc:
            error = exc
    return maps, error


def _strict_loads(text: str) -> Any:
    """``text`` parsed with the strict reader's hooks (NaN, Infinity, overflowing and oversized numbers
    refused: :func:`vdrive_eval.io.files.read_json`'s rules)."""
    from vdrive_eval.io.files import _parse_float, _parse_int, _reject_constant  # noqa: PLC0415

    return json.loads(text, parse_constant=_reject_constant, parse_float=_parse_float, parse_int=_parse_int)


def _fast_loads(text: str) -> Any:
    """A map's text parsed (orjson when installed; it refuses NaN and Infinity as the strict reader does)."""
    from vdrive_eval.io.files import _reject_constant  # noqa: PLC0415
    from vdrive_eval.io.json_fast import _orjson_loads  # noqa: PLC0415

    return _orjson_loads(text) if _orjson_loads is not None else json.loads(text, parse_constant=_reject_constant)


def records_layout1(arr: np.ndarray, path: Path, version: int) -> tuple[Any, list, Exception | None]:
    """The ``records`` of the compact form read one record at a time: (records, their SampleMaps
    ([] before version 2), the first map's InputError or None). Each version-2+ record's map becomes
    its :class:`MapText` once parsed, so that the nested lists of all the maps never exist at once.
    Whatever the record-by-record scan does not take is read whole by :func:`npz_json` (which names
    what is wrong, or gives what :func:`_check_npz` refuses)."""
    from vdrive_eval.io.files import _parse_float, _parse_int, _reject_constant  # noqa: PLC0415

    take = _MapTaker(str(path), version)
    text = None
    if arr.dtype == np.uint8 and arr.ndim == 1:
        try:
            text = str(memoryview(np.ascontiguousarray(arr)), "utf-8")
        except UnicodeDecodeError:
            text = None  # npz_json names the byte
    if text is None:
        records = npz_json(arr, path, "records")
        return take.all(records), take.maps, take.error
    del arr
    scan = json.JSONDecoder(parse_constant=_reject_constant, parse_float=_parse_float, parse_int=_parse_int).scan_once
    ws = _JSON_WS.match
    records = []
    try:
        i = ws(text, 0).end()
        if text[i:i + 1] != "[":
            raise ValueError("not a list")
        i = ws(text, i + 1).end()
        if text[i:i + 1] == "]":
            i += 1
        else:
            while True:
                r, i = scan(text, i)
                if type(r) is not dict:
                    raise ValueError("not an object")
                records.append(take(r))
                i = ws(text, i).end()
                if text[i:i + 1] == "]":
                    i += 1
                    break
                if text[i:i + 1] != ",":
                    raise ValueError("expected , or ]")
                i = ws(text, i + 1).end()
        if ws(text, i).end() != len(text):
            raise ValueError("extra data")
    except (ValueError, StopIteration, RecursionError):
        del records
        take = _MapTaker(str(path), version)
        records = npz_json(np.frombuffer(text.encode("utf-8"), dtype=np.uint8), path, "records")
        return take.all(records), take.maps, take.error
    return records, take.maps, take.error


class _MapTaker:
    """Parses each record's map (version 2 and later) into ``maps`` and keeps it as its MapText; the first
    map error is kept in ``error`` (raised after the record checks, which come first)."""

    def __init__(self, f: str, version: int) -> None:
        self.f, self.version, self.maps, self.error = f, version, [], None

    def __call__(self, r: dict) -> dict:
        if self.version < 2:
            return r
        raw = r.get("map")
        if raw is None:
            self.maps.append(None)
            return r
        if self.error is None:
            try:
                self.maps.append(parse_sample_map(raw, self.f, f"sample '{r.get('token')}'", self.version))
            except InputError as exc:
                self.error = exc
        if isinstance(raw, dict):
            r["map"] = MapText(_compact_json(raw))
        return r

    def all(self, records: Any) -> Any:
        """Every record of a whole-parsed ``records`` (left as it is when it is not a list of objects)."""
        if isinstance(records, list) and all(type(r) is dict for r in records):
            return [self(r) for r in records]
        return records


_JSON_WS = re.compile(r"[ \t\n\r]*")


def npz_json(arr: np.ndarray, path: Path, key: str) -> Any:
    """The JSON text stored in ``key`` of the compact form, parsed strictly: a 0-d string array, or
    (the records since the uncompressed form) a 1-d uint8 array of UTF-8 bytes."""
    if arr.dtype == np.uint8 and arr.ndim == 1:
        try:
            text = arr.tobytes().decode("utf-8")
        except UnicodeDecodeError as exc:
            raise input_error(f"is not UTF-8 text: byte 0x{arr[exc.start]:02x} at offset {exc.start}", path,
                              field=key) from None
    elif arr.dtype.kind != "U" or arr.ndim != 0:
        raise input_error(f"expected a JSON string, got an array {arr.dtype} of shape {arr.shape}", path, field=key)
    else:
        text = str(arr)
    try:
        return _strict_loads(text)
    except RecursionError:
        raise input_error("JSON nested too deeply to read", path, field=key) from None
    except ValueError as exc:
        raise input_error(f"malformed JSON: {exc}", path, field=key) from None
