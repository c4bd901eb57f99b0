"""Multi-ability scores: hand-computed cases per Traffic-Signs mode, junction-threshold edges."""

from __future__ import annotations

import pytest

from vdrive_eval.closedloop.abilities import ABILITIES, ALL_ABILITY_TYPES, abilities_of, compute_abilities, junction_pass
from vdrive_eval.closedloop.records import parse_record
from vdrive_eval.errors import InputError

from .factories import raw_record


def rec(i, **kw):
    return parse_record(raw_record(i, **kw), "t.json")


def test_ability_lists_cover_the_44_bench2drive_types():
    sizes = {k: len(types) for k, (_, types) in ABILITIES.items()}
    assert sizes == {"merging": 16, "overtaking": 9, "emergency_brake": 12, "give_way": 2, "traffic_sign": 19}
    assert len(ALL_ABILITY_TYPES) == 44
    # a type may count for two abilities
    assert abilities_of("BlockedIntersection") == ["emergency_brake", "traffic_sign"]
    assert abilities_of("T_Junction") == ["traffic_sign"]
    assert abilities_of("NotAType") == []


def _routes():
    ok = dict(status="Perfect")
    # Merging: 1 of 2; Overtaking: 1 of 1; EB+TS (BlockedIntersection): 0 of 1; Give Way: 1 of 1;
    # TS only (T_Junction): one success, one failure with completion 60 %.
    return [
        (rec(1, **ok), "HighwayExit"),
        (rec(2, status="Failed", score_route=20.0), "HighwayExit"),
        (rec(3, **ok), "Accident"),
        (rec(4, status="Completed", score_route=100.0, red_light=["r"]), "BlockedIntersection"),
        (rec(5, **ok), "InvadingTurn"),
        (rec(6, **ok), "T_Junction"),
        (rec(7, status="Failed", score_route=60.0), "T_Junction"),
    ]


def test_strict_mode_hand_computed():
    out = compute_abilities(_routes(), mode="strict")
    a = out["abilities"]
    assert a["merging_pct"] == 50.0 and a["overtaking_pct"] == 100.0
    assert a["emergency_brake_pct"] == 0.0 and a["give_way_pct"] == 100.0
    assert a["traffic_sign_pct"] == pytest.approx(100 / 3)  # 1 of 3 TS routes
    assert a["traffic_sign_strict_pct"] == a["traffic_sign_pct"]
    assert a["mean_pct"] == pytest.approx((50 + 100 + 0 + 100 + 100 / 3) / 5)
    assert out["unavailable"] == {}


@pytest.mark.parametrize("mode", ["v003", "v004"])
def test_traffic_sign_unavailable_without_thresholds(mode):
    out = compute_abilities(_routes(), mode=mode)
    assert out["abilities"]["traffic_sign_pct"] is None and out["abilities"]["mean_pct"] is None
    assert "junction thresholds" in out["unavailable"]["traffic_sign_pct"]
    assert "traffic_sign_pct" in out["unavailable"]["mean_pct"]
    assert out["abilities"]["traffic_sign_strict_pct"] == pytest.approx(100 / 3)
    assert out["abilities"]["merging_pct"] == 50.0  # the other four do not need thresholds


# Thresholds 0.5 for every TS route: J passes for 6 (100 %, clean) and 7 (60 % > 50 %), fails for 4 (red light).
THR = {"4": 0.5, "6": 0.5, "7": 0.5}


def test_v003_counts_each_traffic_sign_route_twice():
    out = compute_abilities(_routes(), mode="v003", junction_thresholds=THR)
    ts = out["counts"]["traffic_sign"]
    assert (ts["success"], ts["total"]) == (1 + 2, 6)  # (S + J) / (2 N)
    assert out["abilities"]["traffic_sign_pct"] == 50.0
    assert out["abilities"]["mean_pct"] == pytest.approx((50 + 100 + 0 + 100 + 50) / 5)


def test_v004_tries_the_junction_test_only_on_failed_routes():
    out = compute_abilities(_routes(), mode="v004", junction_thresholds={"4": 0.5, "7": 0.5})
    ts = out["counts"]["traffic_sign"]
    assert (ts["success"], ts["total"], ts["junction_tested"]) == (2, 3, 2)  # route 6 by S, route 7 by J
    assert out["abilities"]["traffic_sign_pct"] == pytest.approx(200 / 3)


def test_missing_threshold_names_the_file_and_routes():
    with pytest.raises(InputError, match=r"thr.json: no junction threshold for Traffic Signs route\(s\) 6, 7"):
        compute_abilities(_routes(), mode="v003", junction_thresholds={"4": 0.5}, thresholds_file="thr.json")


@pytest.mark.parametrize(
    "score_route, threshold, kw, passes",
    [
        (60.0, 0.5999, {}, True),
        (60.0, 0.6, {}, False),  # strictly beyond the junction
        (60.0, 0.6001, {}, False),
        (100.0, 0.2, {"stop_infraction": ["s"]}, False),
        (100.0, 0.2, {"red_light": ["r"]}, False),
        (100.0, 0.2, {"collisions_vehicle": ["c"]}, True),  # only stop / red light matter here
    ],
)
def test_junction_test_edges(score_route, threshold, kw, passes):
    assert junction_pass(rec(1, score_route=score_route, status="Failed", **kw), threshold) is passes


def test_ability_without_routes_is_unavailable_not_zero():
    out = compute_abilities([(rec(1, status="Perfect"), "Accident")], mode="strict")
    assert out["abilities"]["overtaking_pct"] == 100.0
    assert out["abilities"]["give_way_pct"] is None and "give_way_pct" in out["unavailable"]
    assert out["abilities"]["mean_pct"] is None


def test_unknown_mode():
    with pytest.raises(InputError, match="unknown ability mode"):
        compute_abilities([], mode="v002")
