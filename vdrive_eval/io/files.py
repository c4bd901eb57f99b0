"""Strict JSON reading and atomic writing shared by every reader and writer."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from vdrive_eval.errors import input_error


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} is not allowed")


def read_json(path: str | os.PathLike, object_pairs_hook=None) -> Any:
    """Parse a JSON file strictly (NaN/Infinity rejected), raising InputError that names the file.

    ``object_pairs_hook`` is passed to :func:`json.loads` (e.g. to reject duplicate keys).
    """
    path = Path(path)
    if not path.exists():
        raise input_error("file not found", path)
    if path.is_dir():
        raise input_error("is a folder, expected a JSON file", path)
    text = path.read_text(encoding="utf-8")
    if not text.strip():
        raise input_error("file is empty", path)
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=object_pairs_hook)
    except json.JSONDecodeError as exc:
        raise input_error(f"malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", path) from None
    except ValueError as exc:
        raise input_error(f"malformed JSON: {exc}", path) from None


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    # mkstemp creates the file 0600; give it the mode an ordinary open() would (0666 less the umask)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 text atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: Any, indent: int | None = 1) -> Path:
    """Serialise ``obj`` as strict JSON (NaN refused) and write it atomically."""
    return write_text_atomic(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def check_header(raw: dict, fmt: str, version: int, file: object) -> str:
    """Check the ``format``/``version``/``frame`` keys shared by our file formats; return the frame."""
    from vdrive_eval.types import FRAMES  # noqa: PLC0415

    if raw.get("format") != fmt:
        raise input_error(f"format is {raw.get('format')!r}, expected {fmt!r}", file, field="format")
    if raw.get("version") != version:
        raise input_error(f"version {raw.get('version')!r} is not supported (expected {version})", file, field="version")
    frame = raw.get("frame")
    if frame not in FRAMES:
        raise input_error(f"unknown frame {frame!r}, expected one of {FRAMES}", file, field="frame")
    return frame
