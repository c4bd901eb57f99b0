"""The trained parts of a run: built from the config, loaded from checkpoints, and run on data.

``Models`` holds the tokenizer (:class:`SceneTokenizer`, the CVQ-VAE behind the run's image
downsampling), the VLA (any :class:`~vdrive_eval.model.vla.VLA`, built by :func:`build_vla` from
``vla.kind``: :class:`~vdrive_eval.model.vla.CompactVLA` or the Hugging Face adapter), the policy
(:class:`~vdrive_eval.model.diffusion.DiffusionQL`) and the refinement head. :func:`load_models`
rebuilds them from a run's checkpoints, every tensor checked against the config
(:func:`vdrive_eval.model.checkpoint.load_weights`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vdrive_eval.errors import input_error
from vdrive_eval.model import cvqvae
from vdrive_eval.model.checkpoint import RunDir, load_weights
from vdrive_eval.model.data import ModelData, history_index
from vdrive_eval.model.diffusion import DiffusionQL, QLConfig
from vdrive_eval.model.refine import make_refiner
from vdrive_eval.model.vla import VLA, CompactVLA, TokenLayout, VLABatch


def downsample(image: torch.Tensor, factor: int) -> torch.Tensor:
    return F.avg_pool2d(image, factor) if factor > 1 else image


def token_layout(cfg: dict, n_codes: int, codebook_size: int, horizon: int) -> TokenLayout:
    v = cfg["vla"]
    return TokenLayout(n_codes, codebook_size, horizon, v["action_bins"], v["waypoint_bins"],
                       tuple(v["x_range_m"]), tuple(v["y_range_m"]), bool(v["scale_with_step"]),
                       int(v["decode_window"]))


def n_frames(cfg: dict) -> int:
    """Frames each input stacks on its channels (``data.history_frames``: the current one and the past)."""
    return int(cfg["data"]["history_frames"])


def frame_index(data: ModelData, cfg: dict) -> np.ndarray:
    """[N, F] the frames of every sample's input (:func:`vdrive_eval.model.data.history_index`)."""
    return history_index(data, n_frames(cfg))


def next_frame_index(hist: np.ndarray) -> np.ndarray:
    """[N, F] the frames of an input whose current frame is a new one (given as ``first`` to
    :func:`encode`) followed by the sample's own current and past frames."""
    return np.concatenate([hist[:, :1], hist[:, :-1]], axis=1)


def stack_frames(images, hist, first=None):
    """Images [B, F*C, H, W] from frames ``images[hist]`` ([B, F] indices; numpy or torch), frame 0
    replaced by ``first`` [B, C, H, W] when given. F = 1 is the single image itself."""
    x = images[hist]
    if first is not None:
        x[:, 0] = first
    return x.reshape(x.shape[0], -1, *x.shape[3:])


def tokenizer_config(cfg: dict, data: ModelData) -> cvqvae.CVQVAEConfig:
    c, _, _ = data.image_shape
    return cvqvae.CVQVAEConfig(in_channels=c * n_frames(cfg), seg_channels=int(data.seg.shape[1]), traj_steps=data.horizon,
                               **cfg["tokenizer"]["model"])


def code_grid(cfg: dict, image_shape) -> tuple[int, int]:
    m = 2 ** cfg["tokenizer"]["model"]["n_down"] * cfg["tokenizer"]["image_downsample"]
    return image_shape[1] // m, image_shape[2] // m


def seg_downsample(seg: np.ndarray, factor: int) -> np.ndarray:
    """Max-pool 0/1 masks [M, S, H, W] by ``factor`` (thin lane borders survive)."""
    if factor == 1:
        return seg
    m, c, h, w = seg.shape
    return seg.reshape(m, c, h // factor, factor, w // factor, factor).max(axis=(3, 5))


def img_downsample(image: np.ndarray, factor: int) -> np.ndarray:
    if factor == 1:
        return image
    m, c, h, w = image.shape
    return image.reshape(m, c, h // factor, factor, w // factor, factor).mean(axis=(3, 5))


class SceneTokenizer(nn.Module):
    """The CVQ-VAE behind the run's image downsampling: ``encode(image [B,C,H,W], traj) -> codes [B,h,w]``."""

    def __init__(self, model: "cvqvae.CVQVAE", image_downsample: int):
        super().__init__()
        self.model = model
        self.factor = image_downsample
        self.config = model.config

    @torch.no_grad()
    def encode(self, image: torch.Tensor, traj: torch.Tensor) -> torch.Tensor:
        return self.model.encode(downsample(image, self.factor), traj)


def build_compact_vla(cfg: dict, layout: TokenLayout, image_shape) -> CompactVLA:
    """``vla.kind: compact``: the built-in :class:`~vdrive_eval.model.vla.CompactVLA`."""
    v = cfg["vla"]
    return CompactVLA(layout, tuple(image_shape), v["patch"], v["d_model"], v["layers"], v["heads"], v["dropout"],
                      ego_status_dim=status_dim(cfg))


def build_hf_vla(cfg: dict, layout: TokenLayout, image_shape) -> nn.Module:
    """``vla.kind: hf``: a Hugging Face vision-language model built from ``vla.hf`` (no download)
    behind :class:`~vdrive_eval.model.hf_adapter.HFVLA` (needs the ``hf`` extra)."""
    try:
        import peft  # noqa: F401, PLC0415 (transformers and peft only when asked for)
        import transformers  # noqa: F401, PLC0415
    except ImportError as exc:
        raise input_error(f"config key 'vla.kind' is 'hf', which needs the hf extra ({exc.name} is not installed): "
                          "pip install 'vdrive-eval[hf]'") from None
    from vdrive_eval.model.hf_adapter import build_from_config  # noqa: PLC0415

    return build_from_config(cfg["vla"]["hf"], layout, frames=n_frames(cfg), channels=image_shape[0] // n_frames(cfg))


#: ``vla.kind`` -> ``builder(cfg, layout, image_shape [F*C, H, W] of the VLA's input)``; every builder
#: returns a ``torch.nn.Module`` implementing the :class:`~vdrive_eval.model.vla.VLA` protocol
VLA_BUILDERS: dict[str, Callable[[dict, TokenLayout, tuple], nn.Module]] = {
    "compact": build_compact_vla, "hf": build_hf_vla}


def build_vla(cfg: dict, image_shape, n_codes: int, codebook_size: int, horizon: int) -> VLA:
    """The one VLA factory: the implementation named by ``vla.kind`` (:data:`VLA_BUILDERS`) for the
    run's token layout and input shape (frames stacked, ``vla.image_downsample`` applied)."""
    v = cfg["vla"]
    c, h, w = image_shape
    f = v["image_downsample"]
    kind = v["kind"]
    if kind not in VLA_BUILDERS:
        raise input_error(f"config key 'vla.kind' is {kind!r}: expected {', '.join(VLA_BUILDERS)}")
    return VLA_BUILDERS[kind](cfg, token_layout(cfg, n_codes, codebook_size, horizon), (c * n_frames(cfg), h // f, w // f))


#: scale of (speed m/s, acceleration m/s^2, yaw rate rad/s) before the VLA's ego-status token
EGO_STATUS_SCALE = (10.0, 3.0, 0.5)


def status_dim(cfg: dict) -> int:
    """Width of the VLA's status token: the ego status (3, ``vla.ego_status``, an extension) and the
    motion cost curve read from the pixels (``vla.motion``, :mod:`vdrive_eval.model.motion`)."""
    from vdrive_eval.model.motion import DEFAULT_SHIFTS_M

    return (3 if cfg["vla"]["ego_status"] else 0) + (len(DEFAULT_SHIFTS_M) if cfg["vla"]["motion"] else 0)


def ego_status_input(data: ModelData, cfg: dict, device, sl=slice(None)) -> torch.Tensor | None:
    """The VLA's status token input [B, status_dim] of the samples ``sl`` (None when it has none)."""
    parts = []
    if cfg["vla"]["ego_status"]:
        parts.append(as_tensor(data.ego_status[sl], device) / torch.tensor(EGO_STATUS_SCALE, device=device))
    if cfg["vla"]["motion"]:
        if data.motion is None:
            raise input_error("config key 'vla.motion' is true but the data have no motion features "
                              "('data.camera_sweep' must be true)")
        parts.append(as_tensor(data.motion[sl], device))
    return torch.cat(parts, dim=-1) if parts else None


@dataclass
class Models:
    """The trained parts of one run (any may be missing while training)."""

    cfg: dict
    tokenizer: Any = None
    vla: VLA | None = None
    policy: DiffusionQL | None = None
    refiner: nn.Module | None = None


def as_tensor(a, device, dtype=torch.float32) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a), dtype=dtype, device=device)


@torch.no_grad()
def encode(tokenizer, images: np.ndarray, trajs: np.ndarray, device, batch: int = 64, hist: np.ndarray | None = None,
           first: np.ndarray | None = None) -> torch.Tensor:
    """Flattened CVQ-VAE codes [M, N] of images [M, C, H, W] conditioned on trajectories [M, T, 2].

    With ``hist`` [M, F] the inputs are the frames ``images[hist]`` stacked (:func:`stack_frames`,
    frame 0 replaced by ``first`` [M, C, H, W] when given), one batch at a time.
    """
    out = []
    for s in range(0, len(trajs), batch):
        x = images[s:s + batch] if hist is None else stack_frames(
            images, hist[s:s + batch], None if first is None else first[s:s + batch])
        out.append(tokenizer.encode(as_tensor(x, device), as_tensor(trajs[s:s + batch], device)).flatten(1))
    return torch.cat(out).long()


def vla_batch(data: ModelData, cfg: dict, device, sl=slice(None), hist: np.ndarray | None = None) -> VLABatch:
    """The VLA's inputs (:class:`~vdrive_eval.model.vla.VLABatch`) of the samples ``sl`` of ``data``."""
    hist = frame_index(data, cfg) if hist is None else hist
    image = downsample(as_tensor(stack_frames(data.image, hist[sl]), device), cfg["vla"]["image_downsample"])
    return VLABatch(image, as_tensor(data.prev_action[sl], device), as_tensor(data.prev_command[sl], device),
                    ego_status_input(data, cfg, device, sl))


@torch.no_grad()
def vla_predict(vla: VLA, data: ModelData, cfg: dict, device, batch: int = 64):
    """The VLA's constrained decoding (``VLA.decode``) of every sample, as tensors by field."""
    hist = frame_index(data, cfg)
    outs = []
    vla.eval()
    for s in range(0, len(data), batch):
        outs.append(vla.decode(vla_batch(data, cfg, device, slice(s, s + batch), hist)))
    return {k: torch.cat([getattr(o, k) for o in outs]) for k in ("codes", "action", "command", "trajectory")}


def load_tokenizer(blob: dict, cfg: dict, path: str | Path) -> SceneTokenizer:
    """The tokenizer of a ``tokenizer`` checkpoint, its stored config checked against the run's."""
    path = Path(path)
    stored = blob["tokenizer_config"]
    known = {f.name: f.type for f in fields(cvqvae.CVQVAEConfig)}
    for key, value in stored.items():
        if key not in known:
            raise input_error(f"tokenizer_config has unknown key '{key}'", path)
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise input_error(f"tokenizer_config.{key} has type {type(value).__name__}", path)
    for key, value in cfg["tokenizer"]["model"].items():
        if stored.get(key) != value:
            raise input_error(f"tokenizer_config.{key} is {stored.get(key)!r}, the run's config says {value!r}: "
                              "the checkpoint was made with another config", path)
    if blob["image_downsample"] != cfg["tokenizer"]["image_downsample"]:
        raise input_error(f"image_downsample is {blob['image_downsample']!r}, the run's config says "
                          f"{cfg['tokenizer']['image_downsample']!r}", path)
    model = cvqvae.CVQVAE(cvqvae.CVQVAEConfig(**stored))
    load_weights(model, blob["state_dict"], path)
    return SceneTokenizer(model.eval(), int(blob["image_downsample"])).eval()


def policy_U(models: Models, data: ModelData, pred: dict, device, seed: int) -> torch.Tensor:
    """``U = [u_{t-1}, u_t]`` [N, 2, 3] for every sample from the current and the VLA-predicted state."""
    codes_now = encode(models.tokenizer, data.image, pred["trajectory"].cpu().numpy(), device,
                       hist=frame_index(data, models.cfg))
    now = (codes_now, as_tensor(data.prev_action, device), as_tensor(data.prev_command, device))
    nxt = (pred["codes"], pred["action"], F.one_hot(pred["command"], 3).float())
    gen = torch.Generator(device=device).manual_seed(seed)
    return models.policy.hierarchical(now, nxt, gen)


def load_models(cfg: dict, run: RunDir, image_shape, horizon: int, device, upto: Iterable[str]) -> Models:
    """Rebuild the models whose stages are checkpointed (used for resuming and for ``run``)."""
    models = Models(cfg)
    upto = set(upto)
    if "tokenizer" in upto:
        models.tokenizer = load_tokenizer(run.load("tokenizer"), cfg, run.checkpoint("tokenizer")).to(device)
    grid = code_grid(cfg, image_shape)
    n_codes = grid[0] * grid[1]
    k = cfg["tokenizer"]["model"]["codebook_size"]
    vla_stage = "vla_finetune" if "vla_finetune" in upto else ("vla_pretrain" if "vla_pretrain" in upto else None)
    if vla_stage:
        models.vla = build_vla(cfg, image_shape, n_codes, k, horizon)
        load_weights(models.vla, run.load(vla_stage)["state_dict"], run.checkpoint(vla_stage))
        models.vla.to(device).eval()
    if "policy" in upto:
        models.policy = DiffusionQL(n_codes, k, QLConfig(**cfg["policy"]["model"]))
        load_weights(models.policy, run.load("policy")["state_dict"], run.checkpoint("policy"))
        models.policy.to(device).eval()
    if "refine" in upto:
        models.refiner = make_refiner(cfg["refine"]["kind"], horizon, **cfg["refine"]["model"])
        load_weights(models.refiner, run.load("refine")["state_dict"], run.checkpoint("refine"))
        models.refiner.to(device).eval()
    return models
