"""The WorldModel protocol and its first implementation, the synthetic renderer."""

from __future__ import annotations

import numpy as np
import pytest

from vdrive_eval.errors import InputError
from vdrive_eval.model.world_model import WorldModel
from vdrive_eval.synth.camera import load_camera_world
from vdrive_eval.synth.world_model import SyntheticWorldModel

from tests.model.conftest import small_camera_world

VERSION = "v1.0-mini"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = small_camera_world(tmp_path_factory.mktemp("wm"), 2, seed=3, version=VERSION)
    return root, load_camera_world(root, VERSION, images=True)


def test_the_synthetic_renderer_is_a_world_model(world):
    assert isinstance(SyntheticWorldModel(world[0], VERSION), WorldModel)


def test_rolling_out_the_risky_controls_reproduces_every_risky_frame(world):
    """Two independent paths to the same pixels: the camera world's risky frame (rendered while the
    world was written) and the world model driving the recorded risky controls from the sample."""
    root, w = world
    wm = SyntheticWorldModel(root, VERSION)
    a = w.arrays
    for k in range(len(w)):
        frames = wm.rollout(w.images[k][None], a["risky_u"][k], str(a["tokens"][k]))
        assert frames.shape == (6, 48, 96, 3) and frames.dtype == np.uint8
        assert np.array_equal(frames[a["risky_view_step"][k] - 1], a["risky_rgb"][k]), k


def test_other_controls_give_other_frames(world):
    root, w = world
    wm = SyntheticWorldModel(root, VERSION)
    tok = str(w.arrays["tokens"][0])
    left = wm.rollout(w.images[0][None], np.tile([0.8, 0.5, 0.0], (4, 1)), tok)
    right = wm.rollout(w.images[0][None], np.tile([-0.8, 0.5, 0.0], (4, 1)), tok)
    assert not np.array_equal(left[-1], right[-1])
    assert np.array_equal(left[0], wm.rollout(w.images[0][None], np.tile([0.8, 0.5, 0.0], (1, 1)), tok)[0])


@pytest.mark.parametrize("frames, actions, sample, words", [
    (np.zeros((1, 10, 10, 3), np.uint8), np.zeros((2, 3)), None, "frames have shape"),
    (None, np.zeros((2, 2)), None, "actions have shape"),
    (None, np.full((2, 3), np.nan), None, "actions have shape"),
    (None, np.zeros((2, 3)), "nope", "sample 'nope' is not in the camera world"),
])
def test_bad_rollout_inputs_are_input_errors(world, frames, actions, sample, words):
    root, w = world
    wm = SyntheticWorldModel(root, VERSION)
    frames = w.images[:1] if frames is None else frames
    sample = str(w.arrays["tokens"][0]) if sample is None else sample
    with pytest.raises(InputError, match=words):
        wm.rollout(frames, actions, sample)
