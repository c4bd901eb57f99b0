"""Route XML: a DTD or entity declaration is refused (one line naming the file), never expanded."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from tests.closedloop.factories import raw_record, write_checkpoint, write_routes
from vdrive_eval.cli import main
from vdrive_eval.closedloop.routes import read_route_file
from vdrive_eval.errors import InputError

ROUTE = ('<route id="{rid}" town="Town12"><scenarios><scenario name="x_1" type="{stype}"/></scenarios></route>')

ENTITY = ('<?xml version="1.0"?>\n<!DOCTYPE routes [<!ENTITY kind "ParkingCutIn">]>\n<routes>'
          + ROUTE.format(rid=1, stype="&kind;") + ROUTE.format(rid=2, stype="Accident") + "</routes>\n")
# three levels of ten: 1000 copies (the same shape at nine levels is a billion)
LAUGHS = ('<?xml version="1.0"?>\n<!DOCTYPE routes [<!ENTITY a "ha">'
          '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;"><!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">]>\n<routes>'
          + ROUTE.format(rid=1, stype="&c;") + "</routes>\n")
DOCTYPE_ONLY = '<?xml version="1.0"?>\n<!DOCTYPE routes>\n<routes>' + ROUTE.format(rid=1, stype="Accident") + "</routes>"
EXTERNAL = ('<?xml version="1.0"?>\n<!DOCTYPE routes [<!ENTITY ext SYSTEM "file:///etc/hostname">]>\n<routes>'
            + ROUTE.format(rid=1, stype="&ext;") + "</routes>")


@pytest.mark.parametrize("text", [ENTITY, LAUGHS, DOCTYPE_ONLY, EXTERNAL], ids=["entity", "laughs", "doctype", "external"])
@pytest.mark.parametrize("encoding", ["utf-8", "utf-16"])
def test_a_dtd_is_refused_naming_the_file(tmp_path, text, encoding):
    path = tmp_path / "routes.xml"
    data = text.encode(encoding) if encoding == "utf-8" else text.replace('version="1.0"', 'version="1.0" encoding="UTF-16"').encode("utf-16")
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        read_route_file(path)
    msg = str(err.value)
    assert str(path) in msg and "DTD" in msg and "\n" not in msg


def test_the_same_routes_without_a_dtd_still_read(tmp_path):
    path = tmp_path / "routes.xml"
    path.write_text("<routes>" + ROUTE.format(rid=1, stype="ParkingCutIn") + ROUTE.format(rid=2, stype="Accident")
                    + "</routes>")
    routes = read_route_file(path)
    assert [(r.route_id, r.scenario_type) for r in routes.values()] == [("1", "ParkingCutIn"), ("2", "Accident")]


def test_malformed_xml_is_still_named_as_such(tmp_path):
    path = tmp_path / "routes.xml"
    path.write_text("<routes><route id='1'>")
    with pytest.raises(InputError, match="malformed XML"):
        read_route_file(path)


def test_closedloop_command_refuses_a_route_file_with_entities(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    write_checkpoint(results / "ck.json", [raw_record(1), raw_record(2)])
    good = write_routes(tmp_path / "good.xml", [(1, "ParkingCutIn"), (2, "Accident")])
    r = CliRunner().invoke(main, ["closedloop", str(results), "--routes", str(good)])
    assert r.exit_code == 0, r.output
    bad = tmp_path / "routes.xml"
    bad.write_text(ENTITY)
    r = CliRunner().invoke(main, ["closedloop", str(results), "--routes", str(bad)])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    errors = [ln for ln in r.output.splitlines() if ln.startswith("Error: ")]
    assert len(errors) == 1 and str(bad) in errors[0] and "DTD" in errors[0], r.output
