"""Loading and merging checkpoint files: folders, duplicates, bad files and bad records."""

from __future__ import annotations

import pytest

from vdrive_eval.closedloop.load import load_results
from vdrive_eval.errors import InputError

from .factories import raw_record, write_checkpoint


def test_merges_several_files_and_last_duplicate_wins(tmp_path):
    a = write_checkpoint(tmp_path / "eval_0.json", [raw_record(1, score_route=10.0), raw_record(2)])
    b = write_checkpoint(tmp_path / "eval_1.json", [raw_record(1, score_route=90.0), raw_record(3)])
    out = load_results([a, b])
    assert [r.route_id for r in out.records] == [f"RouteScenario_{i}_rep0" for i in (1, 2, 3)]
    assert out.records[0].score_route == 90.0 and out.records[0].source == str(b)
    assert out.n_duplicates == 1 and out.n_records_read == 4
    assert any("RouteScenario_1_rep0: duplicate record" in w and str(a) in w for w in out.warnings)


def test_folder_is_read_in_name_order_and_skips_merged_json(tmp_path):
    write_checkpoint(tmp_path / "eval_1.json", [raw_record(1, score_route=90.0)])
    write_checkpoint(tmp_path / "eval_0.json", [raw_record(1, score_route=10.0)])
    write_checkpoint(tmp_path / "merged.json", [raw_record(1, score_route=50.0)])
    out = load_results([tmp_path])
    assert out.records[0].score_route == 90.0  # eval_1 read last
    assert len(out.files) == 2 and any("merged.json: skipped" in w for w in out.warnings)


def test_folder_with_only_merged_json_uses_it(tmp_path):
    write_checkpoint(tmp_path / "merged.json", [raw_record(1)], **{"driving score": 99.0})
    assert len(load_results([tmp_path]).records) == 1


def test_same_file_twice_is_read_once(tmp_path):
    a = write_checkpoint(tmp_path / "a.json", [raw_record(1)])
    out = load_results([a, a])
    assert out.n_duplicates == 0 and any("given twice" in w for w in out.warnings)


@pytest.mark.parametrize(
    "text, expected",
    [
        ('{"records": []}', "not a leaderboard checkpoint"),
        ('{"_checkpoint": {"records": 3}}', "'_checkpoint.records' is missing or not a list"),
        ("[1, 2]", "not a leaderboard checkpoint"),
        ("{", "malformed JSON"),
    ],
)
def test_not_a_checkpoint(tmp_path, text, expected):
    p = tmp_path / "x.json"
    p.write_text(text)
    with pytest.raises(InputError, match=expected) as exc:
        load_results([p])
    assert str(p) in str(exc.value)


def test_bad_record_stops_unless_skipped(tmp_path):
    bad = raw_record(2)
    del bad["scores"]
    p = write_checkpoint(tmp_path / "a.json", [raw_record(1), bad, raw_record(3)])
    with pytest.raises(InputError, match=r"a.json: route RouteScenario_2_rep0: missing 'scores'"):
        load_results([p])
    out = load_results([p], skip_bad_records=True)
    assert len(out.records) == 2 and len(out.skipped_records) == 1
    assert out.skipped_records[0]["route_id"] == "RouteScenario_2_rep0"
    assert any("skipped bad record" in w for w in out.warnings)


def test_empty_folder_and_no_inputs(tmp_path):
    with pytest.raises(InputError, match="holds no"):
        load_results([tmp_path])
    with pytest.raises(InputError, match="no results given"):
        load_results([])


def test_progress_callback(tmp_path):
    files = [write_checkpoint(tmp_path / f"e{i}.json", [raw_record(i)]) for i in range(3)]
    calls = []
    load_results(files, progress=lambda done, total, what: calls.append((done, total)))
    assert calls == [(1, 3), (2, 3), (3, 3)]
