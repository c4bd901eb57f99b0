"""The open-loop rows other papers publish under the newer protocols (published/openloop_protocols.csv).

Every row carries its source (repository + commit + README section, or paper + arXiv version + table),
its convention and the preset that computes it; the numbers are the sources' as printed (RAW below was
re-read in each source at the cited commit / version, not copied from the data file).
"""

from __future__ import annotations

import csv
import io
import re

import pytest
from click.testing import CliRunner

from vdrive_eval.cli import main
from vdrive_eval.errors import InputError
from vdrive_eval.catalogue import reduction_text
from vdrive_eval.openloop.protocol import MapMetric, load_protocol
from vdrive_eval.report import published
from vdrive_eval.report.published import DETAILS, INTERSECTION_TEXT, TABLES, bibtex, cite_keys, published_rows

TABLE = "openloop-protocols"
KEYS = [f"{fam}_{h}_{unit}" for fam, unit in (("l2", "m"), ("collision", "pct"), ("intersection", "pct"))
        for h in ("1s", "2s", "3s", "avg")]

# method -> L2 1/2/3/avg, collision 1/2/3/avg[, intersection 1/2/3/avg], as printed by the source
RAW = {
    # SparseDrive README (swc-17/SparseDrive 52c4c05), "Results in paper" and "Detailed results for planning"
    "SparseDrive-S (paper)": "0.29 0.58 0.96 0.61 0.01 0.05 0.18 0.08",
    "SparseDrive-B (paper)": "0.29 0.55 0.91 0.58 0.01 0.02 0.13 0.06",
    "SparseDrive-S (released code)": "0.30 0.58 0.95 0.61 0.01 0.05 0.23 0.10",
    "UniAD (SparseDrive's evaluation)": "0.45 0.70 1.04 0.73 0.66 0.66 0.72 0.68",
    "UniAD-wo-post-optim (SparseDrive's evaluation)": "0.32 0.58 0.94 0.61 0.17 0.27 0.42 0.29",
    "VAD (SparseDrive's evaluation)": "0.41 0.70 1.05 0.72 0.03 0.21 0.49 0.24",
    "UniAD (SparseDrive paper's evaluation)": "0.45 0.70 1.04 0.73 0.62 0.58 0.63 0.61",
    "VAD (SparseDrive paper's evaluation)": "0.41 0.70 1.05 0.72 0.03 0.19 0.43 0.21",
    # DiffusionDrive README (hustvl/DiffusionDrive a3ce7af; nusc branch ae54fd8 the same)
    "DiffusionDrive": "0.27 0.54 0.90 0.57 0.03 0.05 0.16 0.08",
    # MomAD README (adept-thu/MomAD 7d22476), "Results in paper"
    "MomAD": "0.31 0.57 0.91 0.60 0.01 0.05 0.22 0.09",
    # VAD README (hustvl/VAD 1688c4b), "Results" (per horizon) and "Models" (avg.)
    "VAD-Tiny (VAD's evaluation)": "0.46 0.76 1.12 0.78 0.21 0.35 0.58 0.38",
    "VAD-Base (VAD's evaluation)": "0.41 0.70 1.05 0.72 0.07 0.17 0.41 0.22",
    # LAW README (BraveGroup/LAW b2f6a78), "Results"
    "LAW (perception-free)": "0.28 0.58 0.99 0.62 0.10 0.15 0.38 0.21",
    # OmniDrive arXiv 2405.01533v1 Table 5 (BEV-Planner's rows, then OmniDrive's)
    "ST-P3 (BEV-Planner's evaluation)": "1.59 2.64 3.73 2.65 0.69 3.62 8.39 4.23 2.53 8.17 14.4 8.37",
    "UniAD (BEV-Planner's evaluation, no ego status)": "0.59 1.01 1.48 1.03 0.16 0.51 1.64 0.77 0.35 1.46 3.99 1.93",
    "UniAD (BEV-Planner's evaluation, ego status in BEV and planner)":
        "0.20 0.42 0.75 0.46 0.02 0.25 0.84 0.37 0.20 1.33 3.24 1.59",
    "VAD-Base (BEV-Planner's evaluation, no ego status)": "0.69 1.22 1.83 1.25 0.06 0.68 2.52 1.09 1.02 3.44 7.00 3.82",
    "VAD-Base (BEV-Planner's evaluation, ego status in BEV and planner)":
        "0.17 0.34 0.60 0.37 0.04 0.27 0.67 0.33 0.21 2.13 5.06 2.47",
    "Ego-MLP (BEV-Planner's evaluation, ego status in the planner)": "0.15 0.32 0.59 0.35 0.00 0.27 0.85 0.37 0.27 2.52 6.60 2.93",
    "BEV-Planner (no ego status)": "0.30 0.52 0.83 0.55 0.10 0.37 1.30 0.59 0.78 3.79 8.22 4.26",
    "BEV-Planner++ (ego status in BEV and planner)": "0.16 0.32 0.57 0.35 0.00 0.29 0.73 0.34 0.35 2.62 6.51 3.16",
    "OmniDrive (no ego status, no high-level command)": "1.15 1.96 2.84 1.98 0.80 3.12 7.46 3.79 1.66 3.86 8.26 4.59",
    "OmniDrive (no ego status)": "0.40 0.80 1.32 0.84 0.04 0.46 2.32 0.94 0.93 3.65 8.28 4.29",
    "OmniDrive++ (ego status in BEV and planner)": "0.14 0.29 0.55 0.33 0.00 0.13 0.78 0.30 0.56 2.48 5.96 3.00",
}
# conventions without a preset (each row says why in its note)
NO_PRESET = {"sparsedrive-paper"}
MAP_METRIC = {"road-boundary": MapMetric.BEV_PLANNER_BOUNDARY, "off-drivable-area": MapMetric.OMNIDRIVE_DRIVABLE}
HORIZON_RULE = {"mean-to-horizon": reduction_text("mean_up_to"),
                "l2-mean-to-horizon,rates-any-step": reduction_text("any_up_to")}


def _rows():
    return {r.method: r for r in published_rows(TABLE)}


def _expected(method):
    vals = [float(v) for v in RAW[method].split()]
    return dict(zip(KEYS, vals + [None] * (len(KEYS) - len(vals))))


def test_every_row_is_loaded_with_a_citation_and_its_place_in_the_source():
    rows = published_rows(TABLE)
    assert [r.method for r in rows] == list(RAW)  # all loaded, none dropped, in the file's order
    assert TABLES[TABLE][1] == tuple(KEYS)
    for r in rows:
        assert r.cite_key in cite_keys() and bibtex(r.cite_key).startswith("@"), r.method
        # a repository at a commit, or a paper at an arXiv version, and the place in it
        commit = re.search(r"\b[0-9a-f]{7,40}\b", r.source_table)
        arxiv = re.search(r"arXiv \d{4}\.\d{4,5}v\d+ Table \d+", r.source_table)
        assert commit or arxiv, r.method
        assert arxiv or re.search(r'README \([\w.-]+/[\w.-]+ [0-9a-f]{7}', r.source_table), r.method
        assert r.convention_note and set(r.details) == set(DETAILS), r.method
    assert {"li2024ego", "wang2024omnidrive", "liao2024diffusiondrive", "song2025momad"} <= {r.cite_key for r in rows}


def test_numbers_are_the_sources_as_printed():
    for method, r in _rows().items():
        assert r.values == _expected(method), method


def test_each_convention_names_an_existing_preset_that_computes_it():
    for r in published_rows(TABLE):
        if r.protocol is None:
            assert r.convention in NO_PRESET and "no preset" in r.convention_note, r.method
            assert r.details["horizon_rule"] == "unknown" and r.details["avg_rule"] == "unknown", r.method
            continue
        p = load_protocol(r.protocol)
        assert p.name == r.protocol == r.convention, r.method
        assert HORIZON_RULE[r.details["horizon_rule"]] == p.reduction_text, r.method
        has_int = r.values["intersection_avg_pct"] is not None
        definition = r.details["intersection_definition"]
        assert bool(definition) == has_int, r.method
        if has_int:  # the preset computes this row's map rate, by the same definition
            assert p.map_metric == MAP_METRIC[definition] and definition in INTERSECTION_TEXT, r.method


def test_the_issue_rows_are_there_with_their_ego_status():
    rows = _rows()
    without, with_ego = rows["BEV-Planner (no ego status)"], rows["BEV-Planner++ (ego status in BEV and planner)"]
    assert (without.details["ego_status"], with_ego.details["ego_status"]) == ("none", "bev+planner")
    assert without.convention == with_ego.convention == "bev-planner"
    assert rows["OmniDrive (no ego status)"].convention == "omnidrive"
    assert rows["DiffusionDrive"].protocol == "sparsedrive" and rows["SparseDrive-S (released code)"].protocol == "sparsedrive"
    # the same method with and without ego status under one convention: both rows kept apart
    assert rows["UniAD (BEV-Planner's evaluation, no ego status)"].details["ego_status"] == "none"
    assert rows["UniAD (BEV-Planner's evaluation, ego status in BEV and planner)"].details["ego_status"] == "bev+planner"


# rows whose printed Avg is not the mean of their printed 1/2/3 s values to the rounding of four printed
# numbers (each within 0.005 of its true value): kept as printed, flagged here and in the row's source_note
AVG_NOT_MEAN = {("Ego-MLP (BEV-Planner's evaluation, ego status in the planner)", "intersection")}
# rows whose convention does not state Avg = mean (avg_rule unknown) and whose Avg is off the mean by more
# than one rounding step (0.005): consistent with a mean of unrounded values, but not checkable
AVG_UNSTATED_OFF = {("SparseDrive-B (paper)", "collision"), ("VAD (SparseDrive paper's evaluation)", "collision")}


def test_avg_is_the_mean_of_the_three_horizons_where_the_convention_says_so():
    off, unstated = set(), set()
    for r in published_rows(TABLE):
        for fam, unit in (("l2", "m"), ("collision", "pct"), ("intersection", "pct")):
            avg = r.values[f"{fam}_avg_{unit}"]
            if avg is None:
                continue
            gap = abs(sum(r.values[f"{fam}_{h}s_{unit}"] for h in (1, 2, 3)) / 3 - avg)
            if r.details["avg_rule"] == "mean-of-horizons" and gap > 0.01 + 1e-9:
                off.add((r.method, fam))
            if r.details["avg_rule"] == "unknown" and gap > 0.005 + 1e-9:
                unstated.add((r.method, fam))
    assert off == AVG_NOT_MEAN and unstated == AVG_UNSTATED_OFF
    for method, _ in AVG_NOT_MEAN:
        assert "not the mean" in _rows()[method].details["source_note"]


def _rendered(args):
    run = CliRunner().invoke(main, ["table", "openloop", *args])
    assert run.exit_code == 0, run.output
    return run.output


def test_numbers_round_trip_into_the_rendered_table():
    cells = {}
    for rec in csv.DictReader(io.StringIO(_rendered(["--protocol-rows", "--format", "csv"]))):
        cells.setdefault(rec["method"], {})[rec["metric"]] = rec
    for method, r in _rows().items():
        got = cells[method]
        for key in KEYS:
            want = _expected(method)[key]
            if want is None:
                assert key not in got or got[key]["value"] == "", (method, key)
            else:
                assert float(got[key]["value"]) == want, (method, key)
                assert got[key]["convention"] == r.convention and got[key]["cite_key"] == r.cite_key


def test_int_columns_appear_with_the_rows_that_have_them():
    base = _rendered(["--format", "markdown"])
    more = _rendered(["--protocol-rows", "--format", "markdown"])
    assert "Int." not in base
    header = next(ln for ln in more.splitlines() if ln.startswith("| Method"))
    assert [c.strip() for c in header.split("|")][-5:-1] == ["Int. 1s (%) ↓", "Int. 2s (%) ↓", "Int. 3s (%) ↓",
                                                              "Int. Avg. (%) ↓"]
    row = next(ln for ln in more.splitlines() if ln.startswith("| BEV-Planner++ "))
    assert [c.strip() for c in row.split("|")][-5:-1] == ["0.35", "2.62", "6.51", "3.16"]
    sd = next(ln for ln in more.splitlines() if ln.startswith("| DiffusionDrive "))
    assert [c.strip() for c in sd.split("|")][-5:-1] == ["-"] * 4  # the source reports no map rate
    # the note says what each convention's Int. counts
    assert "bev-planner rows: " + INTERSECTION_TEXT["road-boundary"] in more
    assert "omnidrive rows: " + INTERSECTION_TEXT["off-drivable-area"] in more


def test_published_json_and_text_carry_the_details_and_sources():
    import json  # noqa: PLC0415

    run = CliRunner().invoke(main, ["published", "--table", TABLE, "--format", "json"])
    assert run.exit_code == 0, run.output
    row = {r["method"]: r for r in json.loads(run.output)["rows"]}["OmniDrive++ (ego status in BEV and planner)"]
    assert row["ego_status"] == "bev+planner" and row["intersection_definition"] == "off-drivable-area"
    assert row["values"]["intersection_avg_pct"] == 3.0 and "2405.01533v1 Table 5" in row["source_table"]
    text = CliRunner().invoke(main, ["published", "--table", TABLE]).output
    assert f"{TABLE}: rows from " in text
    assert any(ln.startswith("  MomAD: sparsedrive: ") and "(source: MomAD README (adept-thu/MomAD 7d22476)" in ln
               for ln in text.splitlines())


@pytest.mark.parametrize("column,value", [("ego_status", "maybe"), ("avg_rule", "median"),
                                          ("intersection_definition", "curb")])
def test_a_detail_outside_its_vocabulary_is_refused_naming_row_and_column(monkeypatch, column, value):
    text = published._data_text("openloop_protocols.csv")
    rows = list(csv.DictReader(io.StringIO(text)))
    rows[2][column] = value
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    monkeypatch.setattr(published, "_data_text", lambda name: buf.getvalue())
    published._load.cache_clear()
    try:
        with pytest.raises(InputError, match=rf"openloop_protocols.csv: row 3: {column}"):
            published_rows(TABLE)
    finally:
        published._load.cache_clear()


def test_protocol_rows_are_ranked_within_their_convention():
    """A road-boundary rate is not an off-drivable-area rate, nor one collision convention another's:
    the best of each column is marked per convention, and the note lists the groups."""
    from vdrive_eval.report.tables import openloop_table  # noqa: PLC0415

    t = openloop_table([], published=True, protocol_rows=True)
    col = {c.key: c for c in t.columns}
    by = {r.label: r for r in t.rows}
    int1 = col["intersection_1s_pct"]
    # best Int. 1s among the bev-planner rows (UniAD with ego status, 0.20) and among the omnidrive rows
    # (OmniDrive++, 0.56: worse than 0.20, still the best of its convention)
    assert t.is_best(by["UniAD (BEV-Planner's evaluation, ego status in BEV and planner)"], int1)
    assert t.is_best(by["OmniDrive++ (ego status in BEV and planner)"], int1)
    assert not t.is_best(by["OmniDrive (no ego status)"], int1)
    # L2 1s: DiffusionDrive (0.27) is the best sparsedrive row although VDRive's paper row (0.12) is lower
    l2 = col["l2_1s_m"]
    assert t.is_best(by["DiffusionDrive"], l2) and t.is_best(by["VDRive"], l2)
    assert not t.is_best(by["MomAD"], l2)
    assert "omnidrive: OmniDrive (no ego status, no high-level command), OmniDrive (no ego status), " \
           "OmniDrive++ (ego status in BEV and planner)" in t.notes[-1]
