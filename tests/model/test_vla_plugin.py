"""The VLA plug-in point: the pipeline's stages (VLA pre-training, DPO fine-tuning, the reward
dataset's VLA pairs, the policy and refinement stages' VLA predictions) and inference use a VLA only
through the :class:`~vdrive_eval.model.vla.VLA` protocol, and ``vla.kind`` picks it in one factory.

Two VLAs other than CompactVLA go through the same stage code: a minimal fake written here against
the protocol alone (no ``forward``, ``logits``, ``allowed``, ``predict``, ...), and the Hugging Face
adapter over a tiny randomly initialised LLaVA built from the config's ``vla.hf`` section (no
download)."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from torch import nn  # noqa: E402

from vdrive_eval.errors import InputError  # noqa: E402
from vdrive_eval.model import config as config_mod  # noqa: E402
from vdrive_eval.model import models as models_mod  # noqa: E402
from vdrive_eval.model import pipeline  # noqa: E402
from vdrive_eval.model.data import random_model_data  # noqa: E402
from vdrive_eval.model.vla import VLA, CompactVLA, TokenScores, VLAOutput, is_vla  # noqa: E402


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/model/conftest.py


class FakeVLA(nn.Module):
    """Per-slot logits from a linear map of the pooled image and the previous action and command;
    implements the VLA protocol and nothing else (calling the module itself raises)."""

    calls: dict[str, int] = {}

    def __init__(self, layout, image_shape):
        super().__init__()
        self.layout = layout
        self.lin = nn.Linear(image_shape[0] + 6, layout.length * layout.vocab_size)
        self.register_buffer("mask", layout.allowed_mask(), persistent=False)
        self.__dict__["frozen"] = None

    def _count(self, name):
        FakeVLA.calls[name] = FakeVLA.calls.get(name, 0) + 1

    def _logp(self, lin, batch):
        x = torch.cat([batch.image.mean((2, 3)), batch.prev_action, batch.prev_command], dim=1)
        z = lin(x).view(len(batch), self.layout.length, self.layout.vocab_size)
        return z.masked_fill(~self.mask, float("-inf")).log_softmax(-1)

    def score(self, batch, outputs, sigma_bins=0.0):
        self._count("score")
        logp = self._logp(self.lin, batch).masked_fill(~self.mask, 0.0)
        lps = tuple(logp.gather(-1, t[..., None]).squeeze(-1) for t in outputs)
        loss = None if sigma_bins is None else -(self.layout.soft_targets(outputs[0], sigma_bins) * logp).sum(-1).mean()
        return TokenScores(lps, loss)

    def token_loss(self, batch, targets, sigma_bins=0.0):
        return self.score(batch, [targets], sigma_bins).loss

    def log_likelihood(self, batch, tokens):
        return self.score(batch, [tokens], None).log_likelihood(0)

    def start_preference_stage(self):
        self._count("start_preference_stage")
        frozen = nn.Linear(self.lin.in_features, self.lin.out_features)
        frozen.load_state_dict(self.lin.state_dict())
        self.__dict__["frozen"] = frozen.requires_grad_(False)

    @torch.no_grad()
    def reference_log_likelihood(self, batch, tokens):
        self._count("reference_log_likelihood")
        return self._logp(self.__dict__["frozen"], batch).gather(-1, tokens[..., None]).squeeze(-1).sum(-1)

    @torch.no_grad()
    def decode(self, batch):
        self._count("decode")
        out = self.layout.decode(self._logp(self.lin, batch))
        return VLAOutput(out.codes, out.action, out.command, out.trajectory)

    def forward(self, *args, **kwargs):
        raise AssertionError("a stage called the VLA module itself, not a protocol method")


def test_vla_kind_selects_the_implementation_in_one_factory():
    cfg = pipeline.load_config("tiny")
    assert cfg["vla"]["kind"] == "compact"
    vla = pipeline.build_vla(cfg, (3, 32, 64), 8, 16, 6)
    assert isinstance(vla, CompactVLA) and is_vla(vla)
    with pytest.raises(InputError, match="config key 'vla.kind' is 'gpt': expected compact, hf"):
        pipeline.load_config("tiny", {"vla": {"kind": "gpt"}})
    with pytest.raises(InputError, match="'vla.ego_status' is true but 'vla.kind' is 'hf': the Hugging Face adapter "
                                         "takes no status token"):
        pipeline.load_config("tiny", {"vla": {"kind": "hf", "ego_status": True}})
    with pytest.raises(InputError, match=r"'vla.hf.text_hidden' \(30\) must be a multiple of 'vla.hf.text_heads' \(4\)"):
        pipeline.load_config("tiny", {"vla": {"kind": "hf", "hf": {"text_hidden": 30}}})
    assert not is_vla(nn.Linear(2, 2))


def test_the_hf_kind_without_the_hf_extra_is_one_line(monkeypatch):
    import sys

    cfg = pipeline.load_config("tiny", {"vla": {"kind": "hf"}})
    monkeypatch.setitem(sys.modules, "transformers", None)  # import transformers now raises ImportError
    with pytest.raises(InputError, match=r"'vla.kind' is 'hf', which needs the hf extra \(transformers is not "
                                         r"installed\): pip install 'vdrive-eval\[hf\]'"):
        pipeline.build_vla(cfg, (3, 32, 64), 8, 16, 6)


def test_every_stage_and_inference_run_a_vla_that_only_implements_the_protocol(tmp_path, monkeypatch):
    monkeypatch.setitem(models_mod.VLA_BUILDERS, "fake", lambda cfg, layout, shape: FakeVLA(layout, shape))
    monkeypatch.setattr(config_mod, "VLA_KINDS", (*config_mod.VLA_KINDS, "fake"))
    monkeypatch.setattr(FakeVLA, "calls", {})
    cfg = pipeline.load_config("tiny", {"vla": {"kind": "fake"}, "policy": {"iterations": 5}, "refine": {"epochs": 1}})
    data = random_model_data(24)
    summary = pipeline.train(cfg, data, tmp_path / "run", device="cpu", progress=False)
    assert all(v == "trained" for v in summary["stages"].values()), summary["stages"]
    calls = dict(FakeVLA.calls)
    # pre-training 2 epochs x 2 batches of 16; fine-tuning one pass over the risky samples; the reward
    # dataset's and the refinement stage's VLA predictions decode once each (24 samples, one batch)
    n_ft = math.ceil(int(data.has_risky.sum()) / cfg["finetune"]["batch_size"])
    assert n_ft >= 1 and calls["score"] == 2 * 2 + n_ft
    assert calls["start_preference_stage"] == 1 and calls["reference_log_likelihood"] == 2 * n_ft
    assert calls["decode"] == 2
    state = torch.load(tmp_path / "run" / "vla_finetune.pt", weights_only=True)["state_dict"]
    assert set(state) == {"lin.weight", "lin.bias"}  # the reference copy is no part of the checkpoint
    rows = (tmp_path / "run" / "losses" / "vla_finetune.csv").read_text().splitlines()
    assert float(rows[1].split(",")[rows[0].split(",").index("dpo")]) == pytest.approx(math.log(2), abs=1e-6)  # dpo: policy == reference at the start
    # inference loads the fake through the same factory and predicts every sample
    FakeVLA.calls.clear()
    val = random_model_data(12, seed=1)
    preds = pipeline.predict_split(tmp_path / "run", val)
    assert len(preds) == 12 and FakeVLA.calls == {"decode": 1}
    assert isinstance(pipeline.load_run(tmp_path / "run").models.vla, FakeVLA)


hf_needed = pytest.mark.skipif(
    any(__import__("importlib").util.find_spec(m) is None for m in ("transformers", "peft")),
    reason="the hf extra (transformers, peft) is not installed")


@hf_needed
def test_the_hugging_face_vla_trains_and_predicts_through_the_same_stages(tmp_path):
    from vdrive_eval.model.hf_adapter import HFVLA
    from vdrive_eval.model.models import code_grid, vla_batch
    from vdrive_eval.model.stages.vla import vla_targets

    cfg = pipeline.load_config("tiny", {"vla": {"kind": "hf"}, "policy": {"iterations": 5}, "refine": {"epochs": 1}})
    data = random_model_data(24)
    run = tmp_path / "hf"
    summary = pipeline.train(cfg, data, run, device="cpu", progress=False)
    assert all(v == "trained" for v in summary["stages"].values()), summary["stages"]

    grid = code_grid(cfg, data.image_shape)
    n_codes, k = grid[0] * grid[1], cfg["tokenizer"]["model"]["codebook_size"]
    torch.manual_seed(cfg["seed"] * 1000 + 1)  # vla_pretrain's seed: the factory's first draws are the initial weights
    init = pipeline.build_vla(cfg, data.image_shape, n_codes, k, data.horizon).state_dict()
    pre = torch.load(run / "vla_pretrain.pt", weights_only=True)["state_dict"]
    fin = torch.load(run / "vla_finetune.pt", weights_only=True)["state_dict"]
    assert pre.keys() == init.keys() == fin.keys()
    lora_b = [n for n in init if "lora_B" in n]
    frozen = [n for n in init if "vision_tower" in n or ".mlp." in n]
    assert lora_b and frozen
    assert all(not init[n].any() for n in lora_b)  # LoRA starts at zero ...
    assert all(pre[n].abs().sum() > 0 for n in lora_b)  # ... pre-training moved it
    assert all(torch.equal(pre[n], init[n]) for n in frozen)  # and nothing frozen
    q = next(n for n in init if "q_proj.base_layer.weight" in n)
    assert torch.equal(pre[q], init[q]) and not torch.equal(fin[q], pre[q])  # fine-tuning merged the pre-training

    # the DPO stage's reference is the pre-trained VLA: the first step starts at log 2 ...
    rows = (run / "losses" / "vla_finetune.csv").read_text().splitlines()
    head, first = rows[0].split(","), rows[1].split(",")
    assert float(first[head.index("dpo")]) == pytest.approx(math.log(2), abs=1e-5)
    pre_ce = (run / "losses" / "vla_pretrain.csv").read_text().splitlines()
    assert float(pre_ce[-1].split(",")[2]) < float(pre_ce[1].split(",")[2])  # pre-training lowered its loss

    # ... and the saved fine-tuned VLA, loaded fresh, with its adapter disabled is the saved pre-trained one
    loaded = pipeline.load_run(run)
    vla = loaded.models.vla
    assert isinstance(vla, HFVLA) and isinstance(vla, VLA)
    pretrained = pipeline.load_models(cfg, pipeline.RunDir(run), data.image_shape, data.horizon, "cpu",
                                      ["tokenizer", "vla_pretrain"])
    batch = vla_batch(data, cfg, "cpu", slice(0, 8))
    chosen, _ = vla_targets(pretrained.tokenizer, data.subset(range(8)), vla.layout, "cpu",
                            models_mod.frame_index(data.subset(range(8)), cfg))
    with torch.no_grad():
        ref = vla.reference_log_likelihood(batch, chosen)
        assert torch.allclose(ref, pretrained.vla.log_likelihood(batch, chosen), atol=1e-4)
        assert not torch.allclose(vla.log_likelihood(batch, chosen), ref, atol=1e-4)  # DPO moved the policy

    val = random_model_data(6, seed=1)
    preds = pipeline.predict(loaded, val)
    assert len(preds) == 6 and all(len(p["trajectory"]) == 6 and p["command"] in ("left", "right", "straight")
                                   for p in preds.values())
    layout = vla.layout
    out = vla.decode(vla_batch(val, cfg, "cpu"))
    lo, hi = layout.value_ranges()[3]
    assert out.codes.shape == (6, layout.n_codes) and ((out.codes >= 0) & (out.codes < k)).all()
    assert ((out.trajectory[:, 0, 0] >= lo) & (out.trajectory[:, 0, 0] <= hi)).all()


@hf_needed
@pytest.mark.slow
def test_the_hugging_face_vla_trains_data_parallel_under_torchrun(tmp_path):
    """Two ranks train the hf kind in step (train() compares the ranks' weights after every stage and
    raises when they differ): DistributedDataParallel wraps the protocol's ``score``."""
    import json
    import os
    import subprocess
    import sys
    from importlib import resources
    from pathlib import Path

    torchrun = Path(sys.executable).with_name("torchrun")
    cli = Path(sys.executable).with_name("vdrive-eval")
    if not torchrun.exists() or not cli.exists():
        pytest.skip("torchrun or the vdrive-eval script is not installed beside this Python")
    cfg = json.loads(resources.files("vdrive_eval.model").joinpath("configs", "tiny.json").read_text())
    cfg["name"], cfg["vla"]["kind"] = "tiny_hf", "hf"
    cfg["policy"]["iterations"], cfg["refine"]["epochs"] = 5, 1
    (tmp_path / "tiny_hf.json").write_text(json.dumps(cfg))
    out = tmp_path / "ddp"
    proc = subprocess.run([str(torchrun), "--standalone", "--nproc_per_node", "2", str(cli), "train", "--config",
                           str(tmp_path / "tiny_hf.json"), "--data", "random:24", "--out", str(out), "--device", "cpu",
                           "--quiet"], capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"},
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "vla_pretrain trained, vla_finetune trained" in proc.stdout
    assert len(pipeline.predict_split(out, random_model_data(4, seed=1))) == 4


@hf_needed
def test_the_hf_kind_loads_a_local_safetensors_folder_and_refuses_pickled_weights(tmp_path):
    import json

    from vdrive_eval.model import hf_adapter
    from vdrive_eval.model.vla import VLABatch

    cfg = pipeline.load_config("tiny", {"vla": {"kind": "hf"}})
    layout = models_mod.token_layout(cfg, 8, 16, 6)
    torch.manual_seed(3)
    model, _ = hf_adapter.random_model(cfg["vla"]["hf"], layout)
    folder = tmp_path / "llava"
    model.save_pretrained(folder)
    assert list(folder.glob("*.safetensors"))
    (folder / "preprocessor_config.json").write_text(json.dumps({"image_mean": [0.4, 0.5, 0.6],
                                                                 "image_std": [0.2, 0.25, 0.3]}))
    over = {"vla": {"kind": "hf", "hf": {"pretrained": str(folder)}}}
    vla = pipeline.build_vla(pipeline.load_config("tiny", over), (3, 32, 64), 8, 16, 6)
    saved, got = model.state_dict(), vla.state_dict()
    vision = [k for k in saved if "vision_tower" in k]
    assert vision and all(torch.equal(got["model.base_model.model." + k], saved[k]) for k in vision)
    # the processor's per-channel normalisation: a white image becomes (1 - mean) / std
    white = vla.pixel_values(torch.ones(1, 3, 32, 64))[0, :, 0, 0]
    assert torch.allclose(white, torch.tensor([3.0, 2.0, 4 / 3]), atol=1e-5)
    out = vla.decode(VLABatch(torch.rand(2, 3, 32, 64), torch.zeros(2, 3), torch.eye(3)[:2]))
    assert out.codes.shape == (2, 8) and out.trajectory.shape == (2, 6, 2)

    pickled = tmp_path / "pickled"
    pickled.mkdir()
    (pickled / "config.json").write_text((folder / "config.json").read_text())
    (pickled / "pytorch_model.bin").write_bytes(b"not read")
    for where, message in ((pickled, r"no \.safetensors weights \(pickled weights are refused"),
                           (tmp_path / "absent", "no config.json")):
        over = {"vla": {"kind": "hf", "hf": {"pretrained": str(where)}}}
        with pytest.raises(InputError, match=f"{where}: config key 'vla.hf.pretrained': {message}"):
            pipeline.build_vla(pipeline.load_config("tiny", over), (3, 32, 64), 8, 16, 6)
