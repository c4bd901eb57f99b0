"""DPO loss against hand-computed values."""

import math

import pytest
import torch

from vdrive_eval.model.dpo import dpo_loss

torch.set_num_threads(1)


def test_dpo_matches_hand_computed_value():
    # pair 1: delta = (-1 - -2) - (-3 - -2.5) = 1 - (-0.5) = 1.5 ; beta*delta = 0.15
    # pair 2: delta = (-4 - -4) - (-1 - -2)   = 0 - 1 = -1      ; beta*delta = -0.1
    out = dpo_loss(torch.tensor([-1.0, -4.0]), torch.tensor([-3.0, -1.0]),
                   torch.tensor([-2.0, -4.0]), torch.tensor([-2.5, -2.0]), beta=0.1)
    expected = 0.5 * (math.log(1 + math.exp(-0.15)) + math.log(1 + math.exp(0.1)))
    assert out.loss.item() == pytest.approx(expected, rel=1e-6)
    assert out.chosen_reward.tolist() == pytest.approx([0.1, 0.0])
    assert out.rejected_reward.tolist() == pytest.approx([-0.05, 0.1])
    assert out.accuracy == 0.5


def test_dpo_equal_to_reference_is_log2():
    lp = torch.tensor([-3.0, -7.0])
    out = dpo_loss(lp, lp - 1, lp, lp - 1, beta=0.5)
    assert out.loss.item() == pytest.approx(math.log(2.0))


def test_dpo_gradient_raises_chosen_lowers_rejected():
    chosen = torch.tensor([-2.0], requires_grad=True)
    rejected = torch.tensor([-2.0], requires_grad=True)
    dpo_loss(chosen, rejected, torch.tensor([-2.0]), torch.tensor([-2.0])).loss.backward()
    assert chosen.grad.item() < 0 < rejected.grad.item()


def test_dpo_rejects_nonpositive_beta():
    z = torch.zeros(1)
    with pytest.raises(ValueError, match="beta"):
        dpo_loss(z, z, z, z, beta=0.0)
