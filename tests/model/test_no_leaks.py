"""VDRive sees no future at inference, and does see its camera.

* Every future field of the data (targets, risky counterfactuals, the next-sample index) replaced by
  junk leaves the predictions bit-identical.
* In a camera world, a scene's first sample has no previous sample: junk in its own (future) control,
  command and futures leaves its prediction unchanged (it used to be its "previous action"), while
  the next sample, whose previous action that control is, moves.
* Blanking the images moves the predictions.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vdrive_eval.model import pipeline  # noqa: E402
from vdrive_eval.model.data import load_model_data, random_model_data  # noqa: E402

from tests.model.conftest import rewrite_npz, small_camera_world  # noqa: E402

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("leaks") / "tiny"
    pipeline.train(pipeline.load_config("tiny"), random_model_data(48), out, device="cpu", progress=False)
    return pipeline.load_run(out)


def _junk_future(data, seed=7):
    rng = np.random.default_rng(seed)
    n = len(data)
    for name in ("action", "risky_action"):
        setattr(data, name, rng.uniform(-1, 1, getattr(data, name).shape).astype(np.float32))
    for name in ("trajectory", "risky_trajectory"):
        setattr(data, name, rng.normal(0, 30, getattr(data, name).shape).astype(np.float32))
    data.heading = rng.uniform(-3, 3, data.heading.shape).astype(np.float32)
    data.command = rng.integers(0, 3, n)
    for name in ("risky_image", "seg", "risky_seg"):
        setattr(data, name, rng.random(getattr(data, name).shape, dtype=np.float32))
    data.has_risky = rng.random(n) < 0.5
    data.next_index = np.where(rng.random(n) < 0.5, rng.integers(0, n, n), -1)
    return data


def test_junk_in_every_future_field_leaves_predictions_identical(tiny):
    base = pipeline.predict(tiny, random_model_data(12, seed=1))
    junk = _junk_future(random_model_data(12, seed=1))
    assert pipeline.predict(tiny, junk) == base


def test_blank_images_change_the_predictions(tiny):
    val = random_model_data(12, seed=1)
    base = pipeline.predict(tiny, val)
    blank = random_model_data(12, seed=1)
    blank.image[:] = val.image.mean(axis=0, keepdims=True)  # the mean image everywhere
    after = pipeline.predict(tiny, blank)
    moved = [t for t in val.tokens if base[t]["trajectory"] != after[t]["trajectory"]]
    assert len(moved) == len(val.tokens), moved


# ------------------------------------------------------------------------------------- camera world

@pytest.fixture(scope="module")
def world_run(tmp_path_factory):
    torch.set_num_threads(1)
    root = small_camera_world(tmp_path_factory.mktemp("leakworld"), 3, seed=1, version=VERSION, scene_length=(8, 10))
    out = root.parent / "run"
    pipeline.train(pipeline.load_config("tiny"), load_model_data(str(root), "train"), out, device="cpu",
                   progress=False)
    return root, pipeline.load_run(out)


def test_a_scene_start_does_not_see_its_own_future_as_the_previous_action(world_run, tmp_path):
    root, loaded = world_run
    base = pipeline.predict(loaded, load_model_data(str(root), "all"))
    copy = tmp_path / "world"
    shutil.copytree(root, copy)

    def junk_first_sample(a):
        a["u_mean"][0] = [0.9, 1.0, 1.0]
        a["u"][0] = [0.9, 1.0, 1.0]
        a["command"][0] = (a["command"][0] + 1) % 3
        a["command_onehot"][0] = np.roll(a["command_onehot"][0], 1)
        a["future_xy"][0] = a["future_xy"][0] * -3.0 + 7.0
        a["future_yaw"][0] += 1.0
        a["future_u"][0] = 1.0
        a["risky_xy"][0] += 5.0
        a["risky_u"][0] = 1.0

    scenes = sorted((copy / VERSION / "vdrive_camera").glob("*.npz"))
    for npz in scenes:
        rewrite_npz(npz, junk_first_sample)
    data = load_model_data(str(copy), "all")
    after = pipeline.predict(loaded, data)
    first = [t for t, has in zip(data.tokens, data.has_prev) if not has]
    second = [data.tokens[i + 1] for i, t in enumerate(data.tokens) if t in first]
    assert len(first) == len(scenes) == 3
    assert all(after[t] == base[t] for t in first)
    # the junk is live: the next sample's previous action and command are that control and command
    assert any(after[t] != base[t] for t in second)


@pytest.mark.parametrize("how", ["vla", "pair"])
def test_reward_dataset_states_do_not_encode_the_action_being_scored(tiny, how):
    """``rewards.state_trajectory: vla``: a sample's annotated, risky and VLA pairs share one state,
    conditioned on the VLA's prediction, which junk in the pairs' trajectories does not move;
    ``pair`` (the earlier behaviour) conditions each state on its own trajectory."""
    from vdrive_eval.model.runtime import Runtime
    from vdrive_eval.model.stages.reward_dataset import build_reward_dataset

    cfg = pipeline.load_config("tiny", {"rewards": {"state_trajectory": how}})
    data = random_model_data(12, seed=1)
    _, _, table = build_reward_dataset(cfg, data, Runtime("cpu"), None, tiny.models, 0)
    src = table["source"]
    ann, risky, vla = (table["codes"][src == i] for i in range(3))
    junk = random_model_data(12, seed=1)
    junk.trajectory = junk.trajectory * -2.0 + 5.0
    junk.risky_trajectory = junk.risky_trajectory * 3.0
    _, _, table2 = build_reward_dataset(cfg, junk, Runtime("cpu"), None, tiny.models, 0)
    if how == "vla":
        assert np.array_equal(ann, vla) and np.array_equal(ann, risky)
        assert np.array_equal(table["codes"], table2["codes"])
    else:
        assert not np.array_equal(ann, risky)
        assert not np.array_equal(table["codes"], table2["codes"])
