"""Refinement head: the residual equation, its variants, and that it learns."""

import pytest
import torch

from vdrive_eval.model.refine import REFINERS, RefinementHead, make_refiner

torch.set_num_threads(1)


def _inputs(b=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, 6, 2, generator=g), torch.rand(b, 2, 3, generator=g)


@pytest.mark.parametrize("kind", ["transformer", "lstm", "gru"])
def test_zero_decoder_returns_c_unchanged(kind):
    torch.manual_seed(0)
    head = make_refiner(kind, d_traj=8, d_action=8, layers=1, heads=2)
    with torch.no_grad():
        head.decode.weight.zero_()
        head.decode.bias.zero_()
    c, U = _inputs()
    assert torch.equal(head(c, U), c)


@pytest.mark.parametrize("kind", ["transformer", "lstm", "gru"])
def test_nonzero_decoder_changes_c_and_depends_on_U(kind):
    torch.manual_seed(0)
    head = make_refiner(kind, d_traj=8, d_action=8, layers=1, heads=2).eval()
    c, U = _inputs()
    out = head(c, U)
    assert out.shape == c.shape and not torch.allclose(out, c)
    assert not torch.allclose(out, head(c, U + 1.0))


def test_none_is_identity_and_all_variants_share_the_interface():
    c, U = _inputs()
    assert make_refiner("none")(c, U) is c
    assert set(REFINERS) == {"transformer", "lstm", "gru", "none"}


def test_bad_shapes_and_kind_rejected():
    head = make_refiner("gru", d_traj=8, d_action=8, layers=1)
    with pytest.raises(ValueError, match="expected c"):
        head(torch.zeros(2, 5, 2), torch.zeros(2, 2, 3))
    with pytest.raises(ValueError, match="refinement encoder"):
        RefinementHead("mlp")


@pytest.mark.parametrize("kind", ["transformer", "gru"])
def test_loss_falls_on_fixed_batch(kind):
    # target = c shifted by the first action's steer: the head must read U to fit it
    torch.manual_seed(0)
    head = make_refiner(kind, d_traj=16, d_action=16, layers=1, heads=2)
    c, U = _inputs(16)
    target = c + U[:, :1, :2]
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        loss = torch.nn.functional.mse_loss(head(c, U), target)
        first = first if first is not None else loss.item()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.3 * first
