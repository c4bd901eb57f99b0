"""json_fast.dumps_compact: the standard library's compact JSON bytes, written by orjson.

Cross-checked against ``json.dumps(obj, separators=(",", ":"), allow_nan=False)`` on hand-picked
floats (each decade, the two places orjson spells a float otherwise), random bit patterns, strings
that need escapes or look like numbers, and hypothesis-drawn records.
"""

from __future__ import annotations

import json
import random
import struct

import numpy as np
import pytest
from hypothesis import given, strategies as st

from vdrive_eval.io import json_fast
from vdrive_eval.io.json_fast import dumps_compact


def reference(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("ascii")


def test_the_two_spellings_orjson_differs_in_are_rewritten():
    # orjson alone: 0.00001 (Python 1e-05) and 1e-7 (Python 1e-07); the rewrite gives Python's
    orjson = pytest.importorskip("orjson")
    assert orjson.dumps([1e-05, -1.5e-07]) == b"[0.00001,-1.5e-7]"
    assert dumps_compact([1e-05, -1.5e-07]) == b"[1e-05,-1.5e-07]"
    assert dumps_compact({"a": 8.632771390308819e-05}) == b'{"a":8.632771390308819e-05}'


@pytest.mark.parametrize("mantissa", [1.0, 1.5, 9.999999, 1.2345678901234567, 5.0])
def test_every_decade(mantissa):
    values = []
    for k in range(-323, 309):
        v = mantissa * 10.0 ** k if k > -300 else mantissa * 1e-300 * 10.0 ** (k + 300)
        if np.isfinite(v):
            values += [v, -v]
    assert dumps_compact(values) == reference(values)


def test_random_bit_patterns_and_rounded_coordinates():
    rng = random.Random(0)
    floats = []
    while len(floats) < 60000:
        v = struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0]
        if np.isfinite(v):
            floats.append(v)
    # what gt build writes: metres rounded to 6 decimals, many near 0 and near a multiple of 10
    coords = np.round(np.random.default_rng(0).normal(0.0, 1e-3, 40000), 6) + 0.0
    near_ten = np.round(60.0 + np.random.default_rng(1).normal(0.0, 1e-4, 20000), 6)
    for values in (floats, coords.tolist(), near_ten.tolist(), [0.0, -0.0, 1.0, 1e16, 2.0 ** 53]):
        assert dumps_compact(values) == reference(values)


@pytest.mark.parametrize("text", [
    "scene-0103", "x:0.00001,", "[1e-7]", ",-2e-5]", "0.0000", "e-", "é", "tab\there", 'a "quote"',
    "back\\slash", "del\x7f", "\u2028", "",
])
def test_strings_are_left_as_they_are(text):
    # a number-like piece inside a string is never rewritten; a string that needs an escape goes to json.dumps
    obj = {text: [text, 1e-05], "k": text, "n": -3e-07}
    assert dumps_compact(obj) == reference(obj)


@pytest.mark.parametrize("obj", [
    2 ** 70, -(2 ** 64), {1: 2.5}, {None: 1}, (1e-05, True, None), np.float64(1e-05),
    1e-05, -0.0, "e-5", [], {},
])
def test_what_orjson_does_not_write_the_same_way(obj):
    assert dumps_compact(obj) == reference(obj)


def test_what_neither_writes_is_refused_alike():
    for obj in ([np.float32(0.5)], {"a": {1, 2}}):
        with pytest.raises(TypeError):
            reference(obj)
        with pytest.raises(TypeError):
            dumps_compact(obj)


def test_without_orjson_the_standard_library_writes(monkeypatch):
    monkeypatch.setattr(json_fast, "orjson_dumps", None)
    obj = {"a": [1e-05, 0.5, -7e-07], "s": "scene-0001"}
    assert dumps_compact(obj) == reference(obj)


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-(2 ** 70), 2 ** 70) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(st.characters(codec="utf-8"), max_size=12) | st.sampled_from(["0.0000", "e-5", ":1e-7,", "scene-0061"]),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=6), inner, max_size=6),
    max_leaves=40,
)


@given(_json)
def test_hypothesis_records(obj):
    assert dumps_compact(obj) == reference(obj)
