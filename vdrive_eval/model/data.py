"""The one place where the model meets data: arrays per split, torch datasets, and transitions.

Notation: N samples, C x H x W camera image, S segmentation channels (drivable area, lane borders),
T future waypoints (6 at 2 Hz).

:class:`ModelData` holds one split as numpy arrays, in sample order, with the VLA's temporal pairing
already resolved (the paper's ``VLA(I^{t-1}, u^{t-1}, n^{t-1}) -> (z^t, u^t, n^t, c^t)``):

* inputs at sample i: ``image[i]`` (the front camera, float in [0, 1]), ``prev_action[i]`` (the
  control of the previous sample of the same scene, its own control on a scene's first sample) and
  ``prev_command[i]`` (one-hot, same rule);
* targets at sample i: ``action[i]`` = ``u = [steer, throttle, brake]``, ``command[i]`` (index into
  ``left, right, straight``), ``trajectory[i]`` [T, 2] and ``heading[i]`` [T] (ego frame of sample i);
* the future observation: ``next_index[i]``, the next sample of the same scene (-1 on a scene's last
  sample, where the sample's own image stands in);
* ``ego_status[i]`` = (speed, acceleration, yaw rate) now; the paper's VLA does not see it, the
  ``vla.ego_status`` config switch feeds it as an extra token (an extension);
* the risky counterfactual (rejected side of the preference data): ``risky_image``, ``risky_seg``,
  ``risky_trajectory``, ``risky_action``, ``has_risky`` [N] bool.

``load_model_data(data_dir, split)`` reads a synthetic camera world written by ``vdrive-eval synth
--camera``; :func:`random_model_data` builds random arrays of the same shapes for development and
tests. Rewards for the offline dataset are computed by :func:`reward_fn_for`, the only place that
knows which reward the data supports.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable

import numpy as np

COMMAND_NAMES = ("left", "right", "straight")


@dataclass
class ModelData:
    """One split of model inputs and targets (module docstring)."""

    tokens: list[str]
    image: np.ndarray             # [N, C, H, W] float32 in [0, 1]
    seg: np.ndarray               # [N, S, H, W] float32 0/1
    prev_action: np.ndarray       # [N, 3]
    prev_command: np.ndarray      # [N, 3] one-hot
    action: np.ndarray            # [N, 3]
    command: np.ndarray           # [N] int64
    trajectory: np.ndarray        # [N, T, 2] ego metres
    heading: np.ndarray           # [N, T] rad
    next_index: np.ndarray        # [N] int64, -1 at a scene's end
    risky_image: np.ndarray       # [N, C, H, W]
    risky_seg: np.ndarray         # [N, S, H, W]
    risky_trajectory: np.ndarray  # [N, T, 2]
    risky_action: np.ndarray      # [N, 3]
    has_risky: np.ndarray         # [N] bool
    ego_status: np.ndarray        # [N, 3] speed m/s, acceleration m/s^2, yaw rate rad/s (current)
    extras: dict = field(default_factory=dict)  # whatever the reward function needs (masks, cameras, agents)

    def __len__(self) -> int:
        return len(self.tokens)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return tuple(self.image.shape[1:])

    @property
    def horizon(self) -> int:
        return int(self.trajectory.shape[1])

    def future(self) -> np.ndarray:
        """Index of the future observation of every sample (itself at a scene's end) [N]."""
        return np.where(self.next_index >= 0, self.next_index, np.arange(len(self)))

    def subset(self, idx) -> "ModelData":
        """Samples ``idx`` (``next_index`` re-mapped; futures outside the subset become -1)."""
        idx = np.asarray(idx, dtype=np.int64)
        remap = -np.ones(len(self), dtype=np.int64)
        remap[idx] = np.arange(len(idx))
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "tokens":
                out[f.name] = [v[i] for i in idx]
            elif f.name == "extras":
                out[f.name] = {k: (val[idx] if isinstance(val, np.ndarray) and len(val) == len(self) else val)
                               for k, val in v.items()}
            elif f.name == "next_index":
                nxt = v[idx]
                out[f.name] = np.where(nxt >= 0, remap[np.maximum(nxt, 0)], -1)
            else:
                out[f.name] = v[idx]
        return ModelData(**out)


def _one_hot(idx: np.ndarray, n: int = 3) -> np.ndarray:
    return np.eye(n, dtype=np.float32)[idx]


def random_model_data(n: int = 24, image_hw: tuple[int, int] = (32, 64), horizon: int = 6,
                      scene_length: int = 6, seed: int = 0) -> ModelData:
    """Random arrays with the shapes and ranges of :class:`ModelData` (for development and tests).

    The targets depend on the image so that a model can learn them: the image brightness of the left
    and right halves sets the steer, the top rows the speed.
    """
    rng = np.random.default_rng(seed)
    h, w = image_hw
    image = rng.random((n, 3, h, w), dtype=np.float32)
    left, right = image[:, :, :, : w // 2].mean((1, 2, 3)), image[:, :, :, w // 2:].mean((1, 2, 3))
    steer = np.clip((right - left) * 40, -1, 1).astype(np.float32)
    speed = (4 + 40 * (image[:, :, : h // 4].mean((1, 2, 3)) - 0.5)).astype(np.float32)
    t = 0.5 * np.arange(1, horizon + 1, dtype=np.float32)
    traj = np.stack([speed[:, None] * t, -steer[:, None] * t**2], -1)
    heading = np.arctan2(np.gradient(traj[..., 1], axis=1), np.gradient(traj[..., 0], axis=1))
    action = np.stack([steer, np.clip(speed / 10, 0, 1), np.zeros(n, np.float32)], -1).astype(np.float32)
    command = np.where(steer > 0.3, 1, np.where(steer < -0.3, 0, 2)).astype(np.int64)
    seg = np.stack([image[:, 0] > 0.5, image[:, 1] > 0.9], 1).astype(np.float32)
    pos = np.arange(n) % scene_length
    prev = np.where(pos > 0, np.arange(n) - 1, np.arange(n))
    nxt = np.where((pos < scene_length - 1) & (np.arange(n) < n - 1), np.arange(n) + 1, -1)
    risky_traj = traj + np.stack([np.zeros_like(t), 0.5 * t**2], -1)[None]
    risky_action = action.copy()
    risky_action[:, 0] = np.clip(action[:, 0] - 0.6, -1, 1)
    return ModelData(
        tokens=[f"rand{i:04d}" for i in range(n)], image=image, seg=seg,
        prev_action=action[prev], prev_command=_one_hot(command[prev]), action=action, command=command,
        trajectory=traj.astype(np.float32), heading=heading.astype(np.float32), next_index=nxt.astype(np.int64),
        risky_image=np.flip(image, axis=3).copy(), risky_seg=np.flip(seg, axis=3).copy(),
        risky_trajectory=risky_traj.astype(np.float32), risky_action=risky_action, has_risky=np.ones(n, bool),
        ego_status=np.stack([speed, np.zeros(n, np.float32), steer * 0.1], -1).astype(np.float32))


#: reward_fn(data, sample indices [M], trajectories [M, T, 2], actions [M, 3], images [M, C, H, W]) -> [M]
RewardFn = Callable[[ModelData, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def proxy_reward(data: ModelData, idx: np.ndarray, traj: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Stand-in reward for data without masks: ``exp(-mean ||c - c_gt||^2 / 4)`` in (0, 1]."""
    err = ((traj - data.trajectory[idx]) ** 2).sum(-1).mean(-1)
    return np.exp(-err / 4.0)


def reward_fn_for(data: ModelData) -> RewardFn:
    """The reward the data supports (the paper's R when masks and cameras are present)."""
    return data.extras.get("reward_fn", proxy_reward)


def _find_version(root: Path) -> str:
    from vdrive_eval.errors import input_error
    from vdrive_eval.synth.camera import INDEX_NAME

    found = sorted(p.parent.name for p in root.glob(f"*/{INDEX_NAME}"))
    if not found:
        raise input_error("no camera world here (no */vdrive_camera.json); write one with "
                          "`vdrive-eval synth --camera`", root)
    if len(found) > 1:
        raise input_error(f"holds several camera worlds ({', '.join(found)}); keep one version per folder", root)
    return found[0]


def _read_png(path: Path) -> np.ndarray:
    from matplotlib.image import imread

    img = np.asarray(imread(path), dtype=np.float32)  # PNG -> float in [0, 1], [H, W, 3|4]
    return img[..., :3].transpose(2, 0, 1)


def load_model_data(data_dir: str, split: str) -> ModelData:
    """One split of a dataset folder written by ``vdrive-eval synth --camera`` (scenes whose split is
    ``split``; ``all`` takes every scene).

    Mapping from the camera world (:mod:`vdrive_eval.synth.camera`): ``action = u_mean`` (the control
    over the next 0.5 s, the same convention as the risky action ``risky_u[:, 0]``), ``trajectory =
    future_xy``, ``heading = future_yaw``, ``command``, ``risky_* `` from the risky counterfactual,
    ``ego_status = (speed, speed change / 0.5 s, yaw change / 0.5 s)`` from the previous sample (0 at
    a scene's start, no future information). On the train split, samples whose 6 future steps are
    not all valid are dropped (their targets are unknown); other splits keep every sample.

    ``data_dir`` may also be ``random:N`` or ``random:N:SEED`` (:func:`random_model_data`, a
    development source; ``split`` ``val`` uses seed + 1).
    """
    from vdrive_eval.errors import input_error

    text = str(data_dir)
    if text.startswith("random:"):
        parts = text.split(":")
        try:
            n = int(parts[1])
            seed = int(parts[2]) if len(parts) > 2 else 0
        except (IndexError, ValueError):
            raise input_error(f"--data {text!r}: expected random:N or random:N:SEED") from None
        return random_model_data(n, seed=seed + (0 if split == "train" else 1))
    from vdrive_eval.synth.camera import camera_of, load_camera_index, load_camera_scene

    root = Path(data_dir)
    if not root.is_dir():
        raise input_error("dataset folder not found", root)
    version = _find_version(root)
    index = load_camera_index(root, version)
    scenes = [sc for sc in index["scenes"] if split == "all" or sc["split"] == split]
    if not scenes:
        have = sorted({sc["split"] for sc in index["scenes"]})
        raise input_error(f"no scene of split {split!r} (the camera world has {', '.join(have)})", root)
    cols: dict[str, list] = {k: [] for k in ("tokens", "image", "seg", "prev_action", "prev_command", "action",
                                             "command", "trajectory", "heading", "next_index", "risky_image",
                                             "risky_seg", "risky_trajectory", "risky_action", "has_risky",
                                             "ego_status", "valid", "agents_xy", "future_u")}
    offset = 0
    for sc in scenes:
        z = load_camera_scene(root, version, sc["name"])
        n = len(z["tokens"])
        prev = np.maximum(np.arange(n) - 1, 0)
        speed = z["speed_mps"].astype(np.float32)
        yaw = z["ego_pose"][:, 2]
        dyaw = np.angle(np.exp(1j * (yaw - yaw[prev])))
        cols["tokens"] += [str(t) for t in z["tokens"]]
        cols["image"].append(np.stack([_read_png(root / f) for f in z["image_files"]]))
        cols["seg"].append(z["seg"].astype(np.float32))
        cols["action"].append(z["u_mean"].astype(np.float32))
        cols["prev_action"].append(z["u_mean"][prev].astype(np.float32))
        cols["command"].append(z["command"].astype(np.int64))
        cols["prev_command"].append(z["command_onehot"][prev].astype(np.float32))
        cols["trajectory"].append(z["future_xy"].astype(np.float32))
        cols["heading"].append(z["future_yaw"].astype(np.float32))
        cols["valid"].append(z["future_valid"].astype(bool))
        cols["next_index"].append(np.where(np.arange(n) < n - 1, offset + np.arange(n) + 1, -1))
        cols["risky_image"].append(z["risky_rgb"].transpose(0, 3, 1, 2).astype(np.float32) / 255.0)
        cols["risky_seg"].append(z["risky_seg"].astype(np.float32))
        cols["risky_trajectory"].append(z["risky_xy"].astype(np.float32))
        cols["risky_action"].append(z["risky_u"][:, 0].astype(np.float32))
        cols["has_risky"].append(np.array([bool(k) for k in z["risky_kind"]]))
        cols["ego_status"].append(np.stack([speed, (speed - speed[prev]) / 0.5, dyaw / 0.5], -1).astype(np.float32))
        cols["agents_xy"].append(z["agents_xy"])
        cols["future_u"].append(z["future_u"].astype(np.float32))
        offset += n
    a_max = max(a.shape[2] for a in cols["agents_xy"])
    agents = np.concatenate([np.pad(a, ((0, 0), (0, 0), (0, a_max - a.shape[2]), (0, 0)), constant_values=np.nan)
                             for a in cols.pop("agents_xy")])
    future_u = np.concatenate(cols.pop("future_u"))
    valid = np.concatenate(cols.pop("valid"))
    arrays = {k: (v if k == "tokens" else np.concatenate(v)) for k, v in cols.items()}
    data = ModelData(**arrays, extras={"drivable": arrays["seg"][:, 0] > 0.5, "agents_xy": agents,
                                       "future_valid": valid, "future_u": future_u,
                                       "camera": camera_of(index), "source": f"{root} ({version}, {split})"})
    data.extras["reward_fn"] = paper_reward
    if split == "train":
        data = data.subset(np.flatnonzero(valid.all(axis=1)))
    return data


def paper_reward(data: ModelData, idx: np.ndarray, traj: np.ndarray, action: np.ndarray,
                 config=None, rater=None) -> np.ndarray:
    """The paper's ``R = omega_h R_h + omega_a R_a`` of state-action pairs (:mod:`vdrive_eval.model.rewards`).

    ``R_h`` from the sample's drivable mask and the trajectory [M, T, 2] projected through its camera;
    ``R_a`` from the built-in rater on (ego origin + trajectory, the sample's agents at k .. k+T),
    without controls (only one action per pair is known). Where ``R_h`` cannot be evaluated (every
    point outside the image) ``R = omega_a R_a``.
    """
    from vdrive_eval.model import rewards

    config = config or rewards.RewardConfig()
    rater = rater or rewards.DistanceContinuityRater()
    cam = data.extras["camera"]
    out = np.empty(len(idx), dtype=np.float64)
    for j, i in enumerate(idx):
        rule = rewards.rule_reward(data.extras["drivable"][i], cam.project_ego_ground(np.asarray(traj[j], float)),
                                   config)
        ego = np.concatenate([np.zeros((1, 2)), np.asarray(traj[j], float)])
        r_a = rewards.rater_reward(rater, rewards.SceneSummary(ego, 0.5, data.extras["agents_xy"][i]))
        out[j] = rewards.combined_reward(rule.r_h, r_a, config) if rule.valid else config.omega_a * r_a
    return out
