"""Run a trained VDRive checkpoint for the samples of a ground truth (``vdrive-eval openloop --model``).

The camera images come from the dataset folder the run was trained on (``RUN_DIR/data.json``,
``data_dir``): every ground-truth token must be a sample of that camera world. For another folder,
write a predictions file with ``vdrive-eval run --data DIR`` and score that.
"""

from __future__ import annotations

import os

import numpy as np

from vdrive_eval.errors import input_error


def predict_for_groundtruth(run_dir: str | os.PathLike, gt, device: str = "cpu") -> dict:
    """A predictions-file dict (canonical format) for every token of ``gt`` (a GroundTruth)."""
    from vdrive_eval.model import require_torch

    require_torch()
    from vdrive_eval.model.data import load_model_data
    from vdrive_eval.model.pipeline import load_run, predictions_file

    loaded = load_run(run_dir, device)  # every checkpoint is read and checked before the data
    run = loaded.run
    data_dir = loaded.info.get("data_dir")
    if not data_dir:
        raise input_error("records no dataset folder (trained on generated data); use `vdrive-eval run`", run.path)
    data = load_model_data(data_dir, "all", sweeps=loaded.cfg["data"]["camera_sweep"])
    where = {t: i for i, t in enumerate(data.tokens)}
    tokens = [str(t) for t in gt.tokens]
    missing = [t for t in tokens if t not in where]
    if missing:
        raise input_error(f"{len(missing)} ground-truth samples are not in the run's camera world {data_dir} "
                          f"(first: {', '.join(missing[:3])}); run `vdrive-eval run --data DIR` on their folder",
                          run.path)
    return predictions_file(loaded, data.subset(np.array([where[t] for t in tokens])), device)
