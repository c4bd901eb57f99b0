"""Stage 6, ``refine``: the refinement head (:mod:`vdrive_eval.model.refine`) mapping the VLA's trajectory and
the policy's ``U = [u_{t-1}, u_t]`` (and, when its config asks for them, the VLA's command and the
ego status) to the annotated trajectory (MSE). ``refine.c_noise_m`` / ``refine.u_noise`` add Gaussian
noise to ``c`` and ``U`` while training (an extension: the VLA and the policy were trained on the same
split, so their train-split outputs are better than they will be on new data)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vdrive_eval.model.models import Models, as_tensor, policy_U, vla_predict
from vdrive_eval.model.progress import bar_for
from vdrive_eval.model.refine import make_refiner, navigation_command, refine_inputs


def train_refine(cfg, data, rt, progress, models: Models, seed):
    rcfg = cfg["refine"]
    device = rt.device
    refiner = make_refiner(rcfg["kind"], data.horizon, **rcfg["model"]).to(device)
    if rcfg["kind"] == "none":
        return {"state_dict": refiner.state_dict(), "skipped": "refine.kind is none"}, [], refiner
    rt.broadcast(refiner)
    pred = vla_predict(models.vla, data, cfg, device)
    U = policy_U(models, data, pred, device, seed)
    extra = refine_inputs(refiner, pred, data.ego_status, device, data.motion_speed, navigation_command(cfg, data))
    c, target = pred["trajectory"], as_tensor(data.trajectory, device)
    model = rt.wrap(refiner)
    opt = torch.optim.Adam(refiner.parameters(), lr=rcfg["lr"])
    loader = rt.loader(len(data), rcfg["batch_size"], True, seed)
    bar, rows, step = bar_for(progress, f"refinement head ({rcfg['kind']})", rcfg["epochs"] * len(loader)), [], 0
    gen = torch.Generator(device=device).manual_seed(seed + 1 + rt.rank)
    # noise sd of c per step: c_noise_m at the horizon, linear in the step (0 = the paper's training)
    c_sd = rcfg["c_noise_m"] * torch.arange(1, data.horizon + 1, device=device, dtype=c.dtype)[None, :, None] / data.horizon
    sched = (torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, rcfg["epochs"]))
             if rcfg["lr_schedule"] == "cosine" else None)
    refiner.train()
    for epoch in range(rcfg["epochs"]):
        if sched is not None and epoch:
            sched.step()
        rt.set_epoch(loader, epoch)
        for idx in loader:
            idx = idx.to(device)
            ci, ui = c[idx], U[idx]
            if rcfg["c_noise_m"] > 0:
                ci = ci + c_sd * torch.randn(ci.shape, generator=gen, device=device)
            if rcfg["u_noise"] > 0:
                ui = ui + rcfg["u_noise"] * torch.randn(ui.shape, generator=gen, device=device)
            loss = F.mse_loss(model(ci, ui, **{k: v[idx] for k, v in extra.items()}), target[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            rows.append({"step": step, "epoch": epoch, "mse": loss.item(),
                         "mse_unrefined": F.mse_loss(c[idx], target[idx]).item()})
            bar.step(loss.item())
            step += 1
    refiner.eval()
    return {"state_dict": refiner.state_dict()}, rows, refiner
