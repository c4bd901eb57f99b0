"""benchmarks/camera_probe.py: its conditions change only the frames, and shuffling moves whole clips."""

from pathlib import Path

import numpy as np
import pytest

from vdrive_eval.model.data import history_index, random_model_data

from tests.conftest import load_script

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "camera_probe.py"


@pytest.fixture(scope="module")
def probe():
    return load_script(SCRIPT)


@pytest.mark.parametrize("n,seed", [(2, 0), (7, 1), (50, 3)])
def test_derangement_has_no_fixed_point(probe, n, seed):
    perm = probe.derangement(n, seed)
    assert sorted(perm.tolist()) == list(range(n))
    assert (perm != np.arange(n)).all()


def test_shuffled_samples_see_the_whole_clip_of_another_sample(probe):
    data = random_model_data(12, scene_length=4)
    perm = probe.derangement(len(data), 5)
    shuf = probe.with_images_of(data, perm)
    h_old, h_new = history_index(data, 3), history_index(shuf, 3)
    for i in range(len(data)):
        # sample i's frames are exactly the frames sample perm[i] sees
        assert np.array_equal(shuf.image[h_new[i]], data.image[h_old[perm[i]]])
    for name in ("prev_action", "prev_command", "ego_status", "trajectory"):
        assert np.array_equal(getattr(shuf, name), getattr(data, name))
    assert data.image is not shuf.image and np.array_equal(data.image, random_model_data(12, scene_length=4).image)


def test_mean_image_condition(probe):
    data = random_model_data(6)
    mean = data.image.mean(axis=0)
    out = probe.with_mean_image(data, mean)
    assert out.image.shape == data.image.shape and np.allclose(out.image, mean[None])
    assert np.array_equal(out.prev_action, data.prev_action) and not np.allclose(data.image, mean[None])
