"""Route files (leaderboard route XML) and per-route junction thresholds.

A route XML (``bench2drive220.xml``, a Dev10 subset, ...) is ``<routes><route id=".." town="..">``
with ``<scenarios><scenario name=".." type=".."/>``. A route's *scenario type* is the ``type`` of its
first scenario, as in Bench2Drive's ``tools/ability_benchmark.py``.

Junction thresholds are the ``junction_completion`` fractions of the Traffic-Signs junction test
(v0.0.3/v0.0.4), which need CARLA's map to compute; this toolkit only reads them from a JSON file
``{"<xml route id>": <fraction>, ...}``.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from vdrive_eval.closedloop.records import split_route_id
from vdrive_eval.errors import input_error
from vdrive_eval.io.files import require_file
from vdrive_eval.io.files import read_json


@dataclass(frozen=True)
class RouteInfo:
    """One route of a route file: its XML ``id``, town and scenario type (first scenario's ``type``)."""

    route_id: str
    town: str | None
    scenario_type: str


def read_route_file(path: str | os.PathLike) -> dict[str, RouteInfo]:
    """Parse a leaderboard route XML into ``{xml route id: RouteInfo}`` in file order.

    InputError (naming the file and the route) for unreadable XML, a route without ``id``, a
    duplicated ``id`` or a route without a typed scenario.
    """
    path = require_file(path, "a route XML file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise input_error(f"cannot read: {exc.strerror or exc}", path) from None
    _refuse_dtd(data, path)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise input_error(f"malformed XML: {exc}", path) from None
    if root.tag != "routes":
        raise input_error(f"root element is <{root.tag}>, expected <routes> (a leaderboard route file)", path)
    routes: dict[str, RouteInfo] = {}
    for i, route in enumerate(root.findall("route")):
        rid = route.get("id")
        if rid is None or not rid.strip():
            raise input_error("has no 'id' attribute", path, f"route element {i}")
        rid = rid.strip()
        if rid in routes:
            raise input_error("duplicated route id", path, f"route {rid}")
        scenario = route.find("scenarios/scenario")
        stype = scenario.get("type") if scenario is not None else None
        if not stype:
            raise input_error("has no <scenarios><scenario type=...> element", path, f"route {rid}")
        routes[rid] = RouteInfo(route_id=rid, town=route.get("town"), scenario_type=stype)
    if not routes:
        raise input_error("contains no <route> elements", path)
    return routes


class _Declared(Exception):
    pass


def _refuse_dtd(data: bytes, path: object) -> None:
    """InputError when the XML declares a DTD (``<!DOCTYPE``, and with it any ``<!ENTITY``): a route file
    has no use for one, and an internal entity would be expanded by the parser (an entity that holds ten
    of another, nine levels deep, is a billion copies). Found with expat itself, whatever the encoding,
    before anything is expanded; malformed XML is left to the parse that follows."""
    from xml.parsers import expat  # noqa: PLC0415

    def refuse(*_args: object) -> None:
        raise _Declared

    parser = expat.ParserCreate()
    parser.StartDoctypeDeclHandler = refuse
    parser.EntityDeclHandler = refuse
    try:
        parser.Parse(data, True)
    except _Declared:
        raise input_error("declares a DTD or entities (<!DOCTYPE>, <!ENTITY>), which a route file does not use; "
                          "refused rather than expanded", path) from None
    except expat.ExpatError:
        pass


def route_id_sort_key(rid: str) -> tuple:
    """Sort numeric XML route ids numerically, others after them by name."""
    return (0, int(rid)) if rid.isdigit() else (1, rid)


def normalise_route_key(key: str, file: object = None) -> str:
    """Accept ``"2204"`` or ``"RouteScenario_2204_rep0"`` and return the XML id ``"2204"``."""
    key = key.strip()
    if key.isdigit():
        return key
    return split_route_id(key, file)[0]


def read_junction_thresholds(path: str | os.PathLike) -> dict[str, float]:
    """Read ``{route id: junction_completion}`` (fractions of the route, finite, >= 0).

    Keys are XML route ids (``"2204"``) or leaderboard ids (``"RouteScenario_2204_rep0"``).
    """
    data = read_json(path)
    if not isinstance(data, dict) or not data:
        raise input_error("expected a non-empty JSON object {route id: junction_completion}", path)
    out: dict[str, float] = {}
    for key, value in data.items():
        rid = normalise_route_key(key, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise input_error(f"threshold {value!r} is not a finite number >= 0", path, f"route {key}")
        if rid in out:
            raise input_error("route given twice", path, f"route {key}")
        out[rid] = float(value)
    return out
