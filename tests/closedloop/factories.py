"""Small leaderboard records, checkpoint files and route XML written by the tests themselves."""

from __future__ import annotations

import json
from pathlib import Path

from vdrive_eval.closedloop.records import INFRACTION_KINDS


def speed_msg(pct: float | str) -> str:
    return f"Average speed is {pct}% of the surrounding traffic's one"


def raw_record(
    xml_id: int | str,
    status: str = "Completed",
    score_route: float = 100.0,
    score_penalty: float = 1.0,
    score_composed: float | None = None,
    speeds: tuple = (),
    scenario: str = "ParkingCutIn",
    route_length: float = 100.0,
    save_name: str | None = None,
    **infractions: list,
) -> dict:
    """One ``_checkpoint.records`` entry as the leaderboard writes it."""
    inf = {k: [] for k in INFRACTION_KINDS}
    inf["min_speed_infractions"] = [speed_msg(p) for p in speeds]
    for k, v in infractions.items():
        inf[k] = list(v)
    rid = f"RouteScenario_{xml_id}_rep0"
    return {
        "index": 0,
        "route_id": rid,
        "scenario_name": f"{scenario}_1",
        "weather_id": "0",
        "save_name": save_name or f"{rid}_Town12_{scenario}_1_0_01_01_00_00_00",
        "status": status,
        "num_infractions": sum(len(v) for v in inf.values()),
        "infractions": inf,
        "scores": {
            "score_route": score_route,
            "score_penalty": score_penalty,
            "score_composed": score_route * score_penalty if score_composed is None else score_composed,
        },
        "meta": {"route_length": route_length, "duration_game": 10.0, "duration_system": 20.0},
        "town_name": "Town12",
    }


def write_checkpoint(path: Path, records: list[dict], **top) -> Path:
    data = {
        "_checkpoint": {"global_record": {}, "progress": [len(records), len(records)], "records": records},
        "entry_status": "Finished",
        "eligible": True,
        "sensors": [],
        "values": [],
        "labels": [],
    }
    data.update(top)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))
    return path


def write_routes(path: Path, routes: list[tuple]) -> Path:
    """Route XML from (id, scenario type[, town]) tuples."""
    parts = ["<routes>"]
    for r in routes:
        rid, stype = r[0], r[1]
        town = r[2] if len(r) > 2 else "Town12"
        parts.append(
            f'<route id="{rid}" town="{town}"><waypoints><position x="0" y="0" z="0" /></waypoints>'
            f'<scenarios><scenario name="{stype}_1" type="{stype}"><trigger_point x="0" y="0" yaw="0" z="0" />'
            f"</scenario></scenarios></route>"
        )
    parts.append("</routes>")
    path.write_text("\n".join(parts))
    return path
