"""Fixtures and helpers shared by the model tests."""

from __future__ import annotations

import io

import numpy as np
import pytest


@pytest.fixture()
def one_thread():
    """torch on one thread for the test (tiny matrices: thread hand-offs on a shared 2-core machine cost
    far more than the arithmetic); the caller's count is restored after it."""
    import torch  # noqa: PLC0415

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def small_camera_world(root, scenes: int, seed: int, version: str = "v1.0-mini", scene_length=(6, 8)):
    """A synthetic dataroot of ``scenes`` scenes at ``root`` with its camera world rendered small
    (48 x 96): what the model tests train and predict on. Returns ``root``."""
    from vdrive_eval.synth.camera import render_camera  # noqa: PLC0415
    from vdrive_eval.synth.dataset import write_dataset  # noqa: PLC0415

    write_dataset(root, scenes, seed=seed, version=version, scene_length=scene_length)
    render_camera(root, version, height=48, width=96)
    return root


def rewrite_npz(path, edit) -> None:
    """Load the ``.npz`` at ``path``, let ``edit`` change its dict of arrays, and write it back."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    path.write_bytes(buf.getvalue())
