"""``gt build --jobs N``: scenes built by N forked workers, handed back in scene order, so the file
is the same bytes for every N (JSON) or the same members (``.npz``), and the first bad scene in
scene order is the one named."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import pytest
from click.testing import CliRunner

from vdrive_eval.cli import main
from vdrive_eval.errors import InputError, input_error
from vdrive_eval.io import nuscenes
from vdrive_eval.io.nuscenes import write_groundtruth_file
from vdrive_eval.synth.dataset import write_dataset

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth")
    write_dataset(root, 5, seed=8, version=VERSION, val_fraction=0.4, scene_length=(4, 8))
    return root


def members(path: Path) -> list[tuple]:
    with zipfile.ZipFile(path) as z:
        return [(i.filename, i.file_size, i.CRC, z.read(i.filename)) for i in z.infolist()]


@pytest.mark.parametrize("out", ["gt.json", "gt.npz"])
def test_every_jobs_value_writes_the_same_file(root, tmp_path, out):
    ref = tmp_path / f"ref-{out}"
    counts = write_groundtruth_file(root, VERSION, ref, jobs=1)
    assert counts.samples > 20 and len(counts.scenes) == 5
    for jobs in (2, 3, 8):  # 8: more workers than scenes
        got = tmp_path / f"jobs{jobs}-{out}"
        c = write_groundtruth_file(root, VERSION, got, jobs=jobs)
        assert (c.samples, c.agents, c.scenes) == (counts.samples, counts.agents, counts.scenes)
        if out.endswith(".json"):
            assert got.read_bytes() == ref.read_bytes()
        else:
            assert members(got) == members(ref)
    if out.endswith(".json"):
        assert any("map" in s for s in json.loads(ref.read_text())["samples"])  # the map layers went through workers


def test_the_scenes_are_built_in_worker_processes(root, tmp_path, monkeypatch):
    log = tmp_path / "pids"
    real = nuscenes._scene_groundtruth

    def logged(*a, **k):
        with open(log, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        return real(*a, **k)

    monkeypatch.setattr(nuscenes, "_scene_groundtruth", logged)  # the forked workers inherit it
    write_groundtruth_file(root, VERSION, tmp_path / "gt.json", jobs=2)
    pids = log.read_text().split()
    assert len(pids) == 5 and str(os.getpid()) not in pids and len(set(pids)) <= 2


@pytest.mark.parametrize("jobs", [1, 2, 4])
@pytest.mark.parametrize("out", ["gt.json", "gt.npz"])
def test_the_first_bad_scene_in_scene_order_is_named(root, tmp_path, monkeypatch, jobs, out):
    real = nuscenes._scene_groundtruth
    names = []

    def failing(t, scene, *a, **k):
        name = t.field("scene", scene, "name")
        if not names:
            names.extend(t.field("scene", sc, "name") for sc in t.rows["scene"])
        if name in names[2:]:  # the third scene and every one after it
            raise input_error("cannot be built", "scene.json", f"scene {name!r}")
        return real(t, scene, *a, **k)

    monkeypatch.setattr(nuscenes, "_scene_groundtruth", failing)
    with pytest.raises(InputError) as err:
        write_groundtruth_file(root, VERSION, tmp_path / out, jobs=jobs)
    scenes = json.loads((root / VERSION / "scene.json").read_text())
    assert str(err.value) == f"scene.json: scene {scenes[2]['name']!r}: cannot be built"
    assert not (tmp_path / out).exists()


def test_cli_jobs(root, tmp_path):
    outs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"gt{jobs}.json"
        r = CliRunner().invoke(main, ["gt", "build", "--dataroot", str(root), "--version", VERSION, "--split", "all",
                                      "--out", str(out), "--jobs", jobs], catch_exceptions=False)
        assert r.exit_code == 0, r.output
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    r = CliRunner().invoke(main, ["gt", "build", "--dataroot", str(root), "--version", VERSION, "--out",
                                  str(tmp_path / "x.json"), "--jobs", "0"])
    assert r.exit_code == 2 and "--jobs" in r.output and not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("out, step", [("gt.json", "sample_line"), ("gt.npz", "convert_chunk")])
def test_the_lines_and_chunks_are_made_in_the_workers(root, tmp_path, monkeypatch, out, step):
    """With --jobs the workers also encode each sample's JSON line (or convert each scene for the compact
    form), so that the writer only writes: the parent process never runs that step."""
    from vdrive_eval.io import nuscenes_stream

    log = tmp_path / "pids"
    real = getattr(nuscenes_stream, step)

    def logged(*a, **k):
        with open(log, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        return real(*a, **k)

    monkeypatch.setattr(nuscenes_stream, step, logged)
    counts = write_groundtruth_file(root, VERSION, tmp_path / out, jobs=2)
    pids = log.read_text().split()
    assert len(pids) == (counts.samples if out == "gt.json" else 5)  # a line per sample, a chunk per scene
    assert str(os.getpid()) not in pids


def test_a_sample_the_conversion_refuses_is_named_as_with_one_process(root, tmp_path, monkeypatch):
    """A record the strict conversion refuses (built fine, converted in a worker) raises the error of the
    whole conversion, as one process does; nothing is written."""
    real = nuscenes._scene_groundtruth

    def odd(t, scene, *a, **k):
        records = real(t, scene, *a, **k)
        if t.field("scene", scene, "name") == t.rows["scene"][3]["name"]:
            records[1]["command"] = "sideways"
        return records

    monkeypatch.setattr(nuscenes, "_scene_groundtruth", odd)
    said = []
    for jobs in (1, 2, 3):
        with pytest.raises(InputError) as err:
            write_groundtruth_file(root, VERSION, tmp_path / "gt.npz", jobs=jobs)
        said.append(str(err.value))
        assert not (tmp_path / "gt.npz").exists()
    assert "'command'" in said[0] and "sideways" in said[0] and str(tmp_path / "gt.npz") in said[0]
    assert said == [said[0]] * 3
