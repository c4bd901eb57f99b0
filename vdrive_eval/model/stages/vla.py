"""Stages 2 and 3: the VLA (:mod:`vdrive_eval.model.vla`), whichever ``vla.kind`` builds
(:func:`~vdrive_eval.model.models.build_vla`): both stages use only the
:class:`~vdrive_eval.model.vla.VLA` protocol (``score``, ``start_preference_stage``,
``reference_log_likelihood``) and ``torch.nn.Module``'s parameters and state dict.

``vla_pretrain``: token-generation pre-training: cross-entropy of the chosen output tokens (future
codes = codes of the next frame conditioned on the annotated trajectory, action, command, waypoints)
given (image, previous action, previous command, and with ``vla.ego_status`` the current speed /
acceleration / yaw rate, an extension); binned values use Gaussian soft targets of
``pretrain.label_sigma_bins`` bins.

``vla_finetune``: preference fine-tuning, DPO (:mod:`vdrive_eval.model.dpo`) of chosen (annotated
safe) versus rejected (risky counterfactual: its codes, actions, trajectory) against the pre-trained
VLA as reference (``start_preference_stage``: a frozen copy for CompactVLA, the adapter-disabled weights
for the Hugging Face adapter), plus ``sft_weight`` times the pre-training token loss of the chosen
output, all three from one ``score`` call.
Skipped (the pre-trained weights are kept) when ``finetune.enabled`` is false or there are no risky
scenes.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from vdrive_eval.model.data import ModelData
from vdrive_eval.model.dpo import dpo_loss
from vdrive_eval.model.models import (
    Models,
    as_tensor,
    build_vla,
    code_grid,
    downsample,
    ego_status_input,
    encode,
    frame_index,
    next_frame_index,
    stack_frames,
)
from vdrive_eval.model.progress import bar_for
from vdrive_eval.model.vla import VLA, TokenLayout, VLABatch, is_vla


def vla_targets(tok, data: ModelData, layout: TokenLayout, device, hist=None):
    """Chosen and rejected token ids [N, L] (rejected rows valid only where ``has_risky``).

    ``hist`` [N, F]: each sample's input frames (:func:`~vdrive_eval.model.models.frame_index`); the
    future codes are those of the next sample's frames, the risky ones of the counterfactual frame
    followed by the sample's own frames. None: single images.
    """
    future = data.future()
    if hist is None:
        hist = np.arange(len(data))[:, None]
    codes_future = encode(tok, data.image, data.trajectory, device, hist=hist[future])
    chosen = layout.encode(codes_future, as_tensor(data.action, device), as_tensor(data.command, device, torch.long),
                           as_tensor(data.trajectory, device))
    codes_risky = encode(tok, data.image, data.risky_trajectory, device, hist=next_frame_index(hist),
                         first=data.risky_image)
    rejected = layout.encode(codes_risky, as_tensor(data.risky_action, device),
                             as_tensor(data.command, device, torch.long), as_tensor(data.risky_trajectory, device))
    return chosen, rejected


def vla_inputs(data: ModelData, cfg: dict, device):
    """``select(idx) -> VLABatch`` of the samples ``idx`` (image frames stacked, previous action and
    command, the ego status or None)."""
    f = cfg["vla"]["image_downsample"]
    frames = downsample(as_tensor(data.image, device), f)
    hist = torch.as_tensor(frame_index(data, cfg), device=device)
    tensors = (as_tensor(data.prev_action, device), as_tensor(data.prev_command, device),
               ego_status_input(data, cfg, device))

    def select(idx) -> VLABatch:
        return VLABatch(stack_frames(frames, hist[idx]), *(None if t is None else t[idx] for t in tensors))

    return select


class _Scorer(nn.Module):
    """``forward(batch, outputs, sigma_bins) = vla.score(...)``: the call ``DistributedDataParallel``
    wraps under torchrun (its gradient hooks need the pass to go through the wrapper's forward)."""

    def __init__(self, vla: VLA):
        super().__init__()
        self.vla = vla

    def forward(self, batch: VLABatch, outputs, sigma_bins):
        return self.vla.score(batch, outputs, sigma_bins)


def _check(vla) -> VLA:
    if not is_vla(vla):
        raise TypeError(f"{type(vla).__name__} is not a torch Module implementing the VLA protocol "
                        "(vdrive_eval.model.vla.VLA)")
    return vla


def train_vla_pretrain(cfg, data, rt, progress, models: Models, seed):
    pcfg = cfg["pretrain"]
    device = rt.device
    tok = models.tokenizer
    grid = code_grid(cfg, data.image_shape)
    vla = _check(build_vla(cfg, data.image_shape, grid[0] * grid[1], tok.config.codebook_size, data.horizon)).to(device)
    rt.broadcast(vla)
    chosen, _ = vla_targets(tok, data, vla.layout, device, frame_index(data, cfg))
    select = vla_inputs(data, cfg, device)
    scorer = rt.wrap(_Scorer(vla))
    opt = torch.optim.AdamW(vla.parameters(), lr=pcfg["lr"], weight_decay=pcfg["weight_decay"])
    loader = rt.loader(len(data), pcfg["batch_size"], True, seed)
    total = pcfg["epochs"] * len(loader)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, pcfg["lr"], total_steps=max(total, 1), pct_start=0.1)
    bar, rows, step = bar_for(progress, "VLA pre-training", total), [], 0
    vla.train()
    for epoch in range(pcfg["epochs"]):
        rt.set_epoch(loader, epoch)
        for idx in loader:
            idx = idx.to(device)
            scores = scorer(select(idx), [chosen[idx]], pcfg["label_sigma_bins"])
            loss = scores.loss
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(vla.parameters(), 1.0)
            opt.step()
            sched.step()
            rows.append({"step": step, "epoch": epoch, "token_ce": loss.item(),
                         "token_nll": -scores.log_probs[0].mean().item()})
            bar.step(loss.item())
            step += 1
    vla.eval()
    return {"state_dict": vla.state_dict()}, rows, vla


def train_vla_finetune(cfg, data, rt, progress, models: Models, seed):
    fcfg = cfg["finetune"]
    device = rt.device
    vla = _check(models.vla)
    usable = np.flatnonzero(data.has_risky) if cfg["data"]["use_risky"] else np.zeros(0, np.int64)
    if not fcfg["enabled"] or len(usable) == 0:
        reason = "disabled in the config" if not fcfg["enabled"] else "no risky counterfactual scenes"
        return {"state_dict": vla.state_dict(), "skipped": reason}, [{"step": 0, "note": f"skipped: {reason}"}], vla
    chosen, rejected = vla_targets(models.tokenizer, data, vla.layout, device, frame_index(data, cfg))
    select = vla_inputs(data, cfg, device)
    vla.start_preference_stage()  # the reference: the pre-trained VLA (before the optimiser: it may swap parameters)
    scorer = rt.wrap(_Scorer(vla))
    opt = torch.optim.AdamW(vla.parameters(), lr=fcfg["lr"], weight_decay=0.0)
    loader = rt.loader(len(usable), fcfg["batch_size"], True, seed)
    usable_t = torch.as_tensor(usable, device=device)
    bar, rows, step = bar_for(progress, "VLA preference fine-tuning (DPO)", fcfg["epochs"] * len(loader)), [], 0
    vla.train()
    for epoch in range(fcfg["epochs"]):
        rt.set_epoch(loader, epoch)
        for j in loader:
            idx = usable_t[j.to(device)]
            batch = select(idx)
            # one pass: both outputs' log-likelihoods and the pre-training token loss of the chosen one,
            # which keeps its likelihood from drifting
            scores = scorer(batch, [chosen[idx], rejected[idx]], cfg["pretrain"]["label_sigma_bins"])
            ref_c = vla.reference_log_likelihood(batch, chosen[idx])
            ref_r = vla.reference_log_likelihood(batch, rejected[idx])
            out = dpo_loss(scores.log_likelihood(0), scores.log_likelihood(1), ref_c, ref_r, fcfg["beta"])
            sft = scores.loss
            loss = out.loss + fcfg["sft_weight"] * sft
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(vla.parameters(), 1.0)
            opt.step()
            rows.append({"step": step, "epoch": epoch, "loss": loss.item(), "dpo": out.loss.item(),
                         "sft_nll": sft.item(), "reward_accuracy": out.accuracy,
                         "reward_margin": float((out.chosen_reward - out.rejected_reward).mean())})
            bar.step(loss.item())
            step += 1
    vla.eval()
    return {"state_dict": vla.state_dict()}, rows, vla
