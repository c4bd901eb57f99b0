"""``reports/model/ablation_directions.md``: the paper's ablation directions checked over seeds (issue 31)."""

from __future__ import annotations

import importlib.util
import json
import math

import pytest

from tests.conftest import REPO

SCRIPT = REPO / "reports" / "model" / "ablation_directions.py"


@pytest.fixture(scope="module")
def mod():
    spec = importlib.util.spec_from_file_location("ablation_directions", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows(main, variant, name="VDRive, refinement: lstm"):
    rows = [{"method": "VDRive (small)", "seed": s, "l2_avg_m": v, "collision_avg_pct": 0.0} for s, v in enumerate(main)]
    rows += [{"method": name, "seed": s, "l2_avg_m": v, "collision_avg_pct": 0.0} for s, v in enumerate(variant)]
    return rows


def test_the_paired_interval_by_hand(mod):
    # differences 1, 2, 3: mean 2, sd 1, half width t(2) 4.303 / sqrt(3) = 2.4843
    stat = mod.paired(_rows([1.0, 2.0, 3.0], [2.0, 4.0, 6.0]), "VDRive, refinement: lstm", "l2_avg_m")
    assert stat["diffs"] == [1.0, 2.0, 3.0] and stat["mean"] == 2.0 and stat["sd"] == 1.0
    assert stat["ci"] == pytest.approx([2.0 - 4.303 / math.sqrt(3), 2.0 + 4.303 / math.sqrt(3)], abs=1e-12)
    assert mod.verdict(stat, True) == "not resolved"


@pytest.mark.parametrize(("variant", "worse_expected", "expected"), [
    ([1.30, 1.31, 1.29], True, "holds"),          # worse by 0.3 on every seed, sd 0.01
    ([0.70, 0.71, 0.69], True, "reversed"),       # better by 0.3 on every seed
    ([1.30, 1.31, 1.29], None, "variant worse"),  # no claim in the paper: only which way it lies
    ([1.05, 0.95, 1.00], True, "not resolved"),   # +0.05, -0.05, 0.0
])
def test_verdicts(mod, variant, worse_expected, expected):
    stat = mod.paired(_rows([1.0, 1.0, 1.0], variant), "VDRive, refinement: lstm", "l2_avg_m")
    assert mod.verdict(stat, worse_expected) == expected


def test_one_seed_has_no_interval_and_a_missing_variant_is_not_trained(mod):
    stat = mod.paired(_rows([1.0], [1.5]), "VDRive, refinement: lstm", "l2_avg_m")
    assert stat["ci"] is None and mod.verdict(stat, True) == "one seed: no interval"
    assert mod.paired(_rows([1.0], []), "VDRive, refinement: lstm", "l2_avg_m") is None


def test_the_stored_report_is_what_the_script_writes(mod):
    res = mod.build(json.loads(mod.SOURCE.read_text(encoding="utf-8")))
    assert mod.OUT.read_text(encoding="utf-8") == mod.markdown(res), "rerun python reports/model/ablation_directions.py"
    assert json.loads(mod.OUT.with_suffix(".json").read_text(encoding="utf-8")) == json.loads(json.dumps(res))
    # every ablation the benchmark trained is judged, over every seed it has
    trained = {r["method"] for r in json.loads(mod.SOURCE.read_text())["rows"] if r["method"].startswith("VDRive, ")}
    assert {e["variant"] for e in res["ablations"]} == trained


def test_the_model_readme_quotes_the_stored_directions(mod):
    """Every signed difference and interval bound the ``ablation-directions`` block of reports/model/README.md
    quotes is one of the stored report's, and every verdict it names is the report's for that ablation."""
    import re

    text = (REPO / "reports" / "model" / "README.md").read_text(encoding="utf-8")
    block = text[text.index("<!-- ablation-directions:begin -->"):text.index("<!-- ablation-directions:end -->")]
    stored = mod.OUT.read_text(encoding="utf-8")
    quoted = re.findall(r"[-+]\d+\.\d{3}", block)
    assert quoted, "the block quotes no difference"
    assert all(q in stored for q in quoted), [q for q in quoted if q not in stored]
    res = json.loads(mod.OUT.with_suffix(".json").read_text(encoding="utf-8"))
    lines = {line.split("`")[1]: line for line in block.splitlines() if line.strip().startswith("- `")}
    assert set(lines) == {e["variant"].removeprefix("VDRive, ") for e in res["ablations"]}
    for e in res["ablations"]:
        line = lines[e["variant"].removeprefix("VDRive, ")]
        for key, label in (("l2_avg_m", "L2"), ("collision_avg_pct", "collision")):
            m = re.search(rf"{label} ([a-z ]+?) \(", line)
            assert m and m.group(1) == e[key]["verdict"].replace("one seed: no interval", "one seed"), (line, key)
