"""Small open-loop worlds for the report tests: straight drives in a few scenes, an agent beside the road."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tests.helpers import agent, groundtruth, predictions, sample, straight_future


def world(n_scenes: int = 4, per_scene: int = 5) -> dict:
    """Ground truth: ``n_scenes`` x ``per_scene`` straight 5 m/s drives, one car 3 m to the left at 12 m."""
    samples = []
    for s in range(n_scenes):
        for i in range(per_scene):
            car = agent("vehicle.car", [[12.0, 3.0, 0.0]] * 6, present=[12.0, 3.0, 0.0], instance=f"car{s}")
            samples.append(sample(f"s{s}t{i}", straight_future(), scene=f"scene-{s:04d}", agents=[car]))
    return groundtruth(samples)


def exact(gt: dict) -> dict[str, np.ndarray]:
    return {s["token"]: np.asarray(s["ego_future"], dtype=float)[:, :2] for s in gt["samples"]}


def shifted(gt: dict, lateral_by_scene: dict[str, float] | float, method: str = "test") -> dict:
    """Predictions = ground truth moved sideways (+y = left) by a per-scene offset (m)."""
    out = {}
    for s in gt["samples"]:
        d = lateral_by_scene if isinstance(lateral_by_scene, float) else lateral_by_scene.get(s["scene"], 0.0)
        xy = np.asarray(s["ego_future"], dtype=float)[:, :2].copy()
        xy[:, 1] += d
        out[s["token"]] = xy
    return predictions(out, method=method)


def noisy(gt: dict, sigma: float, seed: int, method: str = "noisy") -> dict:
    rng = np.random.default_rng(seed)
    return predictions({k: v + rng.normal(0.0, sigma, v.shape) for k, v in exact(gt).items()}, method=method)


def write(path: Path, obj: dict) -> Path:
    path.write_text(json.dumps(obj))
    return path
