"""What lets a JSON reader skip the strict parse hooks: :func:`suspect_numbers` (whether some bytes may
hold a number the hooks of :func:`vdrive_eval.io.files.read_json` refuse), orjson's ``loads`` when it is
installed, and :func:`collector_paused` (the cyclic garbage collector off while parsed JSON, which
holds no cycles, is built). Used by the streamed JSON reader (:mod:`vdrive_eval.io.gt_stream`), the
compact form's reader (:mod:`vdrive_eval.io.gt_npz`) and the table reader of ``gt build``.

And the other way, :func:`dumps_compact`: the standard library's compact JSON bytes, written by orjson
(``gt build`` writes each sample's line with it).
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


# where orjson spells a float unlike ``float.__repr__`` (which ``json.dumps`` writes): it writes [1e-5, 1e-4)
# without an exponent ("0.00001", Python "1e-05") and a one-digit negative exponent unpadded ("1e-7",
# Python "1e-07"). Every other float has the same text (both write the shortest digits that read back
# to it; tests/io/test_json_fast.py checks random bit patterns and every decade).
_SPELLED_APART = (b"0.0000", b"e-")
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:e[-+]\d+)?")
_NUMBER_BYTES = frozenset(b"0123456789.-+e")


def dumps_compact(obj: object) -> bytes:
    """``json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()`` (ASCII, ``ensure_ascii``), about
    4x faster for a ground-truth sample: orjson's bytes with the few floats it spells otherwise rewritten
    by ``repr``. Where orjson's text could differ in another way, the standard library writes it: a
    string that needs an escape (a quote, a backslash, a control or non-ASCII character, DEL), an
    integer beyond 64 bits, a key that is not a string, a type orjson does not write (numpy scalars).

    Every float in ``obj`` must be finite (orjson writes NaN and infinity as ``null`` where
    ``json.dumps`` refuses them): the caller's guarantee, as for the ground-truth builder, whose every
    computed float passes :func:`vdrive_eval.io.nuscenes._round`'s check."""
    out = None
    if orjson_dumps is not None:
        try:
            out = orjson_dumps(obj)
        except TypeError:  # orjson.JSONEncodeError too
            pass
    if out is None or not out.isascii() or b"\\" in out or b"\x7f" in out:
        import json  # noqa: PLC0415

        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("ascii")
    return _python_floats(out)


def _python_floats(out: bytes) -> bytes:
    """orjson's compact text ``out`` (ASCII, no backslash: a ``"`` only opens or closes a string) with each
    float that holds one of :data:`_SPELLED_APART` outside a string written as ``repr`` writes it."""
    hits = []
    for pat in _SPELLED_APART:
        i = out.find(pat)
        while i != -1:
            hits.append(i)
            i = out.find(pat, i + len(pat))
    if not hits:
        return out
    hits.sort()
    pieces, done, seen, quotes = [], 0, 0, 0
    for i in hits:
        while i > 0 and out[i - 1] in _NUMBER_BYTES:
            i -= 1
        if i < done:
            continue  # in the number just rewritten
        quotes += out.count(b'"', seen, i)  # the quotes before i, counted once over the whole text
        seen = i
        if quotes % 2 or (i > 0 and out[i - 1] not in b":,["):
            continue  # inside a string ("scene-0103")
        m = _NUMBER.match(out, i)
        if m is None or (m.end() < len(out) and out[m.end()] not in b",]}"):
            continue
        text = m.group()
        if b"." in text or b"e" in text:  # a float (orjson writes an integer as its digits)
            pieces += [out[done:i], repr(float(text)).encode("ascii")]
            done = m.end()
    if not pieces:
        return out
    pieces.append(out[done:])
    return b"".join(pieces)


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
