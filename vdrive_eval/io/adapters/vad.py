"""VAD: ``plan_results`` of ``results_nusc.pkl`` / ``results_nusc.json`` (hustvl/VAD).

``{"meta": ..., "results": ..., "map_results": ..., "plan_results": {token: [ego_fut_preds,
ego_fut_cmd]}}``: ``ego_fut_preds`` is (3, T, 2) per-step *offsets*, one mode per command, and
``ego_fut_cmd`` the one-hot command in the order [Right, Left, Straight] (any shape holding 3
values, e.g. (1, 1, 3)). As VAD's own test code does, the mode is the first non-zero entry of the
command and the offsets are summed cumulatively to absolute positions in the current LIDAR_TOP
frame. The command goes into the output's ``command``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vdrive_eval.errors import input_error
from vdrive_eval.io.adapters._common import HORIZON, as_array, check_finite, describe, token, xy_list
from vdrive_eval.types import Command

NAME = "vad"
TITLE = "VAD"
FRAME = "lidar_top"
EXPECTED = "a dict with key 'plan_results' ({token: [ego_fut_preds (3, 6, 2), ego_fut_cmd one-hot]})"

#: VAD's command order in ``ego_fut_cmd``.
VAD_COMMANDS = (Command.RIGHT, Command.LEFT, Command.STRAIGHT)
MODES_SHAPE = (len(VAD_COMMANDS), HORIZON, 2)


def looks_like(obj: Any) -> bool:
    return isinstance(obj, dict) and isinstance(obj.get("plan_results"), dict)


def command_index(value: Any, path: Path, record: str) -> int:
    """Index into [Right, Left, Straight] of a one-hot command holding 3 values."""
    cmd = as_array(value, path, record, "ego_fut_cmd")
    if cmd.size != len(VAD_COMMANDS):
        raise input_error(f"has shape {tuple(cmd.shape)}, expected 3 values (one-hot [Right, Left, Straight])",
                          path, record, "ego_fut_cmd")
    cmd = cmd.reshape(-1)
    if not (np.all((cmd == 0) | (cmd == 1)) and cmd.sum() == 1):
        raise input_error(f"is {cmd.tolist()}, expected a one-hot [Right, Left, Straight]", path, record, "ego_fut_cmd")
    return int(np.flatnonzero(cmd)[0])


def parse(obj: Any, path: Path) -> dict[str, dict]:
    if not looks_like(obj):
        raise input_error(f"expected {EXPECTED}, found {describe(obj)}", path)
    out: dict[str, dict] = {}
    for key, value in obj["plan_results"].items():
        tok = token(key, path, "plan_results")
        record = f"plan_results '{tok}'"
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise input_error(f"is a {describe(value)}, expected [ego_fut_preds, ego_fut_cmd]", path, record)
        modes = as_array(value[0], path, record, "ego_fut_preds")
        if modes.shape != MODES_SHAPE:
            raise input_error(f"has shape {tuple(modes.shape)}, expected {MODES_SHAPE} (offsets per command)",
                              path, record, "ego_fut_preds")
        idx = command_index(value[1], path, record)
        check_finite(modes[idx], path, record, "ego_fut_preds")
        traj = np.cumsum(modes[idx], axis=0)
        out[tok] = {"trajectory": xy_list(traj), "command": VAD_COMMANDS[idx].value}
    return out
