"""Bench2Drive multi-ability success rates (Merging, Overtaking, Emergency Brake, Give Way, Traffic Signs).

Source of the definitions: Bench2Drive ``tools/ability_benchmark.py`` (v0.0.3 at ``21d85ee``,
v0.0.4 at ``7ec25d1``; both use the scenario-type lists below, the v0.0.3 typo-fixed ones).

- A route belongs to every ability whose list holds its scenario type (a type can be in two).
- Only routes **with a record** count: a route missing from the results leaves the ability's
  denominator (unlike Driving Score and Success Rate, which divide by all routes).
- An ability's value = 100 x successes / routes of that ability, with the Success Rate test.
- Traffic Signs adds a *junction test* J for each Traffic-Signs route: it passes when
  ``score_route / 100 > junction_completion`` and the route has no ``stop_infraction`` and no
  ``red_light``. ``junction_completion`` needs CARLA's map and comes from an input file here.
  Modes (``ability_mode``):

  - ``v003``: each TS route counts twice, once for the success test S and once for J:
    TS = (#S + #J) / (2 N_TS).
  - ``v004``: J is tried only on routes that failed S: TS = #(S or J) / N_TS.
  - ``strict``: S only: TS = #S / N_TS (needs no thresholds; not a published convention).

- Mean = plain average of the five abilities (None unless all five are available).
"""

from __future__ import annotations

from typing import Mapping, Sequence

from vdrive_eval.closedloop.metrics import is_success
from vdrive_eval.closedloop.records import RouteRecord
from vdrive_eval.closedloop.routes import route_id_sort_key
from vdrive_eval.errors import input_error

ABILITY_MODES = ("v003", "v004", "strict")
DEFAULT_ABILITY_MODE = "v003"

#: our key -> (Bench2Drive's name, scenario types); order is Table 3's column order.
ABILITIES: dict[str, tuple[str, frozenset[str]]] = {
    "merging": (
        "Merging",
        frozenset(
            {
                "CrossingBicycleFlow", "EnterActorFlow", "HighwayExit", "InterurbanActorFlow", "HighwayCutIn",
                "InterurbanAdvancedActorFlow", "MergerIntoSlowTrafficV2", "MergerIntoSlowTraffic",
                "NonSignalizedJunctionLeftTurn", "NonSignalizedJunctionRightTurn",
                "NonSignalizedJunctionLeftTurnEnterFlow", "ParkingExit", "SequentialLaneChange",
                "SignalizedJunctionLeftTurn", "SignalizedJunctionRightTurn", "SignalizedJunctionLeftTurnEnterFlow",
            }
        ),
    ),
    "overtaking": (
        "Overtaking",
        frozenset(
            {
                "Accident", "AccidentTwoWays", "ConstructionObstacle", "ConstructionObstacleTwoWays",
                "HazardAtSideLaneTwoWays", "HazardAtSideLane", "ParkedObstacleTwoWays", "ParkedObstacle",
                "VehicleOpensDoorTwoWays",
            }
        ),
    ),
    "emergency_brake": (
        "Emergency_Brake",
        frozenset(
            {
                "BlockedIntersection", "DynamicObjectCrossing", "HardBreakRoute", "OppositeVehicleTakingPriority",
                "OppositeVehicleRunningRedLight", "ParkingCutIn", "PedestrianCrossing", "ParkingCrossingPedestrian",
                "StaticCutIn", "VehicleTurningRoute", "VehicleTurningRoutePedestrian", "ControlLoss",
            }
        ),
    ),
    "give_way": ("Give_Way", frozenset({"InvadingTurn", "YieldToEmergencyVehicle"})),
    "traffic_sign": (
        "Traffic_Signs",
        frozenset(
            {
                "BlockedIntersection", "OppositeVehicleTakingPriority", "OppositeVehicleRunningRedLight",
                "PedestrianCrossing", "VehicleTurningRoute", "VehicleTurningRoutePedestrian", "EnterActorFlow",
                "CrossingBicycleFlow", "NonSignalizedJunctionLeftTurn", "NonSignalizedJunctionRightTurn",
                "NonSignalizedJunctionLeftTurnEnterFlow", "SignalizedJunctionLeftTurn",
                "SignalizedJunctionRightTurn", "SignalizedJunctionLeftTurnEnterFlow", "T_Junction",
                "VanillaNonSignalizedTurn", "VanillaSignalizedTurnEncounterGreenLight",
                "VanillaSignalizedTurnEncounterRedLight", "VanillaNonSignalizedTurnEncounterStopsign",
            }
        ),
    ),
}

ALL_ABILITY_TYPES = frozenset().union(*(types for _, types in ABILITIES.values()))

NO_THRESHOLDS_REASON = (
    "Traffic Signs in {mode} mode needs per-route junction thresholds computed with CARLA's map "
    "(give them with --junction-thresholds FILE); the strict-only value, which leaves the junction "
    "test out, is traffic_sign_strict_pct"
)


def abilities_of(scenario_type: str) -> list[str]:
    """The ability keys whose scenario-type list holds ``scenario_type``."""
    return [key for key, (_, types) in ABILITIES.items() if scenario_type in types]


def junction_pass(record: RouteRecord, threshold: float) -> bool:
    """The Traffic-Signs junction test: route completion beyond the junction and no stop/red-light infraction."""
    return (
        record.score_route / 100.0 > threshold
        and not record.messages("stop_infraction")
        and not record.messages("red_light")
    )


def _pct(success: int, total: int) -> float | None:
    return 100.0 * success / total if total else None


def compute_abilities(
    routes: Sequence[tuple[RouteRecord, str]],
    mode: str = DEFAULT_ABILITY_MODE,
    junction_thresholds: Mapping[str, float] | None = None,
    thresholds_file: object = None,
) -> dict:
    """Ability success rates from ``(record, scenario type)`` pairs (one per evaluated route).

    Returns ``{"abilities": {merging_pct, overtaking_pct, emergency_brake_pct, give_way_pct,
    traffic_sign_pct, mean_pct, traffic_sign_strict_pct}, "counts": {...}, "unavailable": {key: reason}}``;
    values are percentages or None (with the reason in ``unavailable``). ``junction_thresholds``
    maps XML route ids to ``junction_completion``; a Traffic-Signs route that needs one and has
    none raises InputError naming ``thresholds_file``.
    """
    if mode not in ABILITY_MODES:
        raise input_error(f"unknown ability mode {mode!r}; expected one of {', '.join(ABILITY_MODES)}")
    counts = {key: {"success": 0, "total": 0} for key in ABILITIES}
    ts_routes: list[tuple[RouteRecord, bool]] = []
    for record, stype in routes:
        ok = is_success(record)
        for key in abilities_of(stype):
            counts[key]["total"] += 1
            counts[key]["success"] += int(ok)
        if stype in ABILITIES["traffic_sign"][1]:
            ts_routes.append((record, ok))

    unavailable: dict[str, str] = {}
    values: dict[str, float | None] = {}
    for key in ABILITIES:
        values[f"{key}_pct"] = _pct(counts[key]["success"], counts[key]["total"])
        if values[f"{key}_pct"] is None:
            unavailable[f"{key}_pct"] = f"no evaluated route has a scenario type of ability {ABILITIES[key][0]}"

    ts = counts["traffic_sign"]
    strict_success, n_ts = ts["success"], ts["total"]
    ts["strict_success"], ts["strict_total"] = strict_success, n_ts
    ts["junction_tested"] = 0
    ts["junction_success"] = 0
    values["traffic_sign_strict_pct"] = _pct(strict_success, n_ts)

    if mode == "strict" or n_ts == 0:
        pass  # traffic_sign_pct already = strict value (or unavailable when n_ts == 0)
    elif junction_thresholds is None:
        values["traffic_sign_pct"] = None
        unavailable["traffic_sign_pct"] = NO_THRESHOLDS_REASON.format(mode=mode)
    else:
        needs = [r for r, ok in ts_routes if mode == "v003" or not ok]
        missing = sorted({r.xml_id for r in needs if r.xml_id not in junction_thresholds}, key=route_id_sort_key)
        if missing:
            raise input_error(
                f"no junction threshold for Traffic Signs route(s) {', '.join(missing)} "
                f"(needed in {mode} mode)",
                thresholds_file,
            )
        j_success = sum(1 for r in needs if junction_pass(r, junction_thresholds[r.xml_id]))
        ts["junction_tested"], ts["junction_success"] = len(needs), j_success
        if mode == "v003":
            ts["success"], ts["total"] = strict_success + j_success, 2 * n_ts
        else:
            ts["success"], ts["total"] = strict_success + j_success, n_ts
        values["traffic_sign_pct"] = _pct(ts["success"], ts["total"])

    five = [values[f"{key}_pct"] for key in ABILITIES]
    if all(v is not None for v in five):
        values["mean_pct"] = sum(five) / len(five)
    else:
        gone = [k for k in ABILITIES if values[f"{k}_pct"] is None]
        values["mean_pct"] = None
        unavailable["mean_pct"] = f"needs all five abilities; unavailable: {', '.join(f'{k}_pct' for k in gone)}"

    ordered = {f"{key}_pct": values[f"{key}_pct"] for key in ABILITIES}
    ordered["mean_pct"] = values["mean_pct"]
    ordered["traffic_sign_strict_pct"] = values["traffic_sign_strict_pct"]
    return {"abilities": ordered, "counts": counts, "unavailable": unavailable}
