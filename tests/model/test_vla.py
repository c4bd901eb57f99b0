"""VLA: token layout round trip, likelihood, pre-training and DPO fine-tuning on a fixed batch."""

import pytest
import torch

from vdrive_eval.model.dpo import dpo_loss
from vdrive_eval.model.vla import VLA, CompactVLA, TokenLayout, VLABatch, frozen_copy

torch.set_num_threads(1)
LAYOUT = TokenLayout(n_codes=4, codebook_size=8, action_bins=11, waypoint_bins=41,
                     x_range_m=(0.0, 20.0), y_range_m=(-5.0, 5.0))


def _targets(b=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    codes = torch.randint(0, 8, (b, 4), generator=g)
    action = torch.rand(b, 3, generator=g) * torch.tensor([2.0, 1, 1]) - torch.tensor([1.0, 0, 0])
    command = torch.randint(0, 3, (b,), generator=g)
    traj = torch.stack([torch.linspace(2, 12, 6).expand(b, 6) * (1 + torch.rand(b, 1, generator=g)),
                        torch.randn(b, 6, generator=g)], -1)
    return codes, action, command, traj


def _inputs(b=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(b, 3, 16, 32, generator=g), torch.rand(b, 3, generator=g),
            torch.nn.functional.one_hot(torch.randint(0, 3, (b,), generator=g), 3).float())


def test_layout_sizes_and_ranges():
    assert LAYOUT.length == 4 + 3 + 1 + 12
    assert LAYOUT.vocab_size == 8 + 33 + 3 + 82
    mask = LAYOUT.allowed_mask()
    assert mask.sum(1).tolist() == [8] * 4 + [11] * 3 + [3] + [41] * 12
    # ranges tile the vocabulary without overlap
    starts = sorted({s for s in LAYOUT.slots()})
    assert sum(size for _, size in starts) == LAYOUT.vocab_size


def test_encode_decode_round_trip_within_half_a_bin():
    codes, action, command, traj = _targets()
    tokens = LAYOUT.encode(codes, action, command, traj)
    assert LAYOUT.allowed_mask()[torch.arange(LAYOUT.length), tokens].all()
    logits = torch.full((6, LAYOUT.length, LAYOUT.vocab_size), -1e9)
    logits.scatter_(-1, tokens[..., None], 0.0)
    out = LAYOUT.decode(logits)
    assert torch.equal(out.codes, codes) and torch.equal(out.command, command)
    assert (out.action - action).abs().max() <= 0.5 * 2 / 10 + 1e-6
    ranges = LAYOUT.value_ranges()[3:]
    for t in range(6):
        for k in range(2):
            lo, hi = ranges[2 * t + k]
            err = (out.trajectory[:, t, k] - traj[:, t, k].clamp(lo, hi)).abs().max()
            assert err <= 0.5 * (hi - lo) / 40 + 1e-5


def test_waypoint_ranges_grow_with_the_step():
    ranges = LAYOUT.value_ranges()[3:]
    assert ranges[0] == pytest.approx((0.0, 20.0 / 6)) and ranges[1] == pytest.approx((-5.0 / 6, 5.0 / 6))
    assert ranges[-2] == (0.0, 20.0) and ranges[-1] == (-5.0, 5.0)


def test_soft_targets_are_distributions_peaked_at_the_token():
    tokens = LAYOUT.encode(*_targets())
    soft = LAYOUT.soft_targets(tokens, sigma_bins=1.5)
    assert torch.allclose(soft.sum(-1), torch.ones(6, LAYOUT.length))
    assert torch.equal(soft.argmax(-1), tokens)
    assert torch.equal(soft[:, :4], LAYOUT.soft_targets(tokens, 0.0)[:, :4])  # codes stay one-hot
    assert not (soft * ~LAYOUT.allowed_mask()).any()  # no mass outside a slot's range


def test_decode_window_ignores_far_mass():
    # slot 'steer' (11 bins over [-1, 1]): 60% on bin 8 (0.6), 40% on bin 0 (-1) far away
    logits = torch.full((1, LAYOUT.length, LAYOUT.vocab_size), -1e9)
    start = LAYOUT.slots()[4][0]
    logits[0, 4, start + 8] = 0.0
    logits[0, 4, start] = float(torch.log(torch.tensor(0.4 / 0.6)))
    assert LAYOUT.decode(logits).action[0, 0].item() == pytest.approx(0.6, abs=1e-5)


def test_binning_hand_values():
    layout = TokenLayout(n_codes=1, codebook_size=2, horizon=1, action_bins=3, waypoint_bins=5,
                         x_range_m=(0.0, 4.0), y_range_m=(-2.0, 2.0))
    tok = layout.encode(torch.tensor([[1]]), torch.tensor([[0.4, 0.9, 0.2]]), torch.tensor([2]),
                        torch.tensor([[[2.6, -9.0]]]))
    # codes 1; steer 0.4 -> bin 1 (of -1,0,1) at 2+1; throttle 0.9 -> bin 2 at 5+2; brake 0.2 -> bin 0 at 8;
    # command 2 at 11+2; x 2.6 -> bin 3 at 14+3; y -9 clips to bin 0 at 19
    assert tok.tolist() == [[1, 3, 7, 8, 13, 17, 19]]


def test_likelihood_is_sum_of_token_log_probs_and_protocol():
    torch.manual_seed(0)
    vla = CompactVLA(LAYOUT, (3, 16, 32), patch=8, d_model=32, layers=1, heads=2)
    assert isinstance(vla, VLA)
    tokens = LAYOUT.encode(*_targets())
    inputs = _inputs()
    per_token = vla.token_log_probs(*inputs, tokens)
    assert torch.all(per_token <= 0)
    assert torch.allclose(vla.log_likelihood(VLABatch(*inputs), tokens), per_token.sum(-1))
    out = vla.predict(*inputs)
    assert out.codes.shape == (6, 4) and out.trajectory.shape == (6, 6, 2) and out.command_onehot.shape == (6, 3)


def test_pretraining_loss_falls_on_fixed_batch():
    torch.manual_seed(0)
    vla = CompactVLA(LAYOUT, (3, 16, 32), patch=8, d_model=32, layers=1, heads=2)
    tokens = LAYOUT.encode(*_targets())
    inputs = _inputs()
    opt = torch.optim.Adam(vla.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        loss = vla.token_loss(VLABatch(*inputs), tokens)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]


def test_dpo_fine_tuning_prefers_chosen_over_frozen_reference():
    torch.manual_seed(0)
    vla = CompactVLA(LAYOUT, (3, 16, 32), patch=8, d_model=32, layers=1, heads=2)
    ref = frozen_copy(vla)
    assert not any(p.requires_grad for p in ref.parameters())
    inputs = _inputs()
    chosen = LAYOUT.encode(*_targets(seed=0))
    rejected = LAYOUT.encode(*_targets(seed=1))
    with torch.no_grad():
        ref_c, ref_r = ref.log_likelihood(VLABatch(*inputs), chosen), ref.log_likelihood(VLABatch(*inputs), rejected)
    opt = torch.optim.Adam(vla.parameters(), lr=1e-3)
    losses = []
    for _ in range(30):
        out = dpo_loss(vla.log_likelihood(VLABatch(*inputs), chosen), vla.log_likelihood(VLABatch(*inputs), rejected), ref_c, ref_r)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        losses.append(out.loss.item())
    assert losses[0] == pytest.approx(0.693147, abs=1e-4)  # policy == reference at the start
    assert losses[-1] < 0.3 and out.accuracy == 1.0
    assert torch.allclose(ref.log_likelihood(VLABatch(*inputs), chosen), ref_c)  # the reference did not move
