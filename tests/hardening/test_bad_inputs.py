"""Every class of bad input, in every reader, is one ``Error:`` line naming the file (and the record
and field where there is one), exit status 2, no traceback (issue 11)."""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.closedloop.factories import raw_record, write_checkpoint
from tests.hardening.conftest import invoke


def assert_one_line_error(r, *needles: str) -> str:
    """Exit 2, no traceback, exactly one ``Error:`` line, holding every needle; returns that line."""
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    lines = [ln for ln in r.output.splitlines() if ln.startswith("Error: ")]
    assert len(lines) == 1, r.output
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# ------------------------------------------------------------------------------------------ encodings

#: reader name -> (workspace file it corrupts, argv given the corrupted path and the workspace)
JSON_READERS = {
    "predictions": ("preds.json", lambda p, w: ["openloop", p, "--gt", w / "gt.json"]),
    "groundtruth": ("gt.json", lambda p, w: ["openloop", w / "preds.json", "--gt", p]),
    "metrics (check)": ("metrics.json", lambda p, w: ["check", p, "--baseline", w / "baseline.json"]),
    "metrics (table)": ("metrics.json", lambda p, w: ["table", "openloop", "--metrics", f"A={p}"]),
    "checkpoint": ("results/ck.json", lambda p, w: ["closedloop", p]),
    "protocol": ("metrics.json", lambda p, w: ["openloop", w / "preds.json", "--gt", w / "gt.json",
                                                "--protocol", p]),
    "foreign JSON": ("odv.json", lambda p, w: ["convert", "--from", "opendrivevla", p, "--out", w / "o.json"]),
    "ablation spec": ("spec.toml", lambda p, w: ["ablation", p, "--reports-dir", w / "rep"]),
    "nuScenes table": ("data/v1.0-mini/sample.json",
                       lambda p, w: ["gt", "build", "--dataroot", w / "data", "--version", "v1.0-mini", "--split", "all",
                                     "--out", w / "o.json"]),
}


def _encodings(good: bytes) -> dict[str, tuple[bytes, str]]:
    text = good.decode("utf-8")
    return {
        "pickle": (pickle.dumps({"a": 1}, protocol=4), "pickle"),
        "utf-16": (text.encode("utf-16"), "UTF-16"),
        "utf-16-le without BOM": (text.encode("utf-16-le"), "UTF-16"),
        "utf-32": (text.encode("utf-32"), "UTF-32"),
        "utf-32-be without BOM": (text.encode("utf-32-be"), "UTF-32"),
        # NUL bytes in the first four, but no text in any encoding: binary, not "UTF-16"
        "binary with NUL": (b"\x07\x00\x00\x01" + bytes(range(256)), "binary data (a NUL byte at offset 1)"),
        "utf-8 BOM": (b"\xef\xbb\xbf" + good, "byte-order mark"),
        "stray 0xff": (good[:5] + b"\xff" + good[5:], "0xff"),
        "zip": (b"PK\x03\x04" + b"\0" * 40, "zip"),
        "empty": (b"", ""),
    }


ENCODING_CASES = [(reader, enc) for reader in JSON_READERS for enc in _encodings(b"{}")]


@pytest.mark.parametrize("reader, enc", ENCODING_CASES, ids=[f"{r}-{e}" for r, e in ENCODING_CASES])
def test_encodings_are_refused(ws, reader, enc):
    name, argv = JSON_READERS[reader]
    target = ws / name
    data, needle = _encodings(target.read_bytes())[enc]
    target.write_bytes(data)
    line = assert_one_line_error(invoke(argv(target, ws.root)), str(target))
    if (reader, enc) == ("ablation spec", "empty"):
        return  # an empty TOML file is a valid, empty spec: refused for its missing 'name'
    if (reader, enc) == ("foreign JSON", "pickle"):
        needle = "not a OpenDriveVLA file"  # pickles are a format the adapters read
    assert needle in line, line


def test_a_pickle_given_to_openloop_suggests_input_format(ws):
    p = ws / "results.pkl"
    p.write_bytes(pickle.dumps({"bbox_results": []}, protocol=2))
    line = assert_one_line_error(invoke(["openloop", p, "--gt", ws / "gt.json"]), str(p), "--input-format")
    assert "pickle" in line


# -------------------------------------------------------------------------------------------- numbers

def _edit_json(path: Path, change) -> None:
    raw = json.loads(path.read_text())
    change(raw)
    path.write_text(json.dumps(raw))


def _first_pred(raw):
    return next(iter(raw["predictions"].values()))


def _first_agent(raw):
    return next(a for s in raw["samples"] for a in s["agents"] if a["present"] is not None)


NUMBER_CASES = {
    # reader file, change, words the error must hold
    "trajectory string": ("preds.json", lambda r: _first_pred(r)["trajectory"][0].__setitem__(0, "4.6"),
                          ["trajectory", "'4.6'"]),
    "trajectory bool": ("preds.json", lambda r: _first_pred(r)["trajectory"][0].__setitem__(1, True),
                        ["trajectory", "boolean"]),
    "heading string": ("preds.json", lambda r: _first_pred(r).__setitem__("heading", ["0"] * 6), ["heading"]),
    "gt size string": ("gt.json", lambda r: _first_agent(r).__setitem__("length_m", "4.6"), ["length_m"]),
    "gt size bool": ("gt.json", lambda r: _first_agent(r).__setitem__("width_m", True), ["width_m", "bool"]),
    "gt present bool": ("gt.json", lambda r: _first_agent(r)["present"].__setitem__(0, False), ["present", "bool"]),
    "gt future bool": ("gt.json", lambda r: _first_agent(r)["future"][0].__setitem__(2, True), ["future", "bool"]),
    "gt timestamp float": ("gt.json", lambda r: r["samples"][0].__setitem__("timestamp_us", 1.5), ["timestamp_us"]),
    "gt dt_s bool": ("gt.json", lambda r: r.__setitem__("dt_s", True), ["dt_s"]),
    "gt ego future string": ("gt.json", lambda r: r["samples"][0]["ego_future"][0].__setitem__(0, "1"),
                             ["ego_future"]),
    "method a list": ("preds.json", lambda r: r.__setitem__("method", ["a"]), ["method"]),
    "gt scene a number": ("gt.json", lambda r: r["samples"][0].__setitem__("scene", 5), ["scene"]),
    "gt instance a number": ("gt.json", lambda r: _first_agent(r).__setitem__("instance", 7), ["instance"]),
    "trajectory 1e308 (its square overflows)": ("preds.json",
                                                lambda r: _first_pred(r)["trajectory"][0].__setitem__(0, 1e308),
                                                ["trajectory", "beyond"]),
    "heading 1e200": ("preds.json", lambda r: _first_pred(r).__setitem__("heading", [1e200] * 6), ["heading", "rad"]),
    "gt agent future 1e300": ("gt.json", lambda r: _first_agent(r)["future"][0].__setitem__(0, 1e300),
                              ["agent future", "beyond"]),
    "gt ego future -1e200": ("gt.json", lambda r: r["samples"][0]["ego_future"][0].__setitem__(0, -1e200),
                             ["ego_future", "beyond"]),
    "checkpoint route length 1e308": ("results/ck.json",
                                      lambda r: r["_checkpoint"]["records"][0]["meta"].__setitem__("route_length",
                                                                                                  1e308),
                                      ["meta.route_length"]),
    "checkpoint min-speed of 400 digits": (
        "results/ck.json",
        lambda r: r["_checkpoint"]["records"][0]["infractions"].__setitem__(
            "min_speed_infractions", [f"Average speed is {'9' * 400}% of the surrounding traffic's one"]),
        ["min_speed_infractions", "beyond"]),
    "checkpoint score string": ("results/ck.json",
                                lambda r: r["_checkpoint"]["records"][0]["scores"].__setitem__("score_route", "100"),
                                ["score_route"]),
    "checkpoint score bool": ("results/ck.json",
                              lambda r: r["_checkpoint"]["records"][0]["scores"].__setitem__("score_penalty", True),
                              ["score_penalty"]),
}

_READER_OF = {"preds.json": "predictions", "gt.json": "groundtruth", "results/ck.json": "checkpoint"}


@pytest.mark.parametrize("case", list(NUMBER_CASES))
def test_numbers_are_never_coerced(ws, case):
    name, change, needles = NUMBER_CASES[case]
    target = ws / name
    _edit_json(target, change)
    argv = JSON_READERS[_READER_OF[name]][1]
    assert_one_line_error(invoke(argv(target, ws.root)), str(target), *needles)


@pytest.mark.parametrize("text, needle", [
    ('{"x": 1' + "0" * 400 + "}", "too large"),
    ('{"x": 123456789012345678901234567890}', "too large"),
    ('{"x": 1e999}', "infinity"),
    ('{"x": -1e400}', "infinity"),
    ('{"x": NaN}', "non-finite"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('{"a":' * 30_000 + "1" + "}" * 30_000, "nested too deeply"),
], ids=["400-digit int", "30-digit int", "1e999", "-1e400", "NaN", "deep list", "deep object"])
@pytest.mark.parametrize("reader", ["predictions", "groundtruth", "checkpoint", "metrics (check)"])
def test_numbers_json_cannot_hold(ws, reader, text, needle):
    name, argv = JSON_READERS[reader]
    target = ws / name
    target.write_text(text)
    assert_one_line_error(invoke(argv(target, ws.root)), str(target), needle)


def _gpt_driver_pickle(path: Path, value) -> Path:
    path.write_bytes(pickle.dumps({"0123456789abcdef0123456789abcdef": value}, protocol=2))
    return path


@pytest.mark.parametrize("value, needle", [
    (np.zeros((6, 2), dtype=np.complex128), "complex"),
    ([[1 + 2j, 0.0]] * 6, "complex"),
    (np.zeros((6, 2), dtype=bool), "boolean"),
    (np.array([["4.6", "1"]] * 6), "<U3"),
    ([["4.6", 1.0]] * 6, "'4.6'"),
    ([[True, 1.0]] * 6, "boolean"),
    ([[10**30, 1.0]] * 6, "too large"),
], ids=["complex array", "complex list", "bool array", "str array", "str list", "bool list", "huge int"])
def test_pickled_numbers_are_never_coerced(ws, value, needle):
    p = _gpt_driver_pickle(ws / "gpt.pkl", value)
    assert_one_line_error(invoke(["convert", "--from", "gpt-driver", p, "--out", ws / "o.json"]), str(p), needle)
    assert not (ws / "o.json").exists()


# -------------------------------------------------------------------------------- compact ground truth

def _npz_parts(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _write_npz(path: Path, parts: dict) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **parts)
    path.write_bytes(buf.getvalue())


def _header(parts, **change):
    h = json.loads(str(parts["header"]))
    h.update(change)
    parts["header"] = np.array(json.dumps(h))


def _nan_at(k, idx):
    def f(p):
        p[k] = p[k].astype(np.float64).copy()
        p[k][idx] = np.nan
    return f


NPZ_CASES = {
    "missing array": (lambda p: p.pop("ego_future"), "ego_future"),
    "ego_future NaN": (_nan_at("ego_future", (0, 0, 0)), "ego_future"),
    "lidar_to_ego inf": (lambda p: p["lidar_to_ego"].__setitem__((0, 0), np.inf), "lidar_to_ego"),
    "agent present half NaN": (_nan_at("agent_present", (0, 1)), "agent_present"),
    "agent_future inf": (lambda p: p["agent_future"].__setitem__((0, 0, 0), np.inf), "agent_future"),
    "agent_sample out of range": (lambda p: p["agent_sample"].__setitem__(-1, 10**6), "agent_sample"),
    "agent_sample negative": (lambda p: p["agent_sample"].__setitem__(0, -1), "agent_sample"),
    "agent_size zero": (lambda p: p["agent_size"].__setitem__((0, 0), 0.0), "agent_size"),
    "ego_future wrong shape": (lambda p: p.__setitem__("ego_future", p["ego_future"][:, :3]), "ego_future"),
    "valid as float": (lambda p: p.__setitem__("ego_future_valid", p["ego_future_valid"].astype(float)),
                       "ego_future_valid"),
    "tokens as ints": (lambda p: p.__setitem__("tokens", np.arange(len(p["tokens"]))), "tokens"),
    "duplicate token": (lambda p: p["tokens"].__setitem__(1, p["tokens"][0]), "tokens"),
    "unknown command": (lambda p: p.__setitem__("commands", np.array(["fly"] * len(p["commands"]))), "fly"),
    "header frame": (lambda p: _header(p, frame="world"), "frame"),
    "header horizon bool": (lambda p: _header(p, horizon=True), "horizon"),
    "header dt string": (lambda p: _header(p, dt_s="0.5"), "dt_s"),
    "header not JSON": (lambda p: p.__setitem__("header", np.array("{not json")), "header"),
    "header an array": (lambda p: p.__setitem__("header", np.zeros(3)), "header"),
    "header format": (lambda p: _header(p, format="other"), "format"),
    "agent_future 1e300": (lambda p: p["agent_future"].__setitem__((0, 0, 0), 1e300), "agent_future"),
    "records short": (lambda p: p.__setitem__("records", np.array(json.dumps([]))), "records"),
}


@pytest.mark.parametrize("case", list(NPZ_CASES))
def test_compact_groundtruth_is_validated(ws, case):
    change, needle = NPZ_CASES[case]
    parts = _npz_parts(ws / "gt.npz")
    change(parts)
    _write_npz(ws / "bad.npz", parts)
    assert_one_line_error(invoke(["openloop", ws / "preds.json", "--gt", ws / "bad.npz"]), str(ws / "bad.npz"), needle)


@pytest.mark.parametrize("make, needle", [
    (lambda good: good[: len(good) // 2], "not a vdrive-eval compact"),
    (lambda good: good[:-30], "not a vdrive-eval compact"),
    (lambda good: b"", "not a vdrive-eval compact"),
    (lambda good: _empty_zip(), "archive is empty"),
    (lambda good: _foreign_npz(), "has no array"),
    (lambda good: _object_npz(), "Python objects"),
    (lambda good: _flip_byte(good), "corrupt"),
], ids=["half", "short tail", "empty file", "empty zip", "foreign npz", "object array", "corrupt byte"])
def test_broken_compact_files(ws, make, needle):
    p = ws / "bad.npz"
    p.write_bytes(make((ws / "gt.npz").read_bytes()))
    assert_one_line_error(invoke(["openloop", ws / "preds.json", "--gt", p]), str(p), needle)


def _empty_zip() -> bytes:
    buf = io.BytesIO()
    zipfile.ZipFile(buf, "w").close()
    return buf.getvalue()


def _foreign_npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, weights=np.zeros(3))
    return buf.getvalue()


def _object_npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, header=np.array([{"a": 1}], dtype=object))
    return buf.getvalue()


def _flip_byte(good: bytes) -> bytes:
    b = bytearray(good)
    b[len(b) // 3] ^= 0xFF  # inside compressed data: a CRC or inflate error
    return bytes(b)


# ------------------------------------------------------------------------------------- nuScenes tables

def _edit_table(ws, table: str, change) -> Path:
    path = ws / "data" / "v1.0-mini" / f"{table}.json"
    rows = json.loads(path.read_text())
    change(rows)
    path.write_text(json.dumps(rows))
    return path


TABLE_CASES = {
    "zero quaternion (ego_pose)": ("ego_pose", lambda r: r[0].__setitem__("rotation", [0, 0, 0, 0]), "length 0"),
    "zero quaternion (calibrated_sensor)": ("calibrated_sensor", lambda r: r[0].__setitem__("rotation", [0.0] * 4),
                                            "length 0"),
    "zero quaternion (annotation)": ("sample_annotation", lambda r: r[0].__setitem__("rotation", [0, 0, 0, 0]),
                                     "length 0"),
    "token as a list (annotation.sample_token)": ("sample_annotation",
                                                  lambda r: r[0].__setitem__("sample_token", ["x"]), "sample_token"),
    "token as a list (annotation.instance_token)": ("sample_annotation",
                                                    lambda r: r[0].__setitem__("instance_token", ["x"]),
                                                    "instance_token"),
    "token as a list (sample_data.sample_token)": ("sample_data", lambda r: r[0].__setitem__("sample_token", ["x"]),
                                                   "sample_token"),
    "token as a list (sample_data.calibrated_sensor_token)": (
        "sample_data", lambda r: r[0].__setitem__("calibrated_sensor_token", ["x"]), "calibrated_sensor_token"),
    "token as a list (record token)": ("sample", lambda r: r[0].__setitem__("token", ["x"]), "token"),
    "scene name a list": ("scene", lambda r: r[0].__setitem__("name", ["x"]), "name"),
    "category name a list": ("category", lambda r: r[0].__setitem__("name", ["x"]), "name"),
    "timestamp a string": ("sample", lambda r: r[0].__setitem__("timestamp", "123"), "timestamp"),
    "timestamp a bool": ("sample_data", lambda r: r[0].__setitem__("timestamp", True), "timestamp"),
    "translation holds a bool": ("ego_pose", lambda r: r[0].__setitem__("translation", [True, 0.5, 0.0]),
                                 "translation"),
    "translation holds a string": ("ego_pose", lambda r: r[0].__setitem__("translation", ["4.6", 0, 0]), "'4.6'"),
    "translation 1e300": ("ego_pose", lambda r: r[0].__setitem__("translation", [1e300, 0.0, 0.0]), "within"),
    "size negative": ("sample_annotation", lambda r: r[0].__setitem__("size", [-1, 2, 3]), "positive"),
    "is_key_frame a string": ("sample_data", lambda r: r[0].__setitem__("is_key_frame", "yes"), "is_key_frame"),
}


@pytest.mark.parametrize("case", list(TABLE_CASES))
def test_nuscenes_tables_are_type_checked(ws, case):
    table, change, needle = TABLE_CASES[case]
    path = _edit_table(ws, table, change)
    r = invoke(["gt", "build", "--dataroot", ws / "data", "--version", "v1.0-mini", "--split", "all",
                "--out", ws / "o.json"])
    assert_one_line_error(r, str(path), needle)
    assert not (ws / "o.json").exists()


# ------------------------------------------------------------------------------------------ closed loop

@pytest.mark.parametrize("score, value", [
    ("score_penalty", 1.5), ("score_penalty", -0.1), ("score_composed", 1677.0), ("score_composed", -1.0),
    ("score_route", 100.5), ("score_route", -3.0),
])
def test_closedloop_scores_outside_their_range_are_refused(ws, score, value):
    rec = raw_record(1)
    rec["scores"][score] = value
    p = write_checkpoint(ws / "results" / "ck.json", [rec, raw_record(2)])
    assert_one_line_error(invoke(["closedloop", p, "--n-routes", "2"]), str(p), f"scores.{score}", str(value))


@pytest.mark.parametrize("save_name", ["../outside", "/etc", "a/../../b", "..", "x\\..\\y"])
def test_save_name_cannot_leave_metric_dir(ws, save_name):
    (ws / "metrics").mkdir(exist_ok=True)
    p = write_checkpoint(ws / "results" / "ck.json", [raw_record(1, save_name=save_name)])
    assert_one_line_error(invoke(["closedloop", p, "--n-routes", "1", "--metric-dir", ws / "metrics"]), str(p),
                          "save_name")


def test_save_name_link_out_of_metric_dir_is_refused(ws):
    (ws / "metrics").mkdir(exist_ok=True)
    (ws / "elsewhere").mkdir()
    (ws / "metrics" / "route1").symlink_to(ws / "elsewhere")
    p = write_checkpoint(ws / "results" / "ck.json", [raw_record(1, save_name="route1")])
    assert_one_line_error(invoke(["closedloop", p, "--n-routes", "1", "--metric-dir", ws / "metrics"]),
                          "outside --metric-dir")


# ---------------------------------------------------------------------------------------- ablation spec

@pytest.mark.parametrize("old, new, needle", [
    ('kind = "openloop"', 'kind = "openloop"\nprotcol = "vdrive"', "'protcol': unknown key (did you mean 'protocol'?)"),
    ('proposed = "A"', 'proposed = "A"\nvariant = []', "'variant': unknown key"),
    ('{ label = "A", predictions', '{ lable = "A", label = "A", predictions', "'lable': unknown key"),
    ("bootstrap = 0", "bootstrap = 0\nseed = -1", "'seed': must be >= 0"),
    ('groundtruth = "gt.json"', "groundtruth = 3", "'groundtruth'"),
    ("bootstrap = 0", "bootstrap = 1000000000000000", "outside 0..100000"),
], ids=["top-level typo", "axis typo", "variant typo", "negative seed", "groundtruth a number", "bootstrap 1e15"])
def test_ablation_spec_is_strict(ws, old, new, needle):
    spec = ws / "spec.toml"
    text = spec.read_text()
    assert old in text
    spec.write_text(text.replace(old, new, 1))
    assert_one_line_error(invoke(["ablation", spec, "--reports-dir", ws / "rep"]), str(spec), needle)
    assert not (ws / "rep").exists()


# ---------------------------------------------------------------------------------------- plot --out

@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<?xml")])
def test_plot_extension_chooses_the_format(ws, suffix, magic):
    tok = json.loads((ws / "gt.json").read_text())["samples"][0]["token"]
    out = ws / f"bev{suffix}"
    r = invoke(["plot", ws / "preds.json", "--gt", ws / "gt.json", "--token", tok, "--out", out])
    assert r.exit_code == 0, r.output
    assert out.read_bytes().startswith(magic)


@pytest.mark.parametrize("name", ["bev.jpg", "bev", "bev.png.bak", "bev.json"])
def test_plot_unknown_extension_is_refused(ws, name):
    r = invoke(["plot", ws / "preds.json", "--gt", ws / "gt.json", "--worst", "1", "--out", ws / name])
    assert_one_line_error(r, "extension", ".png, .pdf, .svg")
    assert not (ws / name).exists()


def test_workspace_is_valid(ws):
    """The cases above corrupt one thing each: the untouched workspace passes every reader."""
    for reader, (name, argv) in JSON_READERS.items():
        if reader == "protocol":
            continue  # a metrics file is not a protocol: that case only uses it as a JSON carrier
        r = invoke(argv(ws / name, ws.root))
        assert r.exit_code == 0, (name, r.output)
