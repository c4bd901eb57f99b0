"""``load_model_data(sweeps=False)`` leaves the camera sweeps unread and changes nothing else, and a
configuration without ``data.camera_sweep`` predicts the same from data read either way; ``world=``
(a camera world read once for several splits) gives the same data as reading it again."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vdrive_eval.model import pipeline  # noqa: E402
from vdrive_eval.model.data import load_model_data  # noqa: E402
from vdrive_eval.synth.camera import load_camera_world  # noqa: E402

from tests.model.conftest import small_camera_world  # noqa: E402

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return small_camera_world(tmp_path_factory.mktemp("sweeps") / "w", 3, seed=4, version=VERSION)


def _same_except(a, b, skip=()):
    for f in fields(a):
        if f.name in skip or f.name == "extras":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name
    assert np.array_equal(a.extras["rows"], b.extras["rows"])


@pytest.mark.parametrize("split", ["train", "val"])
def test_without_sweeps_only_the_sweeps_are_missing(world, split):
    full = load_model_data(world, split)
    lean = load_model_data(world, split, sweeps=False)
    assert full.sweep_image is not None and full.risky_sweep_image is not None
    assert full.sweep_image.shape == full.image.shape
    assert lean.sweep_image is None and lean.risky_sweep_image is None
    _same_except(full, lean, skip=("sweep_image", "risky_sweep_image"))


def test_a_world_read_once_gives_the_same_splits(world):
    camera = load_camera_world(world, VERSION, images=False)
    for split in ("train", "val"):
        shared = load_model_data(world, split, world=camera)
        assert shared.extras["world"] is camera
        _same_except(load_model_data(world, split), shared)


def test_a_config_without_camera_sweep_predicts_the_same_from_lean_data(world, tmp_path, one_thread):
    cfg = pipeline.load_config("tiny")
    assert not cfg["data"]["camera_sweep"]
    out = tmp_path / "run"
    pipeline.train(cfg, load_model_data(world, "train", sweeps=False), out, device="cpu", progress=False)
    loaded = pipeline.load_run(out)
    full = pipeline.predict(loaded, load_model_data(world, "val"))
    assert full and pipeline.predict(loaded, load_model_data(world, "val", sweeps=False)) == full
    # and `vdrive-eval run` (which reads the data without sweeps for this run) writes those predictions
    pipeline.run_command(str(out), str(world), "val", str(tmp_path / "p.json"))
    written = json.loads((tmp_path / "p.json").read_text())["predictions"]
    assert written == json.loads(json.dumps(full))
