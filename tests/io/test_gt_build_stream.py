"""``gt build`` without holding the ground truth: the annotation table read in batches into columns and
the ground truth written scene by scene (vdrive_eval.io.nuscenes_stream).

Cross-checks: the streamed JSON is byte for byte ``groundtruth_text(build_groundtruth(...))``, the streamed
.npz holds the very members ``save_groundtruth_npz(groundtruth_from_dict(...))`` writes, whatever the
chunk and batch sizes; the columns equal the records ``json.loads`` reads; errors name the same file,
record and field as before, and a failed build leaves no file behind.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vdrive_eval.errors import InputError
from vdrive_eval.io import gt_stream, nuscenes_stream
from vdrive_eval.io.groundtruth import groundtruth_from_dict, save_groundtruth_npz
from vdrive_eval.io.nuscenes import build_groundtruth, groundtruth_text, write_groundtruth_file
from vdrive_eval.synth.dataset import write_dataset

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth")
    write_dataset(root, 4, seed=5, version=VERSION, val_fraction=0.5, scene_length=(4, 9))
    return root


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks, batches and reads far smaller than a scene (every boundary is crossed)."""
    monkeypatch.setattr(nuscenes_stream, "CHUNK_SAMPLES", 3)
    monkeypatch.setattr(nuscenes_stream, "BATCH_RECORDS", 7)
    monkeypatch.setattr(gt_stream, "READ_BYTES", 1000)


def _members(path: Path) -> list[tuple]:
    with zipfile.ZipFile(path) as z:
        return [(i.filename, i.compress_type, i.file_size, i.CRC, z.read(i.filename)) for i in z.infolist()]


@pytest.mark.parametrize("frame, split, decimals", [("ego", "all", 6), ("lidar_top", "all", None), ("ego", "val", 3)])
@pytest.mark.parametrize("chunks", ["default", "small"])
def test_streamed_files_equal_the_dict_written_whole(synth_root, tmp_path, request, frame, split, decimals, chunks):
    if chunks == "small":
        request.getfixturevalue("small_chunks")
    gt = build_groundtruth(synth_root, VERSION, split=split, frame=frame, decimals=decimals)
    assert len(gt["samples"]) > 3 * nuscenes_stream.CHUNK_SAMPLES or chunks == "default"
    counts = write_groundtruth_file(synth_root, VERSION, tmp_path / "gt.json", split=split, frame=frame,
                                    decimals=decimals)
    assert (tmp_path / "gt.json").read_text(encoding="utf-8") == groundtruth_text(gt)
    assert (counts.samples, counts.agents, len(counts.scenes)) == (
        len(gt["samples"]), sum(len(s["agents"]) for s in gt["samples"]), len({s["scene"] for s in gt["samples"]}))
    whole = tmp_path / "whole.npz"
    save_groundtruth_npz(groundtruth_from_dict(gt, str(whole)), whole)
    write_groundtruth_file(synth_root, VERSION, tmp_path / "gt.npz", split=split, frame=frame, decimals=decimals)
    assert _members(tmp_path / "gt.npz") == _members(whole)
    assert (tmp_path / "gt.npz").stat().st_size == whole.stat().st_size
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gt.json", "gt.npz", "whole.npz"]  # no temporary left


def test_the_embedded_default_is_what_the_stream_writes(tmp_path):
    from vdrive_eval.synth import default

    default.write_default_dataset(tmp_path / "d")
    out = tmp_path / "gt.json"
    write_groundtruth_file(tmp_path / "d", default.DEFAULT_VERSION, out, split=default.DEFAULT_SPLIT,
                           frame=default.DEFAULT_FRAME, decimals=default.DEFAULT_DECIMALS)
    assert out.read_bytes() == default.default_gt_path().read_bytes()


def test_annotation_columns_equal_the_records(synth_root, small_chunks):
    path = synth_root / VERSION / "sample_annotation.json"
    rows = json.loads(path.read_text())
    samples = json.loads((synth_root / VERSION / "sample.json").read_text())
    ids = {s["token"]: i for i, s in enumerate(samples)}
    ann = nuscenes_stream.Annotations.read(path, ids)
    assert ann.n == len(rows) > 7
    assert [ann.token(i) for i in range(ann.n)] == [r["token"] for r in rows]
    for name in ("translation", "size", "rotation"):
        np.testing.assert_array_equal(ann.vectors[name], np.array([r[name] for r in rows], dtype=float))
        assert ann.missing[name] is None
    assert ann.counts["num_lidar_pts"].tolist() == [r["num_lidar_pts"] for r in rows]
    assert [ann.instance_tokens[i] for i in ann.instance] == [r["instance_token"] for r in rows]
    for s in samples[:5]:
        assert [ann.token(i) for i in ann.rows_of(s["token"])] == [r["token"] for r in rows
                                                                  if r["sample_token"] == s["token"]]
    assert len(ann.rows_of("no-such-sample")) == 0


# ------------------------------------------------------------------------------------------ iter_records

RECORD = st.fixed_dictionaries({"token": st.text(max_size=6), "v": st.lists(st.floats(-1e6, 1e6) | st.integers(-9, 9),
                                                                               max_size=4)})


def _batches(path: Path, rows: list, indent: int | None, batch: int, read: int) -> list[list]:
    """The batches iter_records gives for ``rows`` written with ``indent``, read ``read`` bytes at a time."""
    path.write_text(json.dumps(rows, indent=indent), encoding="utf-8")
    assert json.loads(path.read_text()) == rows
    old, gt_stream.READ_BYTES = gt_stream.READ_BYTES, read
    try:
        return list(nuscenes_stream.iter_records(path, batch))
    finally:
        gt_stream.READ_BYTES = old


@settings(max_examples=40, deadline=None)
@given(rows=st.lists(RECORD, max_size=30), indent=st.sampled_from([None, 0, 2]), batch=st.integers(1, 8),
       read=st.integers(1, 50))
def test_iter_records_gives_the_records_json_reads(tmp_path_factory, rows, indent, batch, read):
    got = _batches(tmp_path_factory.mktemp("t") / "table.json", rows, indent, batch, read)
    assert [r for b in got for r in b] == rows
    assert all(0 < len(b) <= batch for b in got)


# strings and nested objects that hold the characters the window is cut at ("}", ",", "]")
TRICKY = st.text(alphabet='{}[],:"\\ \nab\u00e9', max_size=8)
NESTED = st.recursive(st.none() | st.booleans() | st.integers(-9, 9) | st.floats(-1e6, 1e6) | TRICKY,
                      lambda inner: st.lists(inner, max_size=3) | st.dictionaries(TRICKY, inner, max_size=3),
                      max_leaves=8)
TRICKY_RECORD = st.fixed_dictionaries({"token": TRICKY, "x": NESTED})


@settings(max_examples=60, deadline=None)
@given(rows=st.lists(TRICKY_RECORD, max_size=25), indent=st.sampled_from([None, 0, 2]), batch=st.integers(1, 8),
       read=st.integers(1, 400))
def test_records_cut_out_of_the_window_are_the_records_json_reads(tmp_path_factory, rows, indent, batch, read):
    """The window is parsed at once up to its last "}" before a "," or "]": a cut inside a string or a
    nested object is refused (and the records are read one by one), never misread."""
    got = _batches(tmp_path_factory.mktemp("t") / "table.json", rows, indent, batch, read)
    assert [r for b in got for r in b] == rows
    assert [len(b) for b in got[:-1]] == [batch] * (len(got) - 1) and all(0 < len(b) <= batch for b in got)


def test_a_table_is_read_a_window_at_a_time(tmp_path, monkeypatch):
    """Plain records (nuScenes' layout: one object over several lines) are parsed a window at a time:
    the one-value scanner reads one record per window, not every record."""
    rows = [{"token": f"t{i}", "translation": [i + 0.5, -1.0, 2.0], "name": "vehicle.car"} for i in range(3000)]
    path = tmp_path / "t.json"
    path.write_text(json.dumps(rows, indent=0))
    monkeypatch.setattr(gt_stream, "READ_BYTES", 16384)
    calls = []
    one = gt_stream._Reader.value
    monkeypatch.setattr(gt_stream._Reader, "value", lambda self: calls.append(1) or one(self))
    got = [r for b in nuscenes_stream.iter_records(path, 1000) for r in b]
    assert got == rows
    windows = path.stat().st_size // 16384 + 1
    assert 0 < len(calls) <= windows  # at most one per window


def test_a_late_fallback_gives_the_remaining_records_once(tmp_path, monkeypatch):
    """A 19-digit integer (within int64: the strict reader accepts it) sends the stream to read_json after
    several batches; the records not yet given follow, none twice."""
    rows = [{"token": f"t{i}", "n": i} for i in range(60)]
    rows[45]["n"] = 1234567890123456789
    path = tmp_path / "t.json"
    path.write_text(json.dumps(rows))
    monkeypatch.setattr(gt_stream, "READ_BYTES", 64)
    from vdrive_eval.io import files

    calls = []
    strict = files.read_json
    monkeypatch.setattr(files, "read_json", lambda p: calls.append(p) or strict(p))
    got = list(nuscenes_stream.iter_records(path, 4))
    assert [r for b in got for r in b] == rows
    assert len(got) == 15 and calls == [path]  # streamed at first, then the strict reader for the rest


@pytest.mark.parametrize("text, needle", [
    ('[{"token": "a", "x": NaN}]', "NaN"),
    ('[{"token": "a", "x": 1e999}]', "overflows"),
    ('[{"token": "a", "x": 123456789012345678901234}]', "too large"),
    ('[{"token": "a"}] x', "malformed JSON"),
    ('[{"token": "a"},', "malformed JSON"),
    ('{"token": "a"}', "expected a JSON list of records, got dict"),
    ("", "empty"),
])
def test_iter_records_refuses_as_the_strict_reader(tmp_path, text, needle):
    path = tmp_path / "t.json"
    path.write_text(text)
    with pytest.raises(InputError, match=needle) as err:
        list(nuscenes_stream.iter_records(path, 2))
    assert str(path) in str(err.value)


def test_iter_records_refuses_a_bom_and_utf16(tmp_path):
    path = tmp_path / "t.json"
    path.write_bytes(b"\xef\xbb\xbf[]")
    with pytest.raises(InputError, match="byte-order mark"):
        list(nuscenes_stream.iter_records(path))
    path.write_bytes("[]".encode("utf-16"))
    with pytest.raises(InputError, match="UTF-16"):
        list(nuscenes_stream.iter_records(path))


# ------------------------------------------------------------------------------- errors in the table

def _edit(root: Path, table: str, change) -> Path:
    path = root / VERSION / f"{table}.json"
    rows = json.loads(path.read_text())
    change(rows)
    path.write_text(json.dumps(rows))
    return path


@pytest.fixture
def root(synth_root, tmp_path) -> Path:
    import shutil

    dst = tmp_path / "data"
    shutil.copytree(synth_root, dst)
    return dst


def _last(rows, **kw):
    rows[-1].update(kw)


@pytest.mark.parametrize("change, message", [
    (lambda r: r[-1].pop("instance_token"), "sample_annotation {tok!r}: field 'instance_token': missing field"),
    (lambda r: r[-1].pop("size"), "sample_annotation {tok!r}: field 'size': missing field"),
    (lambda r: r[-1].pop("rotation"), "sample_annotation {tok!r}: field 'rotation': missing field"),
    (lambda r: _last(r, num_lidar_pts=-3), "sample_annotation {tok!r}: field 'num_lidar_pts': expected a non-negative integer, got -3"),
    (lambda r: r[-1].pop("num_radar_pts"), "sample_annotation {tok!r}: field 'num_radar_pts': expected a non-negative integer, got None"),
    (lambda r: _last(r, instance_token="nope"), "sample_annotation {tok!r}: field 'instance_token': refers to 'nope', which is not in instance.json"),
    (lambda r: _last(r, sample_token="nope"), "sample_annotation {tok!r}: field 'sample_token': refers to 'nope', which is not in sample.json"),
    (lambda r: r[-1].pop("sample_token"), "sample_annotation {tok!r}: field 'sample_token': missing field"),
    (lambda r: _last(r, size=[1.0, 0.0, 1.0]), "sample_annotation {tok!r}: field 'size': box size"),
    (lambda r: _last(r, token=5), "record #{last}: field 'token': record without a string 'token'"),
])
@pytest.mark.parametrize("out", ["gt.json", "gt.npz"])
def test_a_bad_annotation_is_named_and_nothing_is_written(root, tmp_path, small_chunks, change, message, out):
    rows = json.loads((root / VERSION / "sample_annotation.json").read_text())
    tok, last = rows[-1]["token"], len(rows) - 1
    path = _edit(root, "sample_annotation", change)
    target = tmp_path / out
    target.write_bytes(b"before")
    with pytest.raises(InputError) as err:
        write_groundtruth_file(root, VERSION, target, split="all")
    assert str(err.value).startswith(f"{path}: ") and message.format(tok=tok, last=last) in str(err.value)
    with pytest.raises(InputError) as err_dict:
        build_groundtruth(root, VERSION, split="all")
    assert str(err_dict.value) == str(err.value)
    assert target.read_bytes() == b"before"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "data") == [out]


def test_the_first_bad_record_of_the_table_is_named_across_batches(root, small_chunks):
    # two bad fields in different batches: the whole-table check's order (field by field) decides
    def change(rows):
        rows[2]["rotation"] = [0, 0, 0, 0]
        rows[-1]["sample_token"] = ["x"]
    path = _edit(root, "sample_annotation", change)
    rows = json.loads(path.read_text())
    with pytest.raises(InputError, match=rf"sample_annotation {rows[-1]['token']!r}: field 'sample_token': expected a token"):
        build_groundtruth(root, VERSION)


def _json_written_npz_refused(root, tmp_path, gt) -> tuple[str, str]:
    """The streamed JSON equals ``gt`` written whole; the streamed compact form is refused: (its
    message, the message of the whole conversion of ``gt``)."""
    write_groundtruth_file(root, VERSION, tmp_path / "gt.json")
    assert (tmp_path / "gt.json").read_text() == groundtruth_text(gt)
    with pytest.raises(InputError) as whole:
        groundtruth_from_dict(gt, str(tmp_path / "gt.npz"))
    with pytest.raises(InputError) as streamed:
        write_groundtruth_file(root, VERSION, tmp_path / "gt.npz")
    return str(streamed.value), str(whole.value)


def test_a_sample_in_two_scenes_is_refused_in_the_compact_form(root, tmp_path, small_chunks):
    """The JSON writer writes what the tables say; the compact form refuses a token twice, as the whole
    conversion does, even when the two copies land in different chunks."""
    scenes = json.loads((root / VERSION / "scene.json").read_text())
    _edit(root, "scene", lambda r: r[-1].__setitem__("first_sample_token", scenes[0]["first_sample_token"]))
    gt = build_groundtruth(root, VERSION)
    streamed, whole = _json_written_npz_refused(root, tmp_path, gt)
    assert "duplicate token" in streamed and streamed == whole
    assert not (tmp_path / "gt.npz").exists()


def test_point_counts_in_some_scenes_only(root, tmp_path, small_chunks):
    """A table whose annotations carry point counts in some scenes only: the JSON as the dict; the
    compact form refuses it as the whole conversion does."""
    samples = json.loads((root / VERSION / "sample.json").read_text())
    scene0 = {s["token"] for s in samples if s["scene_token"] == samples[0]["scene_token"]}

    def change(rows):
        for r in rows:
            if r["sample_token"] in scene0:
                r.pop("num_lidar_pts")
                r.pop("num_radar_pts")
    _edit(root, "sample_annotation", change)
    gt = build_groundtruth(root, VERSION)
    assert "num_lidar_pts" not in gt["samples"][0]["agents"][0]
    assert "num_lidar_pts" in gt["samples"][-1]["agents"][0]
    streamed, whole = _json_written_npz_refused(root, tmp_path, gt)
    assert "point counts" in streamed and streamed == whole


def test_a_missing_lidar_keyframe_is_named_before_anything_is_written(root, tmp_path):
    samples = json.loads((root / VERSION / "sample.json").read_text())
    victim = samples[-1]["token"]
    _edit(root, "sample_data", lambda r: r.__setitem__(slice(None), [x for x in r if x["sample_token"] != victim]))
    for out in ("gt.json", "gt.npz"):
        with pytest.raises(InputError, match=rf"sample {victim!r}: no keyframe LIDAR_TOP sample_data"):
            write_groundtruth_file(root, VERSION, tmp_path / out)
        assert not (tmp_path / out).exists()


@pytest.mark.parametrize("jobs", [1, 2])
def test_the_collector_is_off_while_the_scenes_are_built(synth_root, tmp_path, monkeypatch, jobs):
    """The records hold no reference cycles, so gt build keeps the cyclic collector off while it builds
    them (with the tables alive, each full pass walked every record), in the forked workers too, and
    turns it back on afterwards, also after an error."""
    import gc

    from vdrive_eval.io import nuscenes

    seen = tmp_path / "seen.txt"
    real = nuscenes._scene_groundtruth

    def spy(*args, **kwargs):
        with open(seen, "a") as fh:  # appended from whichever process builds the scene
            fh.write(f"{gc.isenabled()}\n")
        return real(*args, **kwargs)

    monkeypatch.setattr(nuscenes, "_scene_groundtruth", spy)
    assert gc.isenabled()
    write_groundtruth_file(synth_root, VERSION, tmp_path / "gt.json", jobs=jobs)
    assert gc.isenabled()
    assert seen.read_text().split() == ["False"] * 4  # the four scenes
    seen.unlink()
    build_groundtruth(synth_root, VERSION)
    assert gc.isenabled() and seen.read_text().split() == ["False"] * 4
    with pytest.raises(InputError):
        write_groundtruth_file(synth_root, VERSION, tmp_path / "x.json", split="mini_train", frame="sideways")
    assert gc.isenabled()


def test_a_value_that_is_not_finite_is_never_written_as_null():
    """The sample lines are written by orjson, which writes NaN as null; every computed float passes
    through nuscenes._round, which refuses one as json.dumps(allow_nan=False) did."""
    from vdrive_eval.io.nuscenes import _round

    assert _round(np.array([[1.23456789, -0.0000001]]), 6) == [[1.234568, 0.0]]
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="not JSON compliant"):
            _round(np.array([0.5, bad]), 6)
        with pytest.raises(ValueError, match="not JSON compliant"):
            _round(np.array([bad]), None)
