"""``train``: every stage in order into a run folder, resuming at the first stage without a checkpoint.

Each stage (:data:`~vdrive_eval.model.config.STAGES`, trainers in :mod:`vdrive_eval.model.stages`) is
saved as ``RUN_DIR/<stage>.pt`` (:class:`~vdrive_eval.model.checkpoint.RunDir`) with its losses in
``RUN_DIR/losses/<stage>.csv``; a stage whose checkpoint exists is loaded (and checked) instead of
retrained. ``RUN_DIR/config.json`` holds the full config; resuming with a different config is
refused. ``reuse_from`` copies the leading stages of another run whose config sections are unchanged
(:func:`~vdrive_eval.model.config.reusable_stages`). Every stage seeds torch and numpy with
``seed * 1000 + stage index``, and the whole run is inside
:func:`~vdrive_eval.model.runtime.deterministic` with the config's ``threads``.
"""

from __future__ import annotations

import os
from typing import Any, Callable

import numpy as np
import torch

from vdrive_eval.errors import input_error
from vdrive_eval.io.files import write_bytes_atomic, write_json_atomic, write_text_atomic
from vdrive_eval.model.checkpoint import RunDir, load_weights
from vdrive_eval.model.config import STAGES, reusable_stages
from vdrive_eval.model.data import ModelData, with_camera_sweep
from vdrive_eval.model.models import Models, build_vla, code_grid, load_models, load_tokenizer
from vdrive_eval.model.progress import StageProgress
from vdrive_eval.model.runtime import Runtime, deterministic
from vdrive_eval.model.stages.policy import train_policy
from vdrive_eval.model.stages.refine import train_refine
from vdrive_eval.model.stages.reward_dataset import build_reward_dataset
from vdrive_eval.model.stages.tokenizer import train_tokenizer
from vdrive_eval.model.stages.vla import train_vla_finetune, train_vla_pretrain


def _reuse(parent: RunDir, run: RunDir, cfg: dict, data_info: dict) -> list[str]:
    """Copy the checkpoints and loss CSVs of ``parent``'s reusable stages into ``run``."""
    if not parent.is_run():
        raise input_error("is not a training run (no config.json)", parent.path)
    if parent.data_info() != data_info:
        raise input_error("was trained on other data; its stages cannot be reused", parent.path)
    copied = []
    for stage in reusable_stages(parent.config(), cfg):
        if not parent.has(stage):
            break
        if not run.has(stage):
            write_bytes_atomic(run.checkpoint(stage), parent.checkpoint(stage).read_bytes())
            csv_path = parent.path / "losses" / f"{stage}.csv"
            if csv_path.exists():
                write_text_atomic(run.path / "losses" / f"{stage}.csv", csv_path.read_text())
        copied.append(stage)
    return copied


def _load_stage(stage: str, blob: dict, cfg: dict, data: ModelData, run: RunDir, rt: Runtime, models: Models):
    """Put a checkpointed stage into ``models``; returns the reward table for ``reward_dataset``."""
    path = run.checkpoint(stage)
    if stage == "tokenizer":
        models.tokenizer = load_tokenizer(blob, cfg, path).to(rt.device)
    elif stage in ("vla_pretrain", "vla_finetune"):
        if models.vla is None:
            grid = code_grid(cfg, data.image_shape)
            models.vla = build_vla(cfg, data.image_shape, grid[0] * grid[1],
                                   models.tokenizer.config.codebook_size, data.horizon)
        load_weights(models.vla, blob["state_dict"], path)
        models.vla.to(rt.device).eval()
    elif stage == "reward_dataset":
        return {k: v.numpy() for k, v in blob["transitions"].items()}
    elif stage == "policy":
        models.policy = load_models(cfg, run, data.image_shape, data.horizon, rt.device, ["policy"]).policy
    else:
        models.refiner = load_models(cfg, run, data.image_shape, data.horizon, rt.device, ["refine"]).refiner
    return None


def train(cfg: dict, data: ModelData, run_dir: str | os.PathLike, device: str = "auto",
          progress: bool = True, log: Callable[[str], None] | None = None,
          reuse_from: str | os.PathLike | None = None) -> dict:
    """Train (or resume) every stage of the pipeline on ``data``; returns a summary dict.

    ``reuse_from``: another run on the same data whose leading stages have the same config
    (:func:`reusable_stages`) are copied instead of retrained (ablations that change a late stage).
    """
    rt = Runtime(device)
    with deterministic(cfg["threads"], cuda=rt.device.type == "cuda"):
        summary = _train(cfg, data, run_dir, rt, progress, log, reuse_from)
    rt.close()
    return summary


def _train(cfg, data, run_dir, rt: Runtime, progress, log, reuse_from) -> dict:
    log = log if (log is not None and rt.is_main) else (lambda msg: None)
    run = RunDir(run_dir)
    if len(data) == 0:
        raise input_error("the training split has no samples")
    if cfg["data"]["max_train_samples"]:
        data = data.subset(np.arange(min(len(data), int(cfg["data"]["max_train_samples"]))))
    if cfg["data"]["camera_sweep"]:
        data = with_camera_sweep(data)
    data_info = {"image_shape": list(data.image_shape), "horizon": data.horizon, "train_samples": len(data),
                 "data_dir": data.extras.get("data_dir")}
    if rt.is_main:
        run.path.mkdir(parents=True, exist_ok=True)
        run.claim(cfg)
        write_json_atomic(run.path / "data.json", data_info)
        if reuse_from is not None:
            copied = _reuse(RunDir(reuse_from), run, cfg, data_info)
            log(f"reused from {reuse_from}: {', '.join(copied) or 'nothing'}")
    rt.barrier()
    # which stages to load is decided once, by every rank, before any rank saves one: a rank that
    # looked later would see the checkpoint rank 0 just wrote, load it and skip the stage's
    # collectives while rank 0 waits at its barrier (a deadlock seen under load)
    present = {stage for stage in STAGES if run.has(stage)}
    models = Models(cfg)
    summary: dict[str, Any] = {"run_dir": str(run.path), "train_samples": len(data), "stages": {},
                               "is_main": rt.is_main, "world_size": rt.world}
    trainers = {"tokenizer": train_tokenizer, "vla_pretrain": train_vla_pretrain,
                "vla_finetune": train_vla_finetune, "policy": train_policy, "refine": train_refine}
    table = None
    with StageProgress(progress and rt.is_main) as prog:
        for i, stage in enumerate(STAGES):
            seed = cfg["seed"] * 1000 + i
            torch.manual_seed(seed)
            np.random.seed(seed)
            if stage in present:
                loaded = _load_stage(stage, run.load(stage), cfg, data, run, rt, models)
                table = loaded if stage == "reward_dataset" else table
                summary["stages"][stage] = "loaded"
                log(f"{stage}: loaded from {run.checkpoint(stage)}")
                continue
            if stage == "reward_dataset":
                payload, rows, table = build_reward_dataset(cfg, data, rt, prog, models, seed)
            elif stage == "policy":
                payload, rows, models.policy = train_policy(cfg, data, rt, prog, models, seed, table)
            else:
                payload, rows, trained = trainers[stage](cfg, data, rt, prog, models, seed)
                if stage == "tokenizer":
                    models.tokenizer = trained.to(rt.device)
                    rt.broadcast(models.tokenizer)  # identical on CPU; CUDA kernels may differ across ranks
                    summary["tokenizer"] = payload["metrics"]
                elif stage == "refine":
                    models.refiner = trained
                else:
                    models.vla = trained
            trained = {"tokenizer": models.tokenizer, "vla_pretrain": models.vla, "vla_finetune": models.vla,
                       "policy": models.policy, "refine": models.refiner}.get(stage)
            if trained is not None:
                rt.check_in_sync(trained, stage)
            if rt.is_main:
                run.save(stage, payload)
                run.write_losses(stage, rows)
            rt.barrier()
            summary["stages"][stage] = payload.get("skipped", "trained")
            log(f"{stage}: {summary['stages'][stage]}")
    return summary
