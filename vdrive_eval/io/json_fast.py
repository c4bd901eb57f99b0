"""What lets a JSON reader skip the strict parse hooks: :func:`suspect_numbers` (whether some bytes may
hold a number the hooks of :func:`vdrive_eval.io.files.read_json` refuse), orjson's ``loads`` when it is
installed, and :func:`collector_paused` (the cyclic garbage collector off while parsed JSON, which
holds no cycles, is built). Used by the streamed JSON reader (:mod:`vdrive_eval.io.gt_stream`), the
compact form's reader (:mod:`vdrive_eval.io.gt_npz`) and the table reader of ``gt build``.
"""

from __future__ import annotations

import gc
import re
from contextlib import contextmanager
from typing import Iterator

# Numbers the strict reader's parse hooks may refuse: an integer of 19 or more digits (beyond what an
# int64 or a float holds exactly) or an exponent of three or more digits (it can overflow to inf).
# With every digit mapped to "0" both are literal searches; each hit is then checked to be a number
# (its digit run ends at a JSON delimiter), so a hex token inside a string is not one. A hit only
# sends the file down the strict path: a false alarm costs time, never a result.
_TO_ZERO = bytes.maketrans(b"123456789E", b"000000000e")
# literal-prefix regexes: the engine's prefix search is linear, where bytes.find degrades on text
# that is mostly "0" after the mapping
_LONG_RUN = re.compile(b"0" * 19)
_BIG_EXP = re.compile(rb"0e\+?000")
_DELIM = frozenset(b" \t\n\r,]}")
_OVERLAP = 40


def _run_end(t: bytes, j: int) -> int:
    while j < len(t) and t[j] == 0x30:
        j += 1
    return j


def suspect_numbers(data: bytes) -> bool:
    """Whether ``data`` may hold a number that the strict JSON reader refuses (see above).

    A digit run that reaches the end of ``data`` is left to the next call, whose data starts with
    the last ``_OVERLAP`` bytes of this one."""
    t = data.translate(_TO_ZERO)
    for pat in (_LONG_RUN, _BIG_EXP):
        for m in pat.finditer(t):
            j = _run_end(t, m.end())
            if j == len(t) or t[j] not in _DELIM:
                continue  # inside a string (or cut: the next call sees it)
            i = m.start()
            while pat is _LONG_RUN and i > 0 and t[i - 1] == 0x30:
                i -= 1
            if pat is _LONG_RUN and i > 0 and t[i - 1] == 0x2E:
                continue  # the digits of a fraction: any length is a finite float
            return True
    return False


try:  # parses a sample record about 2.5x faster than the standard library (a dependency; optional here)
    from orjson import dumps as orjson_dumps, loads as _orjson_loads
except ImportError:  # pragma: no cover - depends on the environment
    _orjson_loads = orjson_dumps = None


@contextmanager
def collector_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector (parsed JSON holds no cycles; its young objects need no walk)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
