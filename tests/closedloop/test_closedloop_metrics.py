"""DS, SR, Efficiency and infraction rates: hand-computed cases, edges at the thresholds, properties."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vdrive_eval.closedloop.metrics import (
    driving_score,
    efficiency,
    infraction_summary,
    is_success,
    km_driven,
    route_efficiency,
    success_rate_pct,
)
from vdrive_eval.closedloop.records import parse_record
from vdrive_eval.errors import InputError

from .factories import raw_record


def rec(i, **kw):
    return parse_record(raw_record(i, **kw), "t.json")


@pytest.mark.parametrize(
    "kw, success",
    [
        (dict(status="Perfect"), True),
        (dict(status="Completed", speeds=("20", "30")), True),  # min-speed reports do not count
        (dict(status="Completed", collisions_vehicle=["hit"]), False),
        (dict(status="Completed", route_timeout=["Route timeout."]), False),
        (dict(status="Completed", outside_route_lanes=["... for about 1.0 meters (1% of ...)"]), False),
        (dict(status="Completed", scenario_timeouts=["t"]), False),
        (dict(status="Failed - Agent got blocked", score_route=99.9), False),
        (dict(status="Failed"), False),  # no infraction but target not reached
        (dict(status="Started", score_route=0.0), False),
    ],
    ids=["perfect", "completed-min-speed-only", "collision", "route-timeout", "off-lane", "scenario-timeout",
         "blocked", "failed-clean", "started"],
)
def test_success_predicate(kw, success):
    assert is_success(rec(1, **kw)) is success


def test_driving_score_and_success_rate_hand_computed():
    # 3 records of 5 routes: scores 100, 50*0.6=30, 0 -> DS = 130/5 = 26; 1 success -> SR = 20 %.
    records = [
        rec(1, status="Perfect"),
        rec(2, status="Completed", score_route=50.0, score_penalty=0.6, collisions_vehicle=["x"]),
        rec(3, status="Failed - TickRuntime", score_route=0.0),
    ]
    assert driving_score(records, 5) == pytest.approx(26.0)
    assert success_rate_pct(records, 5) == pytest.approx(20.0)
    # missing routes count as zero: the denominator is the route count, not the record count
    assert driving_score(records, 3) == pytest.approx(130 / 3)


def test_driving_score_uses_score_composed_not_the_product():
    r = rec(1, score_route=100.0, score_penalty=0.5, score_composed=42.0)
    assert driving_score([r], 1) == 42.0


def test_bad_n_routes():
    with pytest.raises(InputError):
        driving_score([], 0)


def test_efficiency_hand_computed_and_1000_edge():
    # route 1: mean(100, 200) = 150; route 2: 1000 kept, 1000.01 dropped -> 1000; route 3: no messages (left out)
    records = [rec(1, speeds=("100", "200")), rec(2, speeds=("1000", "1000.01")), rec(3)]
    assert route_efficiency(records[1]) == 1000.0
    e = efficiency(records)
    assert e.value == pytest.approx((150 + 1000) / 2)
    assert (e.n_routes_used, e.n_routes_without_messages, e.n_routes_all_above_max) == (2, 1, 0)


def test_efficiency_route_with_only_values_above_1000_is_left_out_not_a_crash():
    e = efficiency([rec(1, speeds=("1500",)), rec(2, speeds=("80",))])
    assert e.value == 80.0 and e.n_routes_all_above_max == 1


def test_efficiency_unavailable_without_messages():
    assert efficiency([rec(1)]).value is None


def test_infraction_summary_per_km():
    # km driven = 0.2 km * 100 % + 1.0 km * 50 % = 0.7 km
    records = [
        rec(1, route_length=200.0, collisions_vehicle=["a", "b"]),
        rec(2, route_length=1000.0, score_route=50.0, status="Failed",
            collisions_vehicle=["c"], red_light=["r"],
            outside_route_lanes=["Agent went outside its route lanes for about 7.0 meters (1.4% of the completed route)"]),
    ]
    assert km_driven(records) == pytest.approx(0.7)
    s = infraction_summary(records)
    assert s["kinds"]["collisions_vehicle"] == {"count": 3, "per_km": pytest.approx(3 / 0.7), "n_routes": 2}
    assert s["kinds"]["red_light"]["count"] == 1 and s["kinds"]["route_timeout"]["count"] == 0
    assert s["outside_route_lanes_m"] == 7.0
    assert s["outside_route_lanes_pct_of_driven"] == pytest.approx(100 * 7.0 / 700.0)


def test_infraction_summary_without_distance_driven():
    s = infraction_summary([rec(1, score_route=0.0, status="Failed", vehicle_blocked=["b"])])
    assert s["km_driven"] == 0 and s["kinds"]["vehicle_blocked"]["per_km"] is None


record_args = st.builds(
    lambda i, done, penalty, speeds: dict(
        xml_id=i,
        status="Completed" if done else "Failed",
        score_route=100.0 if done else 40.0,
        score_penalty=penalty,
        speeds=tuple(f"{s:.2f}" for s in speeds),
    ),
    st.integers(0, 10**6),
    st.booleans(),
    st.sampled_from([1.0, 0.6, 0.36, 0.5]),
    st.lists(st.floats(0, 2000), max_size=5),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(record_args, min_size=1, max_size=12), st.randoms())
def test_metrics_do_not_depend_on_record_order(args, rnd):
    records = [parse_record(raw_record(**a), "t.json") for a in args]
    shuffled = list(records)
    rnd.shuffle(shuffled)
    n = len(records) + 3
    assert driving_score(records, n) == driving_score(shuffled, n)
    assert success_rate_pct(records, n) == success_rate_pct(shuffled, n)
    assert efficiency(records).value == efficiency(shuffled).value
    # DS is bounded by the route completion summed over n_routes
    assert driving_score(records, n) <= math.fsum(r.score_route for r in records) / n + 1e-9
