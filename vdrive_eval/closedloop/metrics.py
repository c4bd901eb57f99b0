"""Bench2Drive closed-loop metrics on validated route records (pure functions, no I/O).

Definitions (Bench2Drive v0.0.3 = v0.0.4 for these; ``tools/merge_route_json.py`` and
``tools/efficiency_smoothness_benchmark.py``):

- **success** of a route: status ``Completed`` or ``Perfect`` and every infraction list empty
  except ``min_speed_infractions`` (which holds speed reports, not infractions).
- **Driving Score** = sum over records of ``score_composed`` / ``n_routes``: routes without a record
  count as 0. Scale 0..100.
- **Success Rate (%)** = 100 x number of successful records / ``n_routes``.
- **Efficiency** = mean over routes with at least one min-speed message of the route's mean
  min-speed percentage, values above 1000 % left out. Routes without messages, or whose every
  value is above 1000, are left out (and counted). Unit: % of the surrounding traffic's speed.
- **Infractions per km**: count of messages of each kind / km driven, where km driven =
  sum of route_length x score_route / 100 over records, in km (the leaderboard's definition).

Sums use :func:`math.fsum`, so results do not depend on record order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

from vdrive_eval.closedloop.records import INFRACTION_KINDS, MIN_SPEED_KEY, RouteRecord
from vdrive_eval.errors import input_error

#: Min-speed values above this (in %) are dropped before averaging, as Bench2Drive does.
EFFICIENCY_MAX_PCT = 1000.0


def is_success(record: RouteRecord) -> bool:
    """Bench2Drive's success test: target reached and no infraction other than min-speed reports."""
    if not record.target_reached:
        return False
    return all(len(msgs) == 0 for kind, msgs in record.infractions.items() if kind != MIN_SPEED_KEY)


def _check_n_routes(n_routes: int) -> None:
    if isinstance(n_routes, bool) or not isinstance(n_routes, int) or n_routes <= 0:
        raise input_error(f"n_routes must be a positive integer, got {n_routes!r}")


def driving_score(records: Sequence[RouteRecord], n_routes: int) -> float:
    """Sum of ``score_composed`` over ``records`` divided by ``n_routes`` (missing routes count 0)."""
    _check_n_routes(n_routes)
    return math.fsum(r.score_composed for r in records) / n_routes


def success_rate_pct(records: Sequence[RouteRecord], n_routes: int) -> float:
    """100 x (number of successful records) / ``n_routes``."""
    _check_n_routes(n_routes)
    return 100.0 * sum(1 for r in records if is_success(r)) / n_routes


def route_efficiency(record: RouteRecord) -> float | None:
    """Mean of the route's min-speed percentages that are <= 1000; None when there are none."""
    kept = [p for p in record.min_speed_pct if p <= EFFICIENCY_MAX_PCT]
    if not kept:
        return None
    return math.fsum(kept) / len(kept)


@dataclass(frozen=True)
class EfficiencyResult:
    """Efficiency (None when no route has a usable value) and how many routes it was averaged over."""

    value: float | None
    n_routes_used: int
    n_routes_without_messages: int
    n_routes_all_above_max: int


def efficiency(records: Iterable[RouteRecord]) -> EfficiencyResult:
    """Mean over routes of :func:`route_efficiency`; routes without a value are left out and counted.

    A route whose every value exceeds 1000 % is left out too (Bench2Drive's script would divide by
    zero there).
    """
    values = []
    no_messages = all_above = 0
    for r in records:
        if not r.min_speed_pct:
            no_messages += 1
            continue
        v = route_efficiency(r)
        if v is None:
            all_above += 1
            continue
        values.append(v)
    value = math.fsum(values) / len(values) if values else None
    return EfficiencyResult(value, len(values), no_messages, all_above)


def km_driven(records: Iterable[RouteRecord]) -> float:
    """Sum over records of route_length_m / 1000 x score_route / 100 (km)."""
    return math.fsum(r.route_length_m / 1000.0 * r.score_route / 100.0 for r in records)


def infraction_summary(records: Sequence[RouteRecord]) -> dict:
    """Counts of infraction messages by kind, per km driven, and routes with at least one.

    Returns ``{"km_driven": float, "kinds": {kind: {"count", "per_km", "n_routes"}},
    "outside_route_lanes_m": float}``; ``per_km`` is None when no distance was driven. Kinds are the
    leaderboard's twelve plus any other key the records carry. ``min_speed_infractions`` is listed
    but holds speed reports (one per route checkpoint), not infractions.
    """
    kinds = list(INFRACTION_KINDS)
    for r in records:
        for k in r.infractions:
            if k not in kinds:
                kinds.append(k)
    km = km_driven(records)
    out = {}
    for k in kinds:
        count = sum(len(r.messages(k)) for r in records)
        out[k] = {
            "count": count,
            "per_km": count / km if km > 0 else None,
            "n_routes": sum(1 for r in records if r.messages(k)),
        }
    return {
        "km_driven": km,
        "kinds": out,
        "outside_route_lanes_m": math.fsum(r.off_lane_m for r in records),
        "outside_route_lanes_pct_of_driven": (
            100.0 * math.fsum(r.off_lane_m for r in records) / (1000.0 * km) if km > 0 else None
        ),
    }

