"""CVQ-VAE: quantizer maths, straight-through gradients, dead-code restarts, a tiny training run."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vdrive_eval.errors import InputError  # noqa: E402
from vdrive_eval.model.cvqvae import (  # noqa: E402
    CVQVAE,
    CVQVAEConfig,
    Quantizer,
    evaluate,
    load_cvqvae,
    save_cvqvae,
    train_cvqvae,
)


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def road_scenes(n: int, h: int = 32, w: int = 64, seed: int = 0):
    """Images of a road (grey trapezoid on green) whose centre shifts; seg = [road, borders]."""
    rng = np.random.default_rng(seed)
    rows = np.arange(h)[:, None]
    cols = np.arange(w)[None, :]
    images = np.zeros((n, 3, h, w), np.float32)
    segs = np.zeros((n, 2, h, w), np.float32)
    trajs = np.zeros((n, 6, 2), np.float32)
    for i in range(n):
        shift = rng.uniform(-12, 12)
        top = h * 0.3
        frac = np.clip((rows - top) / (h - top), 0, 1)
        centre = w / 2 + shift * frac
        half = 2 + 22 * frac
        road = (rows >= top) & (np.abs(cols - centre) <= half)
        border = road & (np.abs(np.abs(cols - centre) - half) < 1.5)
        images[i, 0] = np.where(road, 0.5, 0.1)
        images[i, 1] = np.where(road, 0.5, 0.6)
        images[i, 2] = np.where(road, 0.5, 0.1)
        images[i] += rng.normal(0, 0.03, size=(3, h, w)).astype(np.float32)
        segs[i, 0], segs[i, 1] = road, border
        trajs[i, :, 0] = np.linspace(2, 12, 6)
        trajs[i, :, 1] = -shift * np.linspace(0.05, 0.3, 6)
    return images, segs, trajs


SMALL = CVQVAEConfig(hidden=16, code_dim=8, codebook_size=16, n_down=2, restart_every=10)


def test_nearest_code_matches_brute_force():
    torch.manual_seed(0)
    q = Quantizer(7, 3)
    flat = torch.randn(50, 3)
    brute = torch.stack([((q.codebook - x) ** 2).sum(1).argmin() for x in flat])
    assert torch.equal(q.nearest(flat), brute)


def test_losses_and_straight_through_gradients():
    torch.manual_seed(0)
    q = Quantizer(4, 2)
    z_e = torch.randn(1, 2, 3, 3, requires_grad=True)
    z_st, z_q, codes, cb, cm = q(z_e)
    expected = ((q.codebook[codes.flatten()] - z_e.detach().permute(0, 2, 3, 1).reshape(-1, 2)) ** 2).mean()
    assert torch.allclose(cb, expected) and torch.allclose(cm, expected)
    assert torch.allclose(z_st, z_q)  # forward value is the code
    # straight-through: d(sum z_st)/d z_e = 1 everywhere
    (g,) = torch.autograd.grad(z_st.sum(), z_e)
    assert torch.allclose(g, torch.ones_like(g))
    # codebook loss moves only the codebook; commitment only the encoder output
    g_cb = torch.autograd.grad(cb, [q.codebook, z_e], allow_unused=True)
    assert g_cb[0] is not None and g_cb[0].abs().sum() > 0 and g_cb[1] is None
    g_cm = torch.autograd.grad(cm, [q.codebook, z_e], allow_unused=True)
    assert g_cm[0] is None and g_cm[1].abs().sum() > 0


def test_dead_codes_are_reseeded_from_encoder_outputs():
    q = Quantizer(4, 2, dead_share=0.5)
    q.usage.copy_(torch.tensor([0.7, 0.3, 0.0, 0.0]))  # threshold 0.5/4 = 0.125: codes 2, 3 dead
    before = q.codebook.detach().clone()
    z_e = torch.full((1, 2, 2, 2), 5.0)
    assert q.restart_dead(z_e, torch.Generator().manual_seed(0)) == 2
    assert torch.equal(q.codebook[:2], before[:2])
    assert torch.allclose(q.codebook[2:], torch.full((2, 2), 5.0), atol=1e-2)


def test_training_reduces_loss_and_uses_codebook():
    images, segs, trajs = road_scenes(40)
    model, hist = train_cvqvae(images[:32], segs[:32], trajs[:32], SMALL, steps=80, batch_size=8, lr=3e-3, seed=0)
    first = np.mean([h["total"] for h in hist[:5]])
    last = np.mean([h["total"] for h in hist[-5:]])
    assert last < 0.6 * first
    metrics = evaluate(model, images[32:], segs[32:], trajs[32:])
    assert metrics["iou_drivable"] > 0.6
    assert metrics["used_codes"] + metrics["dead_codes"] == 16
    assert 1.0 <= metrics["perplexity"] <= 16.0
    assert metrics["used_codes"] >= 2


def test_encode_decode_shapes_and_save_load(tmp_path):
    torch.manual_seed(0)
    model = CVQVAE(SMALL).eval()
    images, _, trajs = road_scenes(3)
    codes = model.encode(torch.tensor(images), torch.tensor(trajs))
    assert codes.shape == (3, 8, 16) and codes.dtype == torch.int64
    probs = model.decode_codes(codes)
    assert probs.shape == (3, 2, 32, 64) and float(probs.min()) >= 0 and float(probs.max()) <= 1
    path = save_cvqvae(tmp_path / "cvqvae.pt", model)
    back = load_cvqvae(path)
    assert torch.equal(back.encode(torch.tensor(images), torch.tensor(trajs)), codes)


def test_conditioning_on_trajectory_changes_latents():
    torch.manual_seed(0)
    model = CVQVAE(SMALL).eval()
    images, _, trajs = road_scenes(1)
    img = torch.tensor(images)
    a = model.encode_continuous(img, torch.tensor(trajs))
    b = model.encode_continuous(img, torch.tensor(trajs) + 5.0)
    assert not torch.allclose(a, b)


def test_bad_shapes_raise_input_error():
    model = CVQVAE(SMALL)
    with pytest.raises(InputError, match="multiples of 4"):
        model(torch.zeros(1, 3, 30, 64), torch.zeros(1, 6, 2))
    with pytest.raises(InputError, match="trajectory"):
        model(torch.zeros(1, 3, 32, 64), torch.zeros(1, 5, 2))
    with pytest.raises(InputError, match="codes"):
        model.decode_codes(torch.full((1, 8, 16), 16))
    with pytest.raises(InputError, match="recon_reduction"):
        CVQVAEConfig(recon_reduction="max")


def test_restart_revives_a_collapsed_codebook():
    """All but one code far from the data: only code 0 is ever chosen until the restart re-seeds the rest."""
    torch.manual_seed(0)
    q = Quantizer(8, 2, usage_decay=0.5, dead_share=0.5).train()
    with torch.no_grad():
        q.codebook.copy_(torch.full((8, 2), 1e3))
        q.codebook[0] = 0.0
    z_e = torch.randn(4, 2, 4, 4)
    for _ in range(5):
        codes = q(z_e)[2]
    assert codes.unique().tolist() == [0]
    assert q.restart_dead(z_e, torch.Generator().manual_seed(0)) == 7
    assert len(q(z_e)[2].unique()) >= 6


def test_restarts_use_more_codes_than_no_restarts_in_training():
    images, segs, trajs = road_scenes(32)
    import dataclasses
    used = {}
    for every in (10, 0):
        cfg = dataclasses.replace(SMALL, restart_every=every)
        model, _ = train_cvqvae(images, segs, trajs, cfg, steps=80, batch_size=8, lr=3e-3, seed=0)
        used[every] = evaluate(model, images, segs, trajs)["used_codes"]
    assert used[10] > used[0]
