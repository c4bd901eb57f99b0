"""GPT-Driver: ``outputs/<name>.pkl`` (PointsCoder/GPT-Driver ``gpt-driver/test.py``).

``{sample token: ndarray (T, 2)}``, absolute, LIDAR_TOP frame (x right, y forward), parsed by
GPT-Driver from the model's last text line. A numpy-only pickle: reading it never imports torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vdrive_eval.errors import input_error
from vdrive_eval.io.adapters._common import TOKEN_RE, describe, token, trajectory, xy_list

NAME = "gpt-driver"
TITLE = "GPT-Driver"
FRAME = "lidar_top"
EXPECTED = "a dict {sample token: array (6, 2)}"


def looks_like(obj: Any) -> bool:
    # one token key is enough: a key that does not parse is reported by parse()
    return isinstance(obj, dict) and any(isinstance(k, str) and TOKEN_RE.match(k) for k in obj)


def parse(obj: Any, path: Path) -> dict[str, dict]:
    if not isinstance(obj, dict) or not obj or "format" in obj:
        raise input_error(f"expected {EXPECTED}, found {describe(obj)}", path)
    out: dict[str, dict] = {}
    for key, value in obj.items():
        tok = token(key, path, f"key {key!r}")
        record = f"sample '{tok}'"
        if isinstance(value, str):
            raise input_error("is text, expected an array (6, 2); this looks like GPT-Driver's "
                              "<name>_text.pkl: convert <name>.pkl instead", path, record)
        out[tok] = {"trajectory": xy_list(trajectory(value, path, record))}
    return out
