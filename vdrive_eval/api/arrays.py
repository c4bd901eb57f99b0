"""What the Python API accepts as arrays: numpy arrays, nested sequences of numbers, or torch tensors.

A tensor may live on any device and carry gradients: it is detached and copied to the CPU. torch is
never imported here: an object can only be a tensor if torch is already loaded (``sys.modules``), so
a program without torch never pays for it.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from vdrive_eval.errors import input_error
from vdrive_eval.io.files import real_array


def to_numpy(value: Any, source: str, field: str) -> np.ndarray:
    """``value`` as a numpy array (of its own dtype: the caller checks the dtype, shape and values).

    Tensors: detached, ``bfloat16`` widened to ``float32`` (numpy has no bfloat16; every bfloat16 is
    exactly a float32), moved to the CPU. Nested lists and tuples go through
    :func:`vdrive_eval.io.files.real_array`, which refuses strings, booleans and None by name.
    """
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(value, torch.Tensor):
        t = value.detach().to(torch.float32) if value.dtype == torch.bfloat16 else value
        try:
            return t.numpy(force=True)  # detached, on the CPU, conjugate and negative bits resolved
        except (TypeError, RuntimeError, NotImplementedError) as exc:  # quantized or meta tensors, dtypes numpy lacks
            raise input_error(f"is a tensor of dtype {t.dtype} on {t.device} that cannot be read as numbers "
                              f"({str(exc).splitlines()[0]})", source, field=field) from None
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, (list, tuple)):
        return real_array(value, source, None, field)
    raise input_error(f"expected a numpy array, a torch tensor or nested lists of numbers, got {type(value).__name__}",
                      source, field=field)


def token_list(tokens: Any, source: str) -> list[str]:
    """``tokens`` (a list, tuple or 1-D array of sample tokens) as a list of str; anything else is refused."""
    if type(tokens) is list and all(type(t) is str for t in tokens):  # the usual case, decided at once
        return list(tokens)
    if isinstance(tokens, str):
        raise input_error("expected a sequence of sample tokens, got one string (wrap it in a list)", source,
                          field="tokens")
    if isinstance(tokens, np.ndarray):
        if tokens.ndim != 1:
            raise input_error(f"has shape {tokens.shape}, expected (B,): one sample token per trajectory", source,
                              field="tokens")
        tokens = tokens.tolist()
    if not isinstance(tokens, (list, tuple)):
        raise input_error(f"expected a list of sample tokens (str), got {type(tokens).__name__}", source, field="tokens")
    for t in tokens:
        if not isinstance(t, str):
            raise input_error(f"holds {type(t).__name__} {str(t)[:40]!r} where a sample token (str) belongs", source,
                              field="tokens")
    return list(tokens)
