"""Route XML and junction-threshold files."""

from __future__ import annotations

import pytest

from vdrive_eval.closedloop.routes import read_junction_thresholds, read_route_file
from vdrive_eval.errors import InputError

from .factories import write_routes


def test_read_route_file(tmp_path):
    p = write_routes(tmp_path / "r.xml", [(1711, "ParkingCutIn"), (2204, "BlockedIntersection", "Town13")])
    routes = read_route_file(p)
    assert list(routes) == ["1711", "2204"]
    assert routes["2204"].scenario_type == "BlockedIntersection" and routes["2204"].town == "Town13"


@pytest.mark.parametrize(
    "text, expected",
    [
        ("<routes><route id='1'>", "malformed XML"),
        ("<scenarios/>", "expected <routes>"),
        ("<routes></routes>", "contains no <route>"),
        ("<routes><route town='T'/></routes>", "route element 0: has no 'id'"),
        ("<routes><route id='5'><scenarios/></route></routes>", "route 5: has no <scenarios>"),
        ("<routes><route id='5'><scenarios><scenario type='A'/></scenarios></route>"
         "<route id='5'><scenarios><scenario type='A'/></scenarios></route></routes>", "route 5: duplicated"),
    ],
)
def test_bad_route_files(tmp_path, text, expected):
    p = tmp_path / "bad.xml"
    p.write_text(text)
    with pytest.raises(InputError, match=expected) as exc:
        read_route_file(p)
    assert str(p) in str(exc.value)


def test_thresholds_accept_both_id_forms(tmp_path):
    p = tmp_path / "t.json"
    p.write_text('{"2204": 0.25, "RouteScenario_2215_rep0": 1}')
    assert read_junction_thresholds(p) == {"2204": 0.25, "2215": 1.0}


@pytest.mark.parametrize(
    "text, expected",
    [
        ('{"2204": -0.1}', "route 2204: threshold -0.1"),
        ('{"2204": "0.5"}', "route 2204: threshold '0.5'"),
        ('{"x2204": 0.5}', "does not look like"),
        ('[0.5]', "expected a non-empty JSON object"),
        ('{"2204": 0.5, "RouteScenario_2204_rep0": 0.5}', "given twice"),
    ],
)
def test_bad_thresholds(tmp_path, text, expected):
    p = tmp_path / "t.json"
    p.write_text(text)
    with pytest.raises(InputError, match=expected):
        read_junction_thresholds(p)
