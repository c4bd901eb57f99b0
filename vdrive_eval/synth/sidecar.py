"""``DIR/<version>/vdrive_world.json``: what a synthetic dataset knows that nuScenes has no table for.

Format (JSON, strict)::

    {"format": "vdrive-eval/synth-world", "version": 1, "seed": 0, "val_fraction": 0.25,
     "ego_model": {"wheelbase_m": 2.85, "max_steer_rad": 0.6, "max_accel_mps2": 3.0,
                   "max_brake_mps2": 8.0, "rolling_mps2": 0.05, "sim_dt_s": 0.05},
     "scenes": {"<scene token>": {"name": "scene-0103", "split": "val", "behaviour": "turn_left",
                "location": "boston-seaport", "left_hand_traffic": false,
                "road_network": {"roads": [ROAD, ...], "junctions": [{"id", "polygon": [[x, y], ...]}]}}},
     "samples": {"<sample token>": {"scene_token": "...", "index": 0,
                 "u": [steer, throttle, brake], "u_mean": [steer, throttle, brake],
                 "speed_mps": 9.8, "accel_mps2": 0.1, "yaw_rate_rps": 0.0}},
     "instances": {"<instance token>": "parked" | "traffic" | "lead" | "pedestrian" | ...}}

    ROAD = {"id", "kind": "straight" | "curve" | "connector", "reference_line": [[x, y], ...],
            "shoulder_m", "drivable_area": [[x, y], ...] (closed outline, first point not repeated),
            "lanes": [{"id", "road_id", "width_m", "centerline", "left_border", "right_border",
                       "left_border_type", "right_border_type"}]}

All geometry is in global nuScenes coordinates (metres, the frame of ``ego_pose``); lane lines run in
the lane's driving direction and left/right are seen in that direction; border types are
``double_solid``, ``dashed``, ``solid`` or ``none``. ``u`` is the ego's control at the keyframe
(steer in [-1, 1], positive left; throttle and brake in [0, 1]) of the kinematic bicycle model in
:mod:`vdrive_eval.synth.vehicle`; ``u_mean`` averages it over the 0.5 s that follow. ``speed_mps``,
``accel_mps2`` and ``yaw_rate_rps`` are the simulator's values at the keyframe.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from vdrive_eval.errors import input_error
from vdrive_eval.io.files import read_json
from vdrive_eval.synth.roads import RoadNetwork
from vdrive_eval.synth.tokens import Tokens
from vdrive_eval.synth.world import SIM_DT_S, World

SIDECAR_FORMAT = "vdrive-eval/synth-world"
SIDECAR_VERSION = 1
SIDECAR_NAME = "vdrive_world.json"


def _r(values, decimals: int = 5) -> list[float]:
    return [round(float(v), decimals) for v in values]


def sidecar_json(world: World) -> dict[str, Any]:
    """The sidecar object of ``world`` (tokens as in :func:`vdrive_eval.synth.tables.world_tables`)."""
    tok = Tokens(world.seed)
    scenes, samples, instances = {}, {}, {}
    for s in world.scenes:
        scene_token = tok("scene", s.index)
        scenes[scene_token] = {"name": s.name, "split": s.split, "behaviour": s.behaviour,
                               "location": s.location, "left_hand_traffic": s.left_hand_traffic,
                               "road_network": s.network.to_json()}
        for k in range(s.n_keyframes):
            samples[tok("sample", s.index, k)] = {
                "scene_token": scene_token, "index": k, "u": _r(s.ego.u[k]), "u_mean": _r(s.ego.u_mean[k]),
                "speed_mps": round(float(s.ego.speed[k]), 5), "accel_mps2": round(float(s.ego.accel[k]), 5),
                "yaw_rate_rps": round(float(s.ego.yaw_rate[k]), 6)}
        for a_index, a in enumerate(s.agents):
            instances[tok("instance", s.index, a_index)] = a.role
    return {"format": SIDECAR_FORMAT, "version": SIDECAR_VERSION, "seed": world.seed,
            "val_fraction": world.val_fraction,
            "ego_model": {**asdict(world.bicycle), "sim_dt_s": SIM_DT_S},
            "scenes": scenes, "samples": samples, "instances": instances}


@dataclass(frozen=True)
class SceneInfo:
    """A scene of the sidecar: names, behaviour and its road network (global coordinates)."""

    token: str
    name: str
    split: str
    behaviour: str
    location: str
    left_hand_traffic: bool
    network: RoadNetwork


@dataclass(frozen=True)
class SampleControls:
    """The ego's controls and speed at one keyframe sample."""

    scene_token: str
    index: int
    u: tuple[float, float, float]
    u_mean: tuple[float, float, float]
    speed_mps: float
    accel_mps2: float
    yaw_rate_rps: float


@dataclass(frozen=True)
class WorldSidecar:
    """The parsed sidecar: ``scenes`` and ``samples`` keyed by nuScenes token."""

    seed: int
    ego_model: dict[str, float]
    scenes: dict[str, SceneInfo]
    samples: dict[str, SampleControls]
    instances: dict[str, str]
    val_fraction: float

    def scene_of_sample(self, sample_token: str) -> SceneInfo:
        return self.scenes[self.samples[sample_token].scene_token]


def load_world(dataroot: str | os.PathLike, version: str) -> WorldSidecar:
    """Read ``dataroot/version/vdrive_world.json`` (InputError naming the file when it is bad)."""
    path = Path(dataroot) / version / SIDECAR_NAME
    doc = read_json(path)
    if not isinstance(doc, dict) or doc.get("format") != SIDECAR_FORMAT:
        raise input_error(f"expected format {SIDECAR_FORMAT!r}", path, field="format")
    if doc.get("version") != SIDECAR_VERSION:
        raise input_error(f"unsupported version {doc.get('version')!r}, expected {SIDECAR_VERSION}",
                          path, field="version")
    try:
        scenes = {t: SceneInfo(t, d["name"], d["split"], d["behaviour"], d["location"],
                               bool(d["left_hand_traffic"]), RoadNetwork.from_json(d["road_network"]))
                  for t, d in doc["scenes"].items()}
        samples = {t: SampleControls(d["scene_token"], int(d["index"]), tuple(d["u"]), tuple(d["u_mean"]),
                                     float(d["speed_mps"]), float(d["accel_mps2"]), float(d["yaw_rate_rps"]))
                   for t, d in doc["samples"].items()}
        return WorldSidecar(int(doc["seed"]), dict(doc["ego_model"]), scenes, samples, dict(doc.get("instances", {})),
                            float(doc["val_fraction"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise input_error(f"malformed sidecar ({type(exc).__name__}: {exc})", path) from None
