"""Render slice counts (``vdrive-eval slices``) and an open-loop result's ``by_slice`` block as tables.

An unavailable slice prints its reason, an empty one ``empty``: neither ever shows as a number.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

from vdrive_eval import catalogue
from vdrive_eval import table as tm

FORMATS = ("table", "json", "markdown")


def counts_table(c: Mapping[str, Any]) -> tm.Table:
    """One row per slice: samples, scenes, definition (or why it is unavailable)."""
    cols = [tm.Column("n_samples", "samples", digits=0), tm.Column("n_scenes", "scenes", digits=0),
            tm.Column("what", "definition", align="left")]
    rows = []
    for name, r in c["by_slice"].items():
        if not r["available"]:
            rows.append(tm.Row(name, {"n_samples": None, "n_scenes": None, "what": f"unavailable: {r['reason']}"}))
        else:
            rows.append(tm.Row(name, {"n_samples": r["n_samples"], "n_scenes": r["n_scenes"], "what": r["definition"]}))
    return tm.Table("slices", f"slices {c['slices']}", "", cols, rows, first_header="slice")


def render_counts(c: Mapping[str, Any], fmt: str) -> str:
    if fmt == "json":
        return json.dumps(c, indent=1, allow_nan=False) + "\n"
    head = (f"slices {c['slices']} (sha256 {c['slices_sha256'][:12]}) on {c['ground_truth']}: "
            f"{c['n_samples']} samples, {c['n_scenes']} scenes")
    if fmt == "markdown":
        return head + "\n\n" + tm.markdown(counts_table(c), caption=False, notes=False).rstrip("\n") + "\n"
    if fmt == "table":
        return tm.terminal_text([head, counts_table(c)])
    raise ValueError(f"unknown format {fmt!r}; expected one of {FORMATS}")


def _ci_text(ci: Any, digits: int) -> str:
    if not ci or ci[0] is None or ci[1] is None:
        return ""
    return f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"



def _shown_metrics(rows: Mapping[str, Any]) -> list[Any]:
    """The metrics a slice table shows: every key some slice row has, in first-seen order, keeping the
    Avg columns and the per-sample scores (no horizon) when there are any."""
    keys = list(dict.fromkeys(k for r in rows.values() for k in (r.get("metrics") or {})))
    specs = [catalogue.metric(k) for k in keys]
    return [m for m in specs if m.horizon in (catalogue.AVG, None)] or specs

def _placeholder_row(rows: list, why: list, name: str, r: Mapping[str, Any], show: list, empty_counts: tuple) -> bool:
    """Append the row of a slice the ground truth cannot score ("unavailable", with the reason to
    ``why``) or that holds no sample ("empty", n and scenes ``empty_counts``); False for any other."""
    if "unavailable" in r:
        rows.append(tm.Row(name, {"n": None, "scenes": None, **{m.key: "unavailable" for m in show}}))
        why.append(f"{name} unavailable: {r['unavailable']}")
        return True
    if r.get("empty"):
        n, scenes = empty_counts
        rows.append(tm.Row(name, {"n": n, "scenes": scenes, **{m.key: "empty" for m in show}}))
        return True
    return False


def by_slice_table(block: Mapping[str, Any]) -> tm.Table:
    """One row per slice: n evaluated, scenes, then each metric Avg (a per-sample score: every
    sub-score) with its scene-bootstrap interval."""
    rows_in = block["rows"]
    show = _shown_metrics(rows_in)
    cols = [tm.Column("n", "n", digits=0), tm.Column("scenes", "scenes", digits=0)]
    cols += [tm.Column(m.key, m.unit_label, digits=3, missing="n/a") for m in show]
    rows, why = [], []
    for name, r in rows_in.items():
        if _placeholder_row(rows, why, name, r, show, (r.get("n_evaluated"), r.get("n_scenes"))):
            continue
        ci = r.get("ci") or {}
        rows.append(tm.Row(name, {"n": r["n_evaluated"], "scenes": r["n_scenes"],
                                  **{m.key: r["metrics"].get(m.key) for m in show}},
                           suffix={m.key: _ci_text(ci.get(m.key), 3) for m in show}))
    note = (f"{block['slices']}; {round(100 * block['confidence'])} % scene-bootstrap interval "
            f"({block['n_bootstrap']} resamples, seed {block['seed']}; none for a slice of one scene)")
    return tm.Table("by_slice", "by slice", "", cols, rows, notes=[note, *why], first_header="slice")


def compare_slices_table(block: Mapping[str, Any]) -> tm.Table:
    """One row per slice of a comparison's ``by_slice`` block: n, scenes, then per Avg metric (a per-sample
    score: every sub-score) B - A with its interval and the Holm-adjusted p (``*``: significant)."""
    rows_in = block["rows"]
    show = _shown_metrics(rows_in)
    cols = [tm.Column("n", "n", digits=0), tm.Column("scenes", "scenes", digits=0)]
    cols += [tm.Column(m.key, f"{m.unit_label} B - A", align="left") for m in show]
    rows, why = [], []
    for name, r in rows_in.items():
        if _placeholder_row(rows, why, name, r, show, (0, 0)):
            continue
        cells: dict[str, Any] = {"n": r["n_common"], "scenes": r["n_scenes"]}
        for m in show:
            v = r["metrics"].get(m.key) or {}
            d = v.get("diff_b_minus_a")
            if d is None:
                cells[m.key] = "n/a"
                continue
            ci = _ci_text([v.get("ci_low"), v.get("ci_high")], 3)
            p = tm.format_p(v.get("p_holm"), prefix=False)
            cells[m.key] = f"{d:+.3f}{ci} p_holm {p}{' *' if v.get('significant') else ''}"
        rows.append(tm.Row(name, cells))
    note = (f"{block['slices']}; p_holm: sign-flip p-value, Holm-corrected across the {block['n_tested']} "
            f"tested slices per metric; * = p_holm < 0.05 and the interval excludes 0")
    return tm.Table("by_slice", "by slice", "", cols, rows, notes=[note, *why], first_header="slice")
