"""Small builders for hand-made ground truth and predictions used across the tests."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

LIDAR_TO_EGO = {"x": 0.985793, "y": 0.0, "yaw": -math.pi / 2}


def straight_future(speed_mps: float = 5.0, frame: str = "ego", horizon: int = 6, dt: float = 0.5) -> list[list[float]]:
    """Ego future rows [x, y, yaw] of a straight drive at ``speed_mps``."""
    rows = []
    for k in range(1, horizon + 1):
        d = speed_mps * dt * k
        rows.append([d, 0.0, 0.0] if frame == "ego" else [0.0, d, math.pi / 2])
    return rows


def agent(category: str, future: list[Any], present: list[float] | None = None, length: float = 4.0,
          width: float = 2.0, instance: str = "a") -> dict[str, Any]:
    return {"instance": instance, "category": category, "length_m": length, "width_m": width,
            "present": present, "future": future}


def sample(token: str, future: list[list[float]], valid: list[bool] | None = None, agents: list[dict] | None = None,
           command: str = "straight", scene: str = "scene-0001") -> dict[str, Any]:
    return {"token": token, "scene": scene, "timestamp_us": 0, "lidar_to_ego": dict(LIDAR_TO_EGO),
            "command": command, "ego_future": future, "ego_future_valid": valid or [True] * len(future),
            "ego_past": [[-5.0, 0.0], [-2.5, 0.0]],
            "ego_status": {"vx": 5.0, "vy": 0.0, "ax": 0.0, "ay": 0.0, "yaw_rate": 0.0},
            "agents": agents or []}


def groundtruth(samples: list[dict[str, Any]], frame: str = "ego", offset: float | None = None) -> dict[str, Any]:
    if offset is None:
        offset = 1.486 if frame == "ego" else 0.5
    return {"format": "vdrive-eval/groundtruth", "version": 1, "frame": frame, "dt_s": 0.5, "horizon": 6,
            "ego": {"length_m": 4.084, "width_m": 1.85, "footprint_offset_m": offset}, "samples": samples}


def predictions(trajs: dict[str, Any], frame: str = "ego", method: str = "test") -> dict[str, Any]:
    body = {}
    for tok, t in trajs.items():
        body[tok] = t if isinstance(t, dict) else {"trajectory": np.asarray(t, dtype=float).tolist()}
    return {"format": "vdrive-eval/predictions", "version": 1, "method": method, "frame": frame, "predictions": body}
