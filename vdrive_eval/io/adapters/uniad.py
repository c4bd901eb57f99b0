"""UniAD: the ``tools/test.py --out results.pkl`` pickle (OpenDriveLab/UniAD).

``{"bbox_results": [per-sample dict, ...], "planning_results_computed": ..., ...}``; each
per-sample dict has ``token`` (the sample token) and ``planning_traj``, a torch tensor (1, T, 2) of
absolute positions in the current LIDAR_TOP frame (x right, y forward). The dicts also carry the
tracking outputs (mmdet3d ``LiDARInstance3DBoxes``), which load as inert stand-ins. A bare list of
per-sample dicts is accepted too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vdrive_eval.errors import input_error
from vdrive_eval.io.adapters._common import describe, token, trajectory, xy_list

NAME = "uniad"
TITLE = "UniAD"
FRAME = "lidar_top"
EXPECTED = "a dict with key 'bbox_results' (a list of dicts with 'token' and 'planning_traj')"


def _items(obj: Any) -> list | None:
    if isinstance(obj, dict) and isinstance(obj.get("bbox_results"), list):
        return obj["bbox_results"]
    if isinstance(obj, list) and obj and all(isinstance(x, dict) and "planning_traj" in x for x in obj[:3]):
        return obj
    return None


def looks_like(obj: Any) -> bool:
    return _items(obj) is not None


def parse(obj: Any, path: Path) -> dict[str, dict]:
    items = _items(obj)
    if items is None:
        raise input_error(f"expected {EXPECTED}, found {describe(obj)}", path)
    out: dict[str, dict] = {}
    for i, item in enumerate(items):
        record = f"bbox_results[{i}]"
        if not isinstance(item, dict):
            raise input_error(f"is a {describe(item)}, expected a dict", path, record)
        for key in ("token", "planning_traj"):
            if key not in item:
                raise input_error(f"has no '{key}' (keys: {describe(item)})", path, record)
        tok = token(item["token"], path, record)
        record = f"bbox_results[{i}] (sample '{tok}')"
        if tok in out:
            raise input_error("sample token appears twice", path, record)
        out[tok] = {"trajectory": xy_list(trajectory(item["planning_traj"], path, record, "planning_traj"))}
    return out
