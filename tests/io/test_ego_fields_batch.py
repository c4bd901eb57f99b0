"""``ego_fields_plain`` (all records' ego fields judged at once) agrees with ``check_ego_fields`` record by
record: True exactly when every record passes (a property over spoilt records), and the compact reader
that uses it still names the first bad record and field."""

from __future__ import annotations

import copy

import pytest
from hypothesis import given, strategies as st

from vdrive_eval.errors import InputError
from vdrive_eval.io.gt_fields import check_ego_fields, ego_fields_plain
from vdrive_eval.io.gt_model import EGO_STATUS_KEYS


def _record(i: int) -> dict:
    return {"token": f"t{i}", "ego_status": {k: 0.5 * j + i for j, k in enumerate(EGO_STATUS_KEYS)},
            "ego_status_valid": dict.fromkeys(EGO_STATUS_KEYS, True),
            "ego_past": [[-2.0, 0.1], [-1.0, 0.0]], "ego_past_valid": [True, True]}


def _passes(records: list) -> bool:
    try:
        for r in records:
            check_ego_fields(r, "f", "r")
    except InputError:
        return False
    return True


VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**400, 10**400),
                   st.sampled_from([0, 0.0, -0.0, 1e6, -1e6, 1e6 + 0.5, True, False, "1.0", None, [1.0]]))
SPOIL = st.one_of(
    st.tuples(st.just("status"), st.sampled_from(EGO_STATUS_KEYS), VALUES),
    st.tuples(st.just("valid"), st.sampled_from(EGO_STATUS_KEYS), st.sampled_from([False, True, 0, 1, None])),
    st.tuples(st.just("past"), st.integers(0, 1), st.one_of(VALUES, st.just([0.0, 0.0]), st.just([1.0]))),
    st.tuples(st.just("pastvalid"), st.integers(0, 1), st.sampled_from([False, True, 0, None])),
    st.tuples(st.just("drop"), st.sampled_from(["ego_status", "ego_past", "ego_past_valid", "ego_status_valid"]),
              st.none()),
    st.tuples(st.just("extra"), st.sampled_from(["ego_status", "ego_status_valid"]), st.none()),
    st.tuples(st.just("rows"), st.sampled_from([[], [[0.0, 0.0]], [[0.0, 0.0]] * 3, "x"]), st.none()),
)


@given(st.lists(st.tuples(st.integers(0, 4), SPOIL), max_size=3))
def test_plain_exactly_when_every_record_passes(spoils):
    records = [_record(i) for i in range(5)]
    for i, (what, key, value) in spoils:
        r = records[i]
        if what == "status":
            r["ego_status"][key] = value
        elif what == "valid":
            r["ego_status_valid"][key] = value
        elif what == "past":
            r["ego_past"][key] = [value, 0.0] if not isinstance(value, list) else value
        elif what == "pastvalid":
            r["ego_past_valid"][key] = value
        elif what == "drop":
            r.pop(key, None)
        elif what == "extra":
            r[key]["extra"] = 0.0
        else:
            r["ego_past"] = copy.deepcopy(key)
    assert ego_fields_plain(records) is _passes(records)


@pytest.mark.parametrize("spoil, passes", [
    (lambda r: r["ego_status"].update(vx=0.0) or r["ego_status_valid"].update(vx=False), True),  # unavailable: 0
    (lambda r: r["ego_status_valid"].update(vx=False), False),  # unavailable but not 0
    (lambda r: r.update(ego_past=[[0.0, 0.0], [-1.0, 0.0]], ego_past_valid=[False, True]), True),
    (lambda r: r["ego_past_valid"].__setitem__(0, False), False),  # a missing row that is not [0, 0]
    (lambda r: r["ego_status"].update(ax=1e6), True),  # at the bound
    (lambda r: r["ego_status"].update(ax=1e6 + 1), False),  # beyond it
    (lambda r: r["ego_status"].update(ay=True), False),  # a boolean is not a number
    (lambda r: r["ego_status"].update(ay=3), True),  # an integer is
])
def test_hand_cases(spoil, passes):
    records = [_record(i) for i in range(3)]
    spoil(records[1])
    assert _passes(records) is passes
    assert ego_fields_plain(records) is passes


def test_an_integer_beyond_any_float_is_named():
    r = _record(0)
    r["ego_status"]["vx"] = 10**400
    with pytest.raises(InputError, match=r"r: field 'ego_status.vx': integer of 1329 bits is too large"):
        check_ego_fields(r, "f", "r")
