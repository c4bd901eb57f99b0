"""OpenDriveVLA: ``pred_trajs_dict.json`` (DriveVLA/OpenDriveVLA ``drivevla/eval_drivevla.py``).

``{"<sample token>_trajectory": [[[x, y] x T]]}``: one trajectory per sample, (1, T, 2) or (T, 2),
absolute, in the GPT-Driver/UniAD LIDAR_TOP frame (x right, y forward). The pickled variant of
the same dict (``eval_share``) is read too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vdrive_eval.errors import input_error
from vdrive_eval.io.adapters._common import describe, token, trajectory, xy_list

NAME = "opendrivevla"
TITLE = "OpenDriveVLA"
FRAME = "lidar_top"
SUFFIX = "_trajectory"
EXPECTED = "a dict keyed '<sample token>_trajectory'"


def looks_like(obj: Any) -> bool:
    # one key with the suffix is enough: a key that does not parse is reported by parse()
    return isinstance(obj, dict) and any(isinstance(k, str) and k.endswith(SUFFIX) for k in obj)


def parse(obj: Any, path: Path) -> dict[str, dict]:
    if not isinstance(obj, dict) or not obj or "format" in obj:
        raise input_error(f"expected {EXPECTED}, found {describe(obj)}", path)
    out: dict[str, dict] = {}
    for key, value in obj.items():
        record = f"key {key!r}"
        if not isinstance(key, str) or not key.endswith(SUFFIX):
            raise input_error(f"does not parse as '<sample token>{SUFFIX}'", path, record)
        tok = token(key[: -len(SUFFIX)], path, record)
        out[tok] = {"trajectory": xy_list(trajectory(value, path, record))}
    return out
