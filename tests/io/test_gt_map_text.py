"""Sample maps are kept once: parsed into ``GroundTruth.maps``, the record holding only the map's compact
JSON text (:class:`MapText`). Every reader (strict JSON, fast JSON, ``.npz``, the cache) gives the same
records and maps. The ``.npz`` writer (layout 2) writes each record as read with ``"map":0`` in its map's place and
the map's text apart; layout 1 (maps inline, strings fixed-width) is still read."""

from __future__ import annotations

import copy
import io
import json
import zipfile
from dataclasses import replace
from functools import partial

import numpy as np
import orjson
import pytest

from vdrive_eval.errors import InputError
from vdrive_eval.io import files, groundtruth, gt_npz, gt_stream
from vdrive_eval.io.groundtruth import (MapText, groundtruth_from_dict, load_groundtruth_npz, record_map,
                                        save_groundtruth_npz, shared_strings)
from vdrive_eval.io.gt_load import load_groundtruth
from vdrive_eval.io.nuscenes import groundtruth_text

from tests.io.conftest import same_values

SQUARE = [[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]]
HOLE = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0]]


def _map(i: int) -> dict | None:
    """Maps as gt build writes them and as people write them by hand (integers, extra keys, optional layers)."""
    kind = i % 5
    if kind == 0:  # gt build: patch size, no parts (they equal the area)
        return {"location": "boston-seaport", "patch_half_m": 60.0, "drivable_area": [[SQUARE, HOLE]],
                "road_boundary": [[[51.0, -3.533031], [-51.0, -3.532926]]], "lane_divider": [],
                "road_divider": [[[-60.0, 4.548996 + i], [60.0, 4.548995]]]}
    if kind == 1:  # the devkit's pieces and a substituted boundary
        return {"location": "singapore-onenorth", "patch_half_m": 60.0, "drivable_area": [[SQUARE]],
                "drivable_area_parts": [[SQUARE], [[[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]]]],
                "road_boundary": [[[1e-06, 2.5], [3.0, -0.0]]], "road_boundary_substituted": True,
                "lane_divider": [[[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]]], "road_divider": []}
    if kind == 2:  # by hand: integer coordinates, a layer left out, keys in another order
        return {"road_divider": [[[0, 0], [10, 0]]], "drivable_area": [[[[0, 0], [4, 0], [4, 4]]]],
                "location": "x", "note": {"by": "hand", "n": 3}}
    if kind == 3:
        return None
    return {"location": "boston-seaport", "drivable_area": [], "road_boundary": [], "lane_divider": [],
            "road_divider": []}


def make_raw(n: int = 23, version: int = 3) -> dict:
    samples = []
    for i in range(n):
        s = {"token": f"{i:032x}", "scene": f"scene-{i // 4:04d}", "timestamp_us": 1531000000000000 + i,
             "lidar_to_ego": {"x": 0.985793, "y": 0.0, "yaw": -1.5707963267948963}, "command": "straight",
             "ego_future": [[float(k), 0.0, 0.0] for k in range(1, 7)], "ego_future_valid": [True] * 6,
             "ego_past": [[0.0, 0.0], [0.0, 0.0]], "ego_past_valid": [False, False],
             "ego_status": dict.fromkeys(groundtruth.EGO_STATUS_KEYS, 0.0),
             "ego_status_valid": dict.fromkeys(groundtruth.EGO_STATUS_KEYS, False),
             "agents": [{"instance": f"inst-{(i + j) % 5}", "category": "vehicle.car", "length_m": 4.5, "width_m": 2.0,
                         "present": [5.0 * j, 1.0, 0.0], "future": [[5.0 * j + t, 1.0, 0.0] for t in range(6)],
                         "num_lidar_pts": [3] * 7, "num_radar_pts": [1] * 7} for j in range(i % 3)]}
        m = _map(i)
        if m is not None and version >= 4:  # lanes (one piece, two, or none) and intersections
            m["lanes"] = [{"token": f"lane-{i}", "kind": "lane", "polygons": [[SQUARE]],
                           "centerline": [[[-10.0, 0.0], [10, 0.5]]][: i % 2] + [[[1.5, 2.0], [3.0, 4.0], [5.0, 6.0]]]},
                          {"token": "conn", "kind": "lane_connector", "polygons": [[SQUARE, HOLE]], "centerline": []}]
            m["intersections"] = [[HOLE]] if i % 3 else []
        if m is not None or i % 10 == 3:  # a record with "map": null, the others without the key
            s["map"] = m
        samples.append(s)
    return {"format": "vdrive-eval/groundtruth", "version": version, "frame": "ego", "dt_s": 0.5, "horizon": 6,
            "ego": {"length_m": 4.084, "width_m": 1.85, "footprint_offset_m": 1.486}, "samples": samples}


def _records(raw: dict) -> list:
    return [{k: v for k, v in s.items() if k != "agents"} for s in raw["samples"]]


def _npz_records_bytes(path) -> bytes:
    with zipfile.ZipFile(path) as z:
        return np.load(io.BytesIO(z.read("records.npy"))).tobytes()


def _members(path) -> dict:
    with zipfile.ZipFile(path) as z:
        return {i.filename[:-4]: np.load(io.BytesIO(z.read(i.filename))) for i in z.infolist()}


def _encoded(records: list) -> bytes:
    """The records member as the writer encodes it: a JSON list of each record's orjson bytes."""
    return b"[" + b",".join(orjson.dumps(r) for r in records) + b"]"


def _layout2(raw: dict) -> tuple[bytes, bytes, list[int]]:
    """(records, maps, map_ends) of layout 2 for ``raw``, written here from the samples as read."""
    recs, texts = [], []
    for s in _records(raw):
        m = s.get("map")
        texts.append(b"" if m is None else json.dumps(m, separators=(",", ":")).encode())
        recs.append({k: (0 if k == "map" and m is not None else v) for k, v in s.items()})
    return _encoded(recs), b"".join(texts), np.cumsum([len(t) for t in texts]).tolist()


def _as_layout1(members: dict, raw: dict) -> dict:
    """The members of a layout-1 archive (header without a layout, maps in the records, the agents'
    strings fixed-width) made from a layout-2 file's."""
    out = dict(members)
    header = json.loads(str(out.pop("header")))
    del header["layout"]
    out["header"] = np.array(json.dumps(header))
    out["records"] = np.frombuffer(json.dumps(_records(raw), separators=(",", ":")).encode(), dtype=np.uint8)
    for k in ("maps", "map_ends"):
        del out[k]
    for k in ("agent_category", "agent_instance"):
        out[k] = out.pop(k + "_names")[out.pop(k + "_codes")]
    return out


def _check(gt, raw: dict) -> None:
    """Records hold each map as its text, decoding to the object as read; maps equal the strict parse."""
    want = _records(raw)
    assert len(gt.samples) == len(want)
    for s, w in zip(gt.samples, want):
        assert list(s) == list(w)  # same keys, same order
        if isinstance(w.get("map"), dict):
            assert type(s["map"]) is MapText and s["map"] == json.dumps(w["map"], separators=(",", ":"))
        else:
            assert s.get("map", "absent") == w.get("map", "absent")
        assert record_map(s) == w.get("map")
        assert json.dumps(record_map(s)) == json.dumps(w.get("map"))  # integers stay integers
        assert {k: v for k, v in s.items() if k != "map"} == {k: v for k, v in w.items() if k != "map"}
    for i, s in enumerate(raw["samples"]):
        m = s.get("map")
        want_map = None if m is None else groundtruth.parse_sample_map(m, "f", "r", raw["version"])
        assert same_values(gt.maps[i], want_map)


@pytest.mark.parametrize("version", [3, 4])
def test_every_reader_keeps_the_map_once(tmp_path, monkeypatch, version):
    raw = make_raw(version=version)
    strict = groundtruth_from_dict(copy.deepcopy(raw), "gt.json")
    _check(strict, raw)
    assert strict.maps is not None and sum(m is not None for m in strict.maps) == sum(
        s.get("map") is not None for s in raw["samples"])
    assert strict.has_lanes is False  # samples without a map
    m5 = strict.maps[5]  # sample 5: kind 0, lanes with one centreline piece since version 4
    if version == 3:
        assert m5.lanes is None and m5.intersections is None
    else:
        assert [(ln.token, ln.kind, len(ln.centerline)) for ln in m5.lanes] == [("lane-5", "lane", 2),
                                                                               ("conn", "lane_connector", 0)]
        np.testing.assert_array_equal(m5.lanes[0].centerline[0], [[-10.0, 0.0], [10.0, 0.5]])
        assert m5.lanes[0].centerline[0].dtype == np.float64 and len(m5.lanes[1].polygons[0]) == 2
        assert len(m5.intersections) == 1 and len(strict.maps[0].intersections) == 0

    monkeypatch.setattr(gt_stream, "CHUNK_SAMPLES", 4)
    monkeypatch.setenv("VDRIVE_EVAL_CACHE", "0")
    for layout, text in (("lines", groundtruth_text(raw)), ("indented", json.dumps(raw, indent=1))):
        p = tmp_path / f"{layout}.json"
        p.write_text(text, encoding="utf-8")
        fast = gt_stream.load_json(p)
        assert fast is not None, layout
        _check(fast, raw)
        assert same_values(replace(fast, source="s"), replace(strict, source="s"))

    packed = tmp_path / "gt.npz"
    save_groundtruth_npz(strict, packed)
    back = load_groundtruth_npz(packed)
    _check(back, raw)
    assert same_values(replace(back, source="s", agent_category=strict.agent_category),
                           replace(strict, source="s"))


def test_the_npz_writer_writes_the_records_as_read(tmp_path):
    """Layout 2 holds the records as read (each record's compact JSON, orjson's) with "map":0 in each
    map's place, the maps' compact texts (json.dumps', as read) one after the other and where each
    ends, byte for byte: and packing the packed form gives the same file."""
    raw = make_raw()
    recs, maps, ends = _layout2(raw)
    gt = groundtruth_from_dict(copy.deepcopy(raw), "gt.json")
    p = tmp_path / "strict.npz"
    save_groundtruth_npz(gt, p)
    m = _members(p)
    assert json.loads(str(m["header"]))["layout"] == 2
    assert m["records"].tobytes() == recs and m["maps"].tobytes() == maps
    assert m["map_ends"].dtype == np.int64 and m["map_ends"].tolist() == ends
    assert recs.count(b'"map":0') == sum(s.get("map") is not None for s in raw["samples"]) > 0
    cats = [a["category"] for s in raw["samples"] for a in s["agents"]]
    insts = [a["instance"] for s in raw["samples"] for a in s["agents"]]
    assert m["agent_category_names"].tolist() == ["vehicle.car"] and m["agent_category_codes"].tolist() == [0] * len(cats)
    first_seen = list(dict.fromkeys(insts))
    assert m["agent_instance_names"].tolist() == first_seen
    assert m["agent_instance_codes"].dtype == np.int32
    assert m["agent_instance_codes"].tolist() == [first_seen.index(x) for x in insts]
    again = tmp_path / "strict-again.npz"
    save_groundtruth_npz(load_groundtruth_npz(p), again)  # packed from the packed form: the same file
    assert again.read_bytes() == p.read_bytes()


@pytest.mark.parametrize("version", [3, 4])
def test_a_layout1_file_reads_as_the_layout2_one(tmp_path, version):
    """A file gt pack wrote before layout 2 (maps in the records, strings fixed-width) gives the same
    ground truth, and packing it again writes layout 2."""
    raw = make_raw(version=version)
    gt = groundtruth_from_dict(copy.deepcopy(raw), "gt.json")
    p = tmp_path / "gt.npz"
    save_groundtruth_npz(gt, p)
    old = tmp_path / "old.npz"
    np.savez(old, **_as_layout1(_members(p), raw))
    a, b = load_groundtruth_npz(p), load_groundtruth_npz(old)
    _check(b, raw)
    assert same_values(replace(a, source="s"), replace(b, source="s"))
    for g in (a, b):  # one object per instance token and per category name
        for col in (g.agent_instance, g.agent_category):
            first: dict = {}
            assert col.dtype == object and all(first.setdefault(v, v) is v for v in col.tolist()) and len(first) < len(col)
    repacked = tmp_path / "repacked.npz"
    save_groundtruth_npz(b, repacked)
    assert _members(repacked)["records"].tobytes() == _members(p)["records"].tobytes()


def test_a_version1_record_keeps_its_map_key_as_written(tmp_path):
    """Version 1 has no maps: a "map" key is an unknown extra key, kept as the object it is, not parsed."""
    raw = make_raw(7, version=1)
    for s in raw["samples"]:
        for k in ("ego_past_valid", "ego_status_valid"):
            s.pop(k)
    raw["samples"][2]["map"] = ["not", "a", "map"]
    gt = groundtruth_from_dict(copy.deepcopy(raw), "v1.json")
    assert gt.maps is None
    assert [s.get("map") for s in gt.samples] == [s.get("map") for s in raw["samples"]]
    assert not any(type(s.get("map")) is MapText for s in gt.samples)
    p = tmp_path / "v1.npz"
    save_groundtruth_npz(gt, p)
    assert _npz_records_bytes(p) == _encoded(_records(raw))  # the map kept in the record, as written
    assert json.loads(_npz_records_bytes(p)) == _records(raw)
    assert _members(p)["maps"].size == 0 and _members(p)["map_ends"].tolist() == [0] * 7
    back = load_groundtruth_npz(p)
    assert back.maps is None and back.samples == gt.samples


def test_a_groundtruths_own_records_convert_again():
    """groundtruth_from_dict takes records holding MapText (GroundTruth.samples given back) as the objects."""
    raw = make_raw()
    gt = groundtruth_from_dict(copy.deepcopy(raw), "gt.json")
    again = groundtruth_from_dict({**{k: v for k, v in raw.items() if k != "samples"},
                                   "samples": [dict(s) for s in gt.samples]}, "gt.json")
    assert again.samples == gt.samples
    assert same_values(again.maps, gt.maps)


def test_a_bad_map_is_named_in_every_form(tmp_path, monkeypatch):
    raw = make_raw()
    raw["samples"][5]["map"]["drivable_area"] = [[[[0.0, 0.0], [1.0, 1.0]]]]  # a ring of 2 points
    with pytest.raises(InputError) as strict:
        groundtruth_from_dict(copy.deepcopy(raw), "gt.json")
    assert f"sample '{5:032x}'" in str(strict.value) and "map.drivable_area[0]" in str(strict.value)
    good = groundtruth_from_dict(make_raw(), "gt.npz")
    p = tmp_path / "gt.npz"
    save_groundtruth_npz(good, p)
    # the same maps member with the bad map written in; and a layout-1 file with it in the records
    members = _members(p)
    recs, maps, ends = _layout2(raw)
    members.update(records=np.frombuffer(recs, dtype=np.uint8), maps=np.frombuffer(maps, dtype=np.uint8),
                   map_ends=np.array(ends, dtype=np.int64))
    for layout, arrays in ((2, members), (1, _as_layout1(members, raw))):
        bad = tmp_path / f"bad{layout}.npz"
        np.savez(bad, **arrays)
        with pytest.raises(InputError) as npz:
            load_groundtruth_npz(bad)
        assert str(npz.value) == str(strict.value).replace("gt.json", str(bad)), layout
        # a wrong token comes first, as when the maps were parsed after the record checks
        arrays["tokens"] = arrays["tokens"].copy()
        arrays["tokens"][0] = "f" * 32
        np.savez(bad, **arrays)
        with pytest.raises(InputError, match="record 0 does not belong"):
            load_groundtruth_npz(bad)


def _spoil(members: dict, **changes) -> dict:
    out = dict(members)
    for k, v in changes.items():
        if v is None:
            del out[k]
        else:
            out[k] = v
    return out


def _header(members: dict, **changes) -> np.ndarray:
    return np.array(json.dumps({**json.loads(str(members["header"])), **changes}))


@pytest.mark.parametrize("spoil, field, message", [
    (lambda m: dict(map_ends=m["map_ends"][:-1]), "map_ends", "of shape (22,), expected kind 'iu' of shape (23,)"),
    (lambda m: dict(map_ends=m["map_ends"] + 1), "map_ends", "must rise from 0"),
    (lambda m: dict(map_ends=m["map_ends"][::-1].copy()), "map_ends", "must rise from 0"),
    (lambda m: dict(map_ends=m["map_ends"].astype(float)), "map_ends", "expected kind 'iu'"),
    (lambda m: dict(maps=m["maps"].astype(np.int16)), "maps", "expected uint8"),
    (lambda m: dict(maps=np.concatenate([m["maps"][:-1], np.frombuffer(b"\xe9", np.uint8)])), "maps",
     "not ASCII JSON text: byte 0xe9"),
    (lambda m: dict(map_ends=np.where(np.arange(23) < 3, 0, m["map_ends"])), "map",
     "holds \"map\":0 exactly when"),
    (lambda m: dict(agent_instance_codes=m["agent_instance_codes"] + 100), "agent_instance_codes",
     "code outside 0..4"),
    (lambda m: dict(agent_instance_codes=m["agent_instance_codes"][:-1]), "agent_instance_codes", "expected kind"),
    (lambda m: dict(agent_category_names=np.array(["vehicle.car", "vehicle.car"])), "agent_category_names",
     "must be distinct"),
    (lambda m: dict(agent_category_names=np.array([1.0])), "agent_category_names", "expected kind 'U'"),
    (lambda m: dict(records=np.frombuffer(m["records"].tobytes().replace(b'"map":0', b'"map":{"location":"x"}', 1),
                                          np.uint8)), "map", "expected 0 (the map's text is in 'maps') or null, got dict"),
    (lambda m: dict(header=_header(m, layout=3)), "header.layout", "layout 3 is not supported"),
    (lambda m: dict(header=_header(m, layout=True)), "header.layout", "layout True is not supported"),
    (lambda m: dict(agent_instance_names=None), None, "of layout 2: it has no array 'agent_instance_names'"),
    (lambda m: dict(maps=None), None, "of layout 2: it has no array 'maps'"),
])
def test_a_spoiled_layout2_file_is_refused(tmp_path, spoil, field, message):
    gt = groundtruth_from_dict(make_raw(), "gt.npz")
    p = tmp_path / "gt.npz"
    save_groundtruth_npz(gt, p)
    members = _members(p)
    np.savez(p, **_spoil(members, **spoil(members)))
    with pytest.raises(InputError) as exc:
        load_groundtruth_npz(p)
    assert message in str(exc.value) and str(p) in str(exc.value)
    if field is not None:
        assert f"field '{field}'" in str(exc.value)


@pytest.mark.parametrize("text, message", [
    (b"1e999", "overflows to infinity"),  # found by suspect_numbers: parsed with the strict hooks
    (b"1" + b"0" * 25, "too large"),
    (b"NaN", "non-finite number NaN"),
    (b"1e300", None),  # a large finite number: read
])
def test_numbers_in_a_layout2_map_are_judged_as_in_json(tmp_path, text, message):
    raw = make_raw()
    raw["samples"][5]["map"]["drivable_area"] = [[[[-10.0, -10.0], [0.0, 0.123456], [10.0, 10.0]]]]
    recs, maps, ends = _layout2(raw)
    assert maps.count(b"0.123456") == 1
    spoilt = maps.replace(b"0.123456", text)
    gt = groundtruth_from_dict(copy.deepcopy(raw), "gt.npz")
    p = tmp_path / "gt.npz"
    save_groundtruth_npz(gt, p)
    shift = len(spoilt) - len(maps)
    np.savez(p, **_spoil(_members(p), maps=np.frombuffer(spoilt, dtype=np.uint8),
                         map_ends=np.array([e if i < 5 else e + shift for i, e in enumerate(ends)], dtype=np.int64)))
    if message is None:
        back = load_groundtruth_npz(p)
        assert back.maps[5].drivable_area[0][0][1, 1] == 1e300 and back.samples[5]["map"].count("1e300") == 1
        return
    with pytest.raises(InputError, match=message) as exc:
        load_groundtruth_npz(p)
    assert f"sample '{5:032x}'" in str(exc.value)


@pytest.mark.parametrize("text, message", [
    (b'[{"token":"a"} {"token":"b"}]', "malformed JSON"),
    (b'[{"token":"a"},]', "malformed JSON"),
    (b'[{"token":"a"}] x', "malformed JSON"),
    (b'[{"token":1' + b"0" * 30 + b"}]", "too large"),
    (b"[" * 100000 + b"]" * 100000, "nested too deeply"),
    (b'{"token":"a"}', "expected a list of"),
    (b'["a"]', "does not belong"),
])
def test_records_the_scan_does_not_take_are_judged_as_before(tmp_path, text, message):
    good = groundtruth_from_dict(make_raw(1), "gt.npz")
    p = tmp_path / "gt.npz"
    save_groundtruth_npz(good, p)
    with zipfile.ZipFile(p) as z:
        members = {i.filename[:-4]: np.load(io.BytesIO(z.read(i.filename))) for i in z.infolist()}
    members["records"] = np.frombuffer(text, dtype=np.uint8)
    np.savez(p, **members)
    with pytest.raises(InputError, match=message):
        load_groundtruth_npz(p)


def test_records_with_whitespace_read_as_without(tmp_path):
    """A hand-made archive whose records JSON is indented reads as the compact one."""
    raw = make_raw()
    gt = groundtruth_from_dict(copy.deepcopy(raw), "gt.npz")
    p = tmp_path / "gt.npz"
    save_groundtruth_npz(gt, p)
    members = _members(p)
    recs = json.loads(_layout2(raw)[0])
    members["records"] = np.frombuffer((" \n" + json.dumps(recs, indent=2) + "\n").encode(), dtype=np.uint8)
    spaced = tmp_path / "spaced.npz"
    np.savez(spaced, **members)
    a, b = load_groundtruth_npz(p), load_groundtruth_npz(spaced)
    assert a.samples == b.samples and same_values(a.maps, b.maps)


def test_the_cache_keeps_a_copy_with_maps(tmp_path, monkeypatch):
    raw = make_raw(40)
    p = tmp_path / "gt.json"
    p.write_text(groundtruth_text(raw), encoding="utf-8")
    monkeypatch.setattr(gt_stream, "CACHE_MIN_BYTES", 0)
    monkeypatch.setenv("VDRIVE_EVAL_CACHE_DIR", str(tmp_path / "cache"))
    first = load_groundtruth(p)
    assert sorted(q.suffix for q in (tmp_path / "cache").iterdir()) == [".json", ".npz"]  # the copy and its index
    second = load_groundtruth(p)  # from the copy
    _check(first, raw)
    _check(second, raw)
    assert same_values(replace(second, agent_category=first.agent_category), first)


def test_check_magnitude_in_blocks_names_the_first_entry(monkeypatch):
    a = np.zeros((7, 6, 3))
    a[4, 2, 1] = 2e6
    a[5, 0, 0] = -3e6
    whole = None
    try:
        files.check_magnitude(a, "f", None, "agent_future")
    except InputError as exc:
        whole = str(exc)
    monkeypatch.setattr(files, "_CHECK_BLOCK", 5)
    with pytest.raises(InputError) as blocks:
        files.check_magnitude(a, "f", None, "agent_future")
    assert str(blocks.value) == whole and "at [4, 2, 1]" in whole
    a[4, 2, 1] = np.nan  # NaN ignored, the next one found across a block edge
    with pytest.raises(InputError, match=r"at \[5, 0, 0\]"):
        files.check_magnitude(a, "f", None, "agent_future")
    files.check_magnitude(np.zeros((0, 6, 3)))
    files.check_magnitude(np.float64(3.0))


@pytest.mark.parametrize("field, row, value, message", [
    ("agent_size", 9, np.nan, "row 9"),
    ("ego_future", 17, np.inf, "row 17"),
    ("agent_future", 11, "half", "three finite numbers or all NaN"),
    ("agent_present", 10, "half", "three finite numbers or all NaN"),
])
def test_the_npz_array_checks_in_blocks_find_a_late_row(tmp_path, monkeypatch, field, row, value, message):
    monkeypatch.setattr(gt_npz, "_row_blocks", partial(gt_npz._row_blocks, elements=7))
    gt = groundtruth_from_dict(make_raw(23), "gt.npz")
    arr = getattr(gt, field).copy()
    assert len(arr) > row, (field, len(arr))
    if value == "half":  # one coordinate of a pose missing
        arr[(row, 3, 0) if arr.ndim == 3 else (row, 0)] = np.nan
    else:
        arr[row].flat[1] = value
    p = tmp_path / "gt.npz"
    save_groundtruth_npz(replace(gt, **{field: arr}), p)
    with pytest.raises(InputError, match=message) as exc:
        load_groundtruth_npz(p)
    assert field in str(exc.value)


def test_join_equals_concatenate_and_lets_blocks_go():
    rng = np.random.default_rng(0)
    blocks = [rng.normal(size=(k, 6, 3)) for k in (3, 0, 5, 1)]
    want = np.concatenate(blocks)
    vals = list(blocks)
    got = gt_stream._join(vals)
    assert got.dtype == want.dtype and np.array_equal(got, want) and vals == [None] * 4
    objs = [np.array(["a", "b"], dtype=object), np.array(["c"], dtype=object)]
    assert gt_stream._join(list(objs)).tolist() == ["a", "b", "c"]
    mixed = [np.zeros(2, dtype=np.int64), np.ones(1)]  # dtypes differ: promoted as concatenate does
    assert gt_stream._join(list(mixed)).dtype == np.float64


def test_shared_strings_one_object_per_value():
    arr = np.array(["inst-1", "inst-2", "inst-1"] * 50000)
    out = shared_strings(arr)
    assert out.dtype == object and out.tolist() == arr.tolist()
    assert out[0] is out[2] is out[149997] and out[1] is not out[0]
    lst = shared_strings(["x" + str(i % 3) for i in range(9)])
    assert lst[0] is lst[3] and lst.tolist() == ["x0", "x1", "x2"] * 3


def test_a_record_orjson_cannot_write_is_written_by_the_standard_library():
    assert gt_npz._record_bytes({"token": "a", "note": 10**30}) == b'{"token":"a","note":' + b"1" + b"0" * 30 + b"}"
    assert gt_npz._record_bytes({"token": "a", "x": 1e-06}) == b'{"token":"a","x":1e-6}'  # orjson's form
    rec, text = gt_npz.record_parts({"token": "a", "map": MapText('{"location":"x"}'), "agents": []}, 4)
    assert (rec, text) == (b'{"token":"a","map":0}', b'{"location":"x"}')
