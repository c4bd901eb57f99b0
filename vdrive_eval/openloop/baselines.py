"""Reference planners that need no perception: constant velocity and an ego-status MLP.

AD-MLP (Zhai et al., 2023) showed that the ego's own state predicts nuScenes open-loop
trajectories well; these baselines make that comparison available on any ground truth.
Both return a predictions object in the canonical format, in the ground truth's frame.

* ``constant_velocity``: waypoint k is ``(vx, vy) * k * dt`` from the current ``ego_status``; where the
  velocity is unavailable (``ego_status_valid.vx`` false: a scene's first keyframe without a sweep
  before it) it has no velocity to hold and predicts standing still (every waypoint at the origin).
* ``EgoStatusMLP``: a two-hidden-layer MLP (numpy, Adam, full batch, fixed seed) from
  ``[vx, vy, ax, ay, yaw_rate, ego_past (4), command one-hot (3), velocity available, acceleration
  available, ego_past_valid (2)]`` to the 6 future (x, y), trained on the samples with a complete
  future. An unavailable value is 0 with its flag 0, so the network sees what a planner knows at t.

Both use only what is known at time t: ground truth version 3 computes the ego status from t and
earlier (:mod:`vdrive_eval.io.nuscenes`); in a version-1/2 file every value is taken as written.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vdrive_eval.errors import input_error
from vdrive_eval.io.groundtruth import EGO_STATUS_KEYS, GroundTruth, ego_status_available
from vdrive_eval.io.predictions import PRED_FORMAT, PRED_VERSION
from vdrive_eval.types import COMMANDS

STATUS_KEYS = EGO_STATUS_KEYS


def _predictions(gt: GroundTruth, traj: np.ndarray, method: str, meta: dict[str, Any]) -> dict[str, Any]:
    return {"format": PRED_FORMAT, "version": PRED_VERSION, "method": method, "frame": gt.frame,
            "meta": meta,
            "predictions": {tok: {"trajectory": np.round(t, 4).tolist()} for tok, t in zip(gt.tokens, traj)}}


def ego_features(gt: GroundTruth) -> np.ndarray:
    """[N, 16] features: ego status (5), past positions (4), command one-hot (3), velocity available,
    acceleration available, ego_past_valid (2); 1.0 / 0.0 for the flags."""
    rows = []
    for s in gt.samples:
        st = s.get("ego_status")
        if not isinstance(st, dict) or any(k not in st for k in STATUS_KEYS):
            raise input_error(f"needs {STATUS_KEYS} for the baselines", gt.source, f"sample '{s['token']}'", "ego_status")
        past = s.get("ego_past")
        if not isinstance(past, list) or len(past) != 2:
            raise input_error("needs 2 past positions for the ego-status MLP", gt.source, f"sample '{s['token']}'", "ego_past")
        pv = s.get("ego_past_valid", [True, True])
        if not isinstance(pv, list) or len(pv) != 2 or not all(isinstance(v, bool) for v in pv):
            raise input_error("expected 2 booleans", gt.source, f"sample '{s['token']}'", "ego_past_valid")
        avail = ego_status_available(s, gt.version)
        onehot = [1.0 if s["command"] == c else 0.0 for c in COMMANDS]
        flags = [float(avail[0] and avail[1]), float(avail[2] and avail[3])] + [float(v) for v in pv]
        rows.append([float(st[k]) for k in STATUS_KEYS] + [float(v) for p in past for v in p] + onehot + flags)
    return np.asarray(rows, dtype=np.float64)


def constant_velocity(gt: GroundTruth) -> dict[str, Any]:
    """Constant-velocity predictions for every sample of ``gt``."""
    feats = ego_features(gt)
    steps = np.arange(1, gt.horizon + 1) * gt.dt_s
    velocity = feats[:, 0:2] * feats[:, 12:13]  # 0 where the velocity is unavailable: standing still
    traj = velocity[:, None, :] * steps[None, :, None]
    unknown = int((feats[:, 12] == 0).sum())
    return _predictions(gt, traj, "Constant velocity",
                        {"baseline": "constant_velocity",
                         # samples whose velocity is unavailable (ego_status_valid.vx false): they stand still
                         "standing_still_no_velocity": unknown})


@dataclass
class EgoStatusMLP:
    """Ego-status MLP baseline (see module docstring)."""

    hidden: int = 64
    epochs: int = 3000
    lr: float = 3e-3
    weight_decay: float = 1e-4
    seed: int = 0
    params: dict[str, np.ndarray] = field(default_factory=dict)

    def _forward(self, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        p = self.params
        h1 = np.tanh(x @ p["w1"] + p["b1"])
        h2 = np.tanh(h1 @ p["w2"] + p["b2"])
        return h2 @ p["w3"] + p["b3"], [x, h1, h2]

    def fit(self, gt: GroundTruth) -> "EgoStatusMLP":
        """Train on the samples of ``gt`` whose whole future is valid."""
        full = gt.ego_future_valid.all(axis=1)
        if full.sum() < 10:
            raise input_error(f"only {int(full.sum())} samples with a full future: too few to train", gt.source)
        x = ego_features(gt)[full]
        y = gt.ego_future[full, :, :2].reshape(int(full.sum()), -1)
        self.params = {"x_mu": x.mean(0), "x_sd": x.std(0) + 1e-6, "y_sd": y.std() + 1e-6}
        xn = (x - self.params["x_mu"]) / self.params["x_sd"]
        yn = y / self.params["y_sd"]
        rng = np.random.default_rng(self.seed)
        d_in, d_out, h = xn.shape[1], yn.shape[1], self.hidden
        p = self.params
        p["w1"] = rng.normal(0, 1 / np.sqrt(d_in), (d_in, h))
        p["b1"] = np.zeros(h)
        p["w2"] = rng.normal(0, 1 / np.sqrt(h), (h, h))
        p["b2"] = np.zeros(h)
        p["w3"] = rng.normal(0, 1 / np.sqrt(h), (h, d_out))
        p["b3"] = np.zeros(d_out)
        names = ["w1", "b1", "w2", "b2", "w3", "b3"]
        m = {k: np.zeros_like(p[k]) for k in names}
        v = {k: np.zeros_like(p[k]) for k in names}
        n = len(xn)
        for it in range(1, self.epochs + 1):
            out, (a0, a1, a2) = self._forward(xn)
            g_out = 2.0 * (out - yn) / (n * d_out)
            grads = {"w3": a2.T @ g_out, "b3": g_out.sum(0)}
            g2 = (g_out @ p["w3"].T) * (1 - a2 ** 2)
            grads["w2"], grads["b2"] = a1.T @ g2, g2.sum(0)
            g1 = (g2 @ p["w2"].T) * (1 - a1 ** 2)
            grads["w1"], grads["b1"] = a0.T @ g1, g1.sum(0)
            for k in names:
                g = grads[k] + self.weight_decay * p[k]
                m[k] = 0.9 * m[k] + 0.1 * g
                v[k] = 0.999 * v[k] + 0.001 * g * g
                p[k] -= self.lr * (m[k] / (1 - 0.9 ** it)) / (np.sqrt(v[k] / (1 - 0.999 ** it)) + 1e-8)
        return self

    def predict_array(self, gt: GroundTruth) -> np.ndarray:
        """[N, T, 2] predicted positions."""
        if not self.params:
            raise RuntimeError("EgoStatusMLP.predict called before fit")
        xn = (ego_features(gt) - self.params["x_mu"]) / self.params["x_sd"]
        out, _ = self._forward(xn)
        return (out * self.params["y_sd"]).reshape(len(gt), gt.horizon, 2)

    def predict(self, gt: GroundTruth) -> dict[str, Any]:
        return _predictions(gt, self.predict_array(gt), "Ego-status MLP",
                            {"baseline": "ego_status_mlp", "hidden": self.hidden, "epochs": self.epochs, "seed": self.seed})


def groundtruth_as_predictions(gt: GroundTruth) -> dict[str, Any]:
    """The ground truth itself as predictions (an upper bound; scenes' ends hold the last valid point)."""
    traj = gt.ego_future[..., :2].copy()
    heading = gt.ego_future[..., 2].copy()
    for i in range(len(gt)):
        valid = gt.ego_future_valid[i]
        last = np.flatnonzero(valid)
        fill = traj[i, last[-1]] if len(last) else np.zeros(2)
        traj[i, ~valid] = fill
        heading[i, ~valid] = heading[i, last[-1]] if len(last) else 0.0
    out = _predictions(gt, traj, "Ground truth", {"baseline": "ground_truth"})
    for tok, h in zip(gt.tokens, heading):
        out["predictions"][tok]["heading"] = np.round(h, 6).tolist()
    return out
