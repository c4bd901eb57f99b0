"""Camera-world and reward-data files: a missing key, a wrong type, a truncated or foreign .npz is one
line naming the file (and the array or field), exit 2, for the commands that read them."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from vdrive_eval.cli import main
from vdrive_eval.errors import InputError

from tests.model.conftest import rewrite_npz, small_camera_world

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def world_root(tmp_path_factory):
    return small_camera_world(tmp_path_factory.mktemp("badworld"), 2, seed=0, version=VERSION)


def _copy(root, tmp_path):
    dst = tmp_path / "world"
    shutil.copytree(root, dst)
    return dst


def _scene_npz(root):
    return sorted((root / VERSION / "vdrive_camera").glob("*.npz"))[0]


def _one_line(result):
    assert result.exit_code == 2, result.output
    err = result.stderr.strip()
    assert "Traceback" not in result.output and len(err.splitlines()) == 1, err
    return err


def _commands(root, tmp_path):
    return {"rewards": ["rewards", "build", "--data", str(root), "--out", str(tmp_path / "rw")],
            "train": ["train", "--config", "tiny", "--data", str(root), "--out", str(tmp_path / "run"), "--quiet"]}


@pytest.mark.parametrize("command", ["rewards", "train"])
@pytest.mark.parametrize("damage, words", [
    (lambda a: a.pop("u_mean"), "has no array 'u_mean'"),
    (lambda a: a.__setitem__("future_xy", a["future_xy"].astype(str)), "field 'future_xy': has dtype <U"),
    (lambda a: a.__setitem__("command", a["command"].astype(np.float64)), "field 'command': has dtype float64"),
    (lambda a: a.__setitem__("seg", a["seg"][:, :1]), "field 'seg': has shape"),
    (lambda a: a.__setitem__("risky_rgb", a["risky_rgb"][:, :, :10]), "field 'risky_rgb': has shape"),
    (lambda a: a.__setitem__("tokens", a["tokens"][:-1]), "expected (N - 1,)"),
    (lambda a: a["speed_mps"].__setitem__(0, np.nan), "field 'speed_mps': holds NaN"),
], ids=["missing-key", "strings", "float-command", "seg-channels", "image-width", "short-tokens", "nan"])
def test_a_bad_scene_array_is_one_line(world_root, tmp_path, command, damage, words):
    root = _copy(world_root, tmp_path)
    npz = _scene_npz(root)
    rewrite_npz(npz, damage)
    n = len(np.load(_scene_npz(world_root))["tokens"])
    words = words.replace("N - 1", f"{n - 1}")
    err = _one_line(CliRunner().invoke(main, _commands(root, tmp_path)[command]))
    assert npz.name in err and words in err, err


@pytest.mark.parametrize("damage, words", [
    (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]), "not a readable zip archive"),
    (lambda p: p.write_bytes(b""), "not a readable zip archive"),
    (lambda p: p.write_text('{"not": "an npz"}'), "not a readable zip archive"),
    (lambda p: np.savez(p, x=np.zeros(3)), "has no array 'tokens'"),
    (lambda p: np.savez(p, **{k: np.array(["a"], dtype=object) for k in ("tokens",)}),
     "array 'tokens' holds Python objects, which are never unpickled"),
], ids=["truncated", "empty", "json", "foreign-npz", "object-array"])
def test_a_truncated_or_foreign_scene_file_is_one_line(world_root, tmp_path, damage, words):
    root = _copy(world_root, tmp_path)
    npz = _scene_npz(root)
    damage(npz)
    err = _one_line(CliRunner().invoke(main, _commands(root, tmp_path)["rewards"]))
    assert npz.name in err and words in err, err


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.__setitem__("width", "96"), "width"),
    (lambda d: d.__setitem__("horizon_steps", True), "horizon_steps"),
    (lambda d: d.pop("calibrated_sensor"), "calibrated_sensor"),
    (lambda d: d.__setitem__("scenes", {"a": 1}), "scenes"),
    (lambda d: d["scenes"][0].__setitem__("n_samples", "7"), "n_samples"),
    (lambda d: d["scenes"][0].__setitem__("name", "../../etc"), "name"),
], ids=["width-string", "horizon-bool", "no-camera", "scenes-object", "n-samples-string", "name-escapes"])
def test_a_bad_camera_index_is_one_line(world_root, tmp_path, edit, field):
    root = _copy(world_root, tmp_path)
    index = root / VERSION / "vdrive_camera.json"
    doc = json.loads(index.read_text())
    edit(doc)
    index.write_text(json.dumps(doc))
    for command in ("rewards", "train"):
        err = _one_line(CliRunner().invoke(main, _commands(root, tmp_path)[command]))
        assert "vdrive_camera.json" in err and f"field '{field}'" in err, err


@pytest.fixture(scope="module")
def reward_files(world_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("rw") / "rw"
    r = CliRunner().invoke(main, ["rewards", "build", "--data", str(world_root), "--out", str(out)])
    assert r.exit_code == 0, r.output
    return out.with_name("rw.npz"), out.with_name("rw.json")


@pytest.mark.parametrize("damage, words", [
    (lambda p: rewrite_npz(p, lambda a: a.pop("done")), "has no array 'done'"),
    (lambda p: rewrite_npz(p, lambda a: a.__setitem__("action", a["action"].astype(str))), "field 'action': has dtype"),
    (lambda p: rewrite_npz(p, lambda a: a.__setitem__("trajectory", a["trajectory"][:, :3])), "field 'trajectory'"),
    (lambda p: rewrite_npz(p, lambda a: a.__setitem__("source", np.full(len(a["source"]), "oracle"))),
     "field 'source': holds 'oracle'"),
    (lambda p: p.write_bytes(p.read_bytes()[:100]), "not a readable zip archive"),
    (lambda p: np.savez(p, reward=np.zeros(3)), "has no array"),
], ids=["missing-key", "strings", "short-horizon", "unknown-source", "truncated", "foreign"])
def test_a_bad_reward_dataset_is_refused_naming_the_file(reward_files, tmp_path, damage, words):
    from vdrive_eval.model.reward_data import load_reward_dataset

    npz, js = (tmp_path / "rw.npz", tmp_path / "rw.json")
    shutil.copyfile(reward_files[0], npz)
    shutil.copyfile(reward_files[1], js)
    load_reward_dataset(js)  # intact copy reads
    damage(npz)
    with pytest.raises(InputError) as exc:
        load_reward_dataset(js)
    msg = str(exc.value)
    assert "\n" not in msg and "rw.npz" in msg and words in msg, msg


def test_a_reward_header_with_a_wrong_type_is_refused(reward_files, tmp_path):
    from vdrive_eval.model.reward_data import load_reward_dataset

    shutil.copyfile(reward_files[0], tmp_path / "rw.npz")
    header = json.loads(reward_files[1].read_text())
    header["n_transitions"] = str(header["n_transitions"])
    (tmp_path / "rw.json").write_text(json.dumps(header))
    with pytest.raises(InputError, match=r"rw.json: field 'n_transitions': expected an integer"):
        load_reward_dataset(tmp_path / "rw.json")


@pytest.mark.parametrize("arrays, words", [
    ({"action": np.zeros((1, 3))}, "has no array 'sample_token'"),
    ({"sample_token": np.array(["x"]), "action": np.zeros((1, 2)), "trajectory": np.zeros((1, 6, 2))},
     "field 'action': has shape (1, 2)"),
    ({"sample_token": np.array(["x"]), "action": np.array([["a", "b", "c"]]), "trajectory": np.zeros((1, 6, 2))},
     "field 'action': has dtype"),
    ({"sample_token": np.array(["x"]), "action": np.full((1, 3), np.inf), "trajectory": np.zeros((1, 6, 2))},
     "field 'action': holds NaN or infinite"),
], ids=["missing-key", "shape", "strings", "inf"])
def test_a_bad_vla_pairs_file_is_one_line(world_root, tmp_path, arrays, words):
    pairs = tmp_path / "pairs.npz"
    np.savez(pairs, **arrays)
    err = _one_line(CliRunner().invoke(main, ["rewards", "build", "--data", str(world_root), "--out",
                                              str(tmp_path / "rw"), "--vla-pairs", str(pairs)]))
    assert "pairs.npz" in err and words in err, err
