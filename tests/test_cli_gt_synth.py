"""`vdrive-eval synth` and `vdrive-eval gt build` through click's CliRunner."""

from __future__ import annotations

import json
import sys

import pytest
from click.testing import CliRunner

from vdrive_eval.cli import main
from vdrive_eval.io.files import read_json


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    result = CliRunner().invoke(main, ["synth", "--out", str(root), "--scenes", "2", "--seed", "3",
                                       "--val-fraction", "0.5"])
    assert result.exit_code == 0, result.output
    assert "2 scenes (1 val)" in result.output
    return root


def test_synth_then_gt_build_in_both_frames(synth_root, tmp_path):
    for frame in ("ego", "lidar_top"):
        out = tmp_path / f"gt_{frame}.json"
        result = CliRunner().invoke(main, ["gt", "build", "--dataroot", str(synth_root), "--split", "mini_val",
                                           "--frame", frame, "--out", str(out)])
        assert result.exit_code == 0, result.output
        gt = read_json(out)
        assert gt["frame"] == frame and {s["scene"] for s in gt["samples"]} == {"scene-0103"}
        assert f"{len(gt['samples'])} samples from 1 scenes (mini_val)" in result.output
    ego, lidar = read_json(tmp_path / "gt_ego.json"), read_json(tmp_path / "gt_lidar_top.json")
    assert [s["command"] for s in ego["samples"]] == [s["command"] for s in lidar["samples"]]


def test_gt_build_decimals(synth_root, tmp_path):
    out = tmp_path / "gt.json"
    assert CliRunner().invoke(main, ["gt", "build", "--dataroot", str(synth_root), "--decimals", "1",
                                     "--out", str(out)]).exit_code == 0
    x = read_json(out)["samples"][0]["ego_future"][0][0]
    assert x == round(x, 1)


def test_bad_dataroot_missing_table_and_bad_split_exit_2(synth_root, tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["gt", "build", "--dataroot", str(tmp_path / "nope"), "--out", str(tmp_path / "g.json")])
    assert result.exit_code == 2 and "nope: dataroot folder not found" in result.output
    assert "Traceback" not in result.output
    broken = tmp_path / "broken" / "v1.0-trainval"
    broken.mkdir(parents=True)
    for p in (synth_root / "v1.0-trainval").glob("*.json"):
        if p.name != "ego_pose.json":
            (broken / p.name).write_bytes(p.read_bytes())
    result = runner.invoke(main, ["gt", "build", "--dataroot", str(broken.parent), "--out", str(tmp_path / "g.json")])
    assert result.exit_code == 2 and "ego_pose.json: missing nuScenes table" in result.output
    result = runner.invoke(main, ["gt", "build", "--dataroot", str(synth_root), "--version", "v1.0-mini",
                                  "--out", str(tmp_path / "g.json")])
    assert result.exit_code == 2 and "v1.0-mini: version folder not found" in result.output
    result = runner.invoke(main, ["gt", "build", "--dataroot", str(synth_root), "--split", "minival",
                                  "--out", str(tmp_path / "g.json")])
    assert result.exit_code == 2 and "minival" in result.output
    assert not (tmp_path / "g.json").exists()


def test_synth_camera_without_the_camera_module_exits_2(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "vdrive_eval.synth.camera", None)  # import now fails as if absent
    result = CliRunner().invoke(main, ["synth", "--out", str(tmp_path), "--scenes", "1", "--camera"])
    assert result.exit_code == 2
    assert "--camera needs vdrive_eval.synth.camera" in result.output
    assert (tmp_path / "v1.0-trainval" / "scene.json").exists()  # the tables are written first


def test_synth_camera_calls_render_camera(tmp_path, monkeypatch):
    import types

    calls = []
    fake = types.ModuleType("vdrive_eval.synth.camera")
    fake.render_camera = lambda dataroot, version, sweep_s: calls.append((str(dataroot), version, sweep_s))
    monkeypatch.setitem(sys.modules, "vdrive_eval.synth.camera", fake)
    result = CliRunner().invoke(main, ["synth", "--out", str(tmp_path), "--scenes", "1", "--version", "v1.0-x",
                                       "--camera"])
    assert result.exit_code == 0, result.output
    assert calls == [(str(tmp_path), "v1.0-x", 1 / 12)]  # the camera sweep of nuScenes' 12 Hz by default
    result = CliRunner().invoke(main, ["synth", "--out", str(tmp_path), "--scenes", "1", "--version", "v1.0-x",
                                       "--camera", "--camera-sweep-s", "0"])
    assert result.exit_code == 0, result.output
    assert calls[1:] == [(str(tmp_path), "v1.0-x", 0.0)]


def test_synth_rejects_bad_arguments(tmp_path):
    runner = CliRunner()
    assert runner.invoke(main, ["synth", "--out", str(tmp_path), "--scenes", "0"]).exit_code == 2
    result = runner.invoke(main, ["synth", "--out", str(tmp_path), "--scenes", "1", "--version", "a/b"])
    assert result.exit_code == 2 and "bad version name" in result.output
    result = runner.invoke(main, ["synth", "--out", str(tmp_path), "--scenes", "1", "--scene-length", "9", "5"])
    assert result.exit_code == 2 and "bad scene length range" in result.output


def test_synth_scene_length(tmp_path):
    result = CliRunner().invoke(main, ["synth", "--out", str(tmp_path), "--scenes", "2", "--scene-length", "7", "7"])
    assert result.exit_code == 0 and "14 samples" in result.output


@pytest.mark.parametrize("args", [["synth", "--help"], ["gt", "--help"], ["gt", "build", "--help"]])
def test_help_has_an_example(args):
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0 and "Example" in result.output


def test_written_files_are_strict_json(synth_root):
    text = (synth_root / "v1.0-trainval" / "sample.json").read_text()
    assert isinstance(json.loads(text), list)


def test_dataroot_defaults_are_one_set():
    """gt build, openloop --dataroot and synth share their version/split defaults (shown in --help)."""
    runner = CliRunner()
    for args in (["gt", "build", "--help"], ["openloop", "--help"], ["synth", "--help"]):
        text = " ".join(runner.invoke(main, args).output.split())
        assert "default: v1.0-trainval" in text, args
    for args in (["gt", "build", "--help"], ["openloop", "--help"]):
        assert "default: val" in " ".join(runner.invoke(main, args).output.split()), args
