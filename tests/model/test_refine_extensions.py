"""Refinement-head extensions (refine.model base / ego_status / command / scale_m): shapes, the
constant-velocity residual form, config validation, and a tiny run end to end without leaks."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from vdrive_eval.errors import InputError  # noqa: E402
from vdrive_eval.model import pipeline  # noqa: E402
from vdrive_eval.model.data import random_model_data  # noqa: E402
from vdrive_eval.model.refine import RefinementHead, cv_rollout, make_refiner, refine_inputs  # noqa: E402

torch.set_num_threads(1)


def _inputs(b=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = torch.randn(b, 6, 2, generator=g) * 5
    U = torch.rand(b, 2, 3, generator=g)
    cmd = torch.nn.functional.one_hot(torch.tensor([0, 1, 2, 2])[:b], 3).float()
    ego = torch.tensor([[4.0, 0.5, 0.1], [0.0, 0.0, 0.0], [10.0, -1.0, -0.2], [7.5, 0.0, 0.0]])[:b]
    return c, U, cmd, ego


def _zero_decode(head):
    with torch.no_grad():
        head.decode.weight.zero_()
        head.decode.bias.zero_()
    return head


def test_cv_rollout_hand_values():
    out = cv_rollout(torch.tensor([4.0, 0.0]), 6)
    assert out.shape == (2, 6, 2)
    assert out[0, :, 0].tolist() == [2.0, 4.0, 6.0, 8.0, 10.0, 12.0]  # 4 m/s, 0.5 s steps
    assert out[:, :, 1].abs().sum() == 0 and out[1].abs().sum() == 0


@pytest.mark.parametrize("kind", ["transformer", "lstm", "gru"])
def test_cv_residual_with_zero_decoder_is_the_constant_velocity_rollout(kind):
    torch.manual_seed(0)
    head = _zero_decode(make_refiner(kind, d_traj=8, d_action=8, layers=1, heads=2, base="cv", ego_status=True,
                                     command=True, scale_m=10.0)).eval()
    c, U, cmd, ego = _inputs()
    out = head(c, U, command=cmd, ego_status=ego)
    assert out.shape == (4, 6, 2)
    expected = torch.stack([ego[:, :1] * 0.5 * torch.arange(1, 7), torch.zeros(4, 6)], -1)
    assert torch.equal(out, expected)
    assert out[2, 5, 0].item() == 30.0  # 10 m/s for 3 s


def test_extended_inputs_move_the_output_and_vla_base_keeps_c():
    torch.manual_seed(0)
    head = make_refiner("transformer", d_traj=8, d_action=8, layers=1, heads=2, ego_status=True, command=True).eval()
    c, U, cmd, ego = _inputs()
    out = head(c, U, command=cmd, ego_status=ego)
    assert not torch.allclose(out, head(c, U, command=cmd.flip(0), ego_status=ego))
    assert not torch.allclose(out, head(c, U, command=cmd, ego_status=ego + 1.0))
    assert torch.equal(_zero_decode(head)(c, U, command=cmd, ego_status=ego), c)  # base "vla": + c


def test_paper_form_is_unchanged_and_missing_inputs_are_refused():
    paper = make_refiner("transformer", d_traj=8, d_action=8, layers=1, heads=2)
    assert paper.mlp[0].weight.shape == (8, 6)  # MLP(U) only, as in the paper
    ext = make_refiner("transformer", d_traj=8, d_action=8, layers=1, heads=2, ego_status=True, command=True)
    assert ext.mlp[0].weight.shape == (8, 12)
    c, U, cmd, ego = _inputs()
    with pytest.raises(ValueError, match="ego_status"):
        ext(c, U, command=cmd)
    with pytest.raises(ValueError, match="command"):
        ext(c, U, ego_status=ego)
    with pytest.raises(ValueError, match="needs ego_status"):
        RefinementHead("transformer", base="cv")
    with pytest.raises(ValueError, match="base"):
        RefinementHead("transformer", base="mlp")
    pred = {"command": torch.tensor([2, 0, 1, 2])}
    assert refine_inputs(paper, pred, ego.numpy(), "cpu") == {}
    got = refine_inputs(ext, pred, ego.numpy(), "cpu")
    assert got["command"].tolist()[1] == [1.0, 0.0, 0.0] and torch.equal(got["ego_status"], ego)


@pytest.mark.parametrize("override, message", [
    ({"refine": {"model": {"base": "cv"}}}, "needs 'refine.model.ego_status' true"),
    ({"refine": {"model": {"base": "mlp"}}}, "expected vla, cv"),
    ({"refine": {"model": {"scale_m": 0}}}, "expected a number > 0"),
    ({"refine": {"model": {"command": "yes"}}}, "expected true or false"),
    ({"refine": {"model": {"ego_status": True}}}, "sees no ego status anywhere"),
    ({"refine": {"lr_schedule": "linear"}}, "expected constant, cosine"),
    ({"refine": {"c_noise_m": -0.5}}, "expected a number >= 0"),
    ({"refine": {"u_noise": "0.3"}}, "expected a finite number"),
])
def test_config_validation(override, message):
    with pytest.raises(InputError, match=message):
        pipeline.load_config("tiny", override)


def test_config_accepts_the_extension_with_the_ego_token():
    cfg = pipeline.load_config("tiny", {"vla": {"ego_status": True}, "refine": {"model": {
        "base": "cv", "ego_status": True, "command": True, "scale_m": 10}}})
    assert cfg["refine"]["model"]["base"] == "cv"
    assert pipeline.load_config("tiny")["refine"]["model"]["base"] == "vla"  # the paper's form by default


def test_tiny_run_with_cv_residual_head_predicts_without_leaks(tmp_path):
    cfg = pipeline.load_config("tiny", {"vla": {"ego_status": True}, "refine": {
        "lr_schedule": "cosine", "c_noise_m": 1.0, "u_noise": 0.3, "model": {
            "base": "cv", "ego_status": True, "command": True, "scale_m": 10.0}}})
    pipeline.train(cfg, random_model_data(48), tmp_path / "run", device="cpu", progress=False)
    loaded = pipeline.load_run(tmp_path / "run")
    val = random_model_data(12, seed=1)
    base = pipeline.predict(loaded, val)
    assert len(base) == 12 and all(len(p["trajectory"]) == 6 for p in base.values())
    # every future field replaced by junk: identical predictions
    junk = random_model_data(12, seed=1)
    rng = np.random.default_rng(3)
    junk.trajectory = rng.normal(0, 30, junk.trajectory.shape).astype(np.float32)
    junk.action = rng.uniform(-1, 1, junk.action.shape).astype(np.float32)
    junk.command = rng.integers(0, 3, len(junk))
    junk.next_index = -np.ones(len(junk), np.int64)
    assert pipeline.predict(loaded, junk) == base
    # the ego status (a past quantity) does reach the trajectory
    moved = random_model_data(12, seed=1)
    moved.ego_status = moved.ego_status + np.float32(2.0)
    assert pipeline.predict(loaded, moved) != base
