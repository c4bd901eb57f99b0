"""The paper's tables (1: nuScenes open loop, 2: Bench2Drive, 3: multi-ability) with the user's rows.

A :class:`Table` holds columns (each with the direction that is better), the published rows from
:mod:`vdrive_eval.report.published` and the user's rows, and footnotes. :func:`render` writes it as
LaTeX (a booktabs document that compiles as-is, or the bare ``table`` environment), Markdown, CSV or
HTML. In every format the best printed value of each column is bold (ties all bold, as the paper
does), and the footnote names the protocol of the user's rows and marks each published row whose
convention differs from it (``†``) or is unknown (``‡``).
"""

from __future__ import annotations

import csv
import html
import io
import re
from dataclasses import dataclass, field
from typing import Any

from vdrive_eval.errors import input_error
from vdrive_eval.report.metrics_file import headline, require_same_protocol
from vdrive_eval.report.published import UNKNOWN, PublishedRow, bibtex, published_rows

FORMATS = ("latex", "latex-fragment", "markdown", "csv", "html")
DIFFERS, UNKNOWN_MARK = "dagger", "ddagger"
_SYMBOL = {DIFFERS: "†", UNKNOWN_MARK: "‡"}


@dataclass(frozen=True)
class Column:
    key: str
    header: str
    group: str
    better: str  # "lower" or "higher"
    digits: int = 2
    short: str | None = None  # header where there is no group row (Markdown, CSV)

    @property
    def flat_header(self) -> str:
        return f"{self.short or self.header} {ARROW[self.better]}"


@dataclass
class Row:
    label: str
    values: dict[str, float | None]
    cite_key: str | None = None
    mark: str | None = None  # DIFFERS, UNKNOWN_MARK or None
    user: bool = False
    star: bool = False  # the paper's '*' (expert feature distillation)
    convention: str = ""


@dataclass
class Table:
    name: str
    caption: str
    label: str
    columns: list[Column]
    rows: list[Row]
    notes: list[str] = field(default_factory=list)

    def best(self, col: Column) -> float | None:
        """The best printed (rounded) value of ``col`` over all rows (None if the column is empty)."""
        vals = [round(r.values[col.key], col.digits) for r in self.rows if r.values.get(col.key) is not None]
        if not vals:
            return None
        return min(vals) if col.better == "lower" else max(vals)

    def is_best(self, row: Row, col: Column) -> bool:
        v = row.values.get(col.key)
        return v is not None and round(v, col.digits) == self.best(col)


ARROW = {"lower": "↓", "higher": "↑"}
OPENLOOP_COLUMNS = [Column(f"l2_{h}_m", lab, "L2 (m)", "lower", short=f"L2 {lab} (m)") for h, lab in
                    (("1s", "1s"), ("2s", "2s"), ("3s", "3s"), ("avg", "Avg."))] + \
                   [Column(f"collision_{h}_pct", lab, "Collision Rate (%)", "lower", short=f"Col. {lab} (%)")
                    for h, lab in (("1s", "1s"), ("2s", "2s"), ("3s", "3s"), ("avg", "Avg."))]
CLOSEDLOOP_COLUMNS = [Column("avg_l2_m", "Avg. L2", "Open-loop Metric", "lower"),
                      Column("driving_score", "Driving Score", "Closed-loop Metric", "higher"),
                      Column("success_rate_pct", "Success Rate (%)", "Closed-loop Metric", "higher"),
                      Column("efficiency", "Efficiency", "Closed-loop Metric", "higher"),
                      Column("comfortness", "Comfortness", "Closed-loop Metric", "higher")]
ABILITY_COLUMNS = [Column(k, lab, "Multi-ability (%)", "higher") for k, lab in
                   (("merging_pct", "Merging"), ("overtaking_pct", "Overtaking"),
                    ("emergency_brake_pct", "Emergency Brake"), ("give_way_pct", "Give Way"),
                    ("traffic_sign_pct", "Traffic Sign"), ("mean_pct", "Mean"))]


def _check_labels(methods: list[tuple[str, dict[str, Any]]]) -> None:
    seen: set[str] = set()
    for label, _ in methods:
        if not label.strip():
            raise input_error("a method label is empty (use --method LABEL=FILE)")
        if label in seen:
            raise input_error(f"two methods are labelled {label!r}; give each method its own label")
        seen.add(label)


def _mark(row: PublishedRow, user_protocol_name: str | None, closedloop_ok: bool = False) -> str | None:
    if row.convention == UNKNOWN:
        return UNKNOWN_MARK
    if user_protocol_name is None:
        return None
    if row.protocol is not None and row.protocol == user_protocol_name:
        return None
    if closedloop_ok and row.convention == "bench2drive-v0.0.3":
        return None
    return DIFFERS


def _published(table: str, user_protocol: str | None, closedloop_ok: bool = False) -> list[Row]:
    return [Row(label=r.method, values=dict(r.values), cite_key=r.cite_key,
                mark=_mark(r, user_protocol, closedloop_ok), star=r.flags.get("expert_distillation", False),
                convention=r.convention) for r in published_rows(table)]


def _notes(user_desc: str | None, rows: list[Row]) -> list[str]:
    notes = []
    if user_desc is not None:
        notes.append(f"Our rows: {user_desc}.")
    differ = [r.label for r in rows if r.mark == DIFFERS]
    unknown = [r.label for r in rows if r.mark == UNKNOWN_MARK]
    if differ:
        notes.append(f"{_SYMBOL[DIFFERS]} Published under a different metric convention from our rows: "
                     + ", ".join(differ) + ".")
    if unknown:
        notes.append(f"{_SYMBOL[UNKNOWN_MARK]} Metric convention not documented (unknown): " + ", ".join(unknown) + ".")
    if any(r.star for r in rows):
        notes.append("* Expert feature distillation.")
    notes.append("Bold: best value of each column (lower is better for ↓, higher for ↑).")
    return notes


def openloop_table(methods: list[tuple[str, dict[str, Any]]], published: bool = True) -> Table:
    """Table 1: published rows, then one row per ``(label, openloop summary)``."""
    _check_labels(methods)
    user_rows, desc, proto_name = [], None, None
    if methods:
        label = require_same_protocol(methods)
        s0 = methods[0][1]
        proto_name = s0["protocol"]
        reduction = {"mean_up_to": "mean of per-step values up to each horizon",
                     "at_step": "value at each horizon"}.get(s0.get("reduction"), s0.get("reduction"))
        desc = f"vdrive-eval protocol {label} ({reduction}); Avg. is the mean of the 1s, 2s and 3s columns"
        user_rows = [Row(label=lab, values={k: v for k, v in headline(s).items()}, user=True, convention=label)
                     for lab, s in methods]
    rows = (_published("openloop", proto_name) if published else []) + user_rows
    return Table(name="openloop", caption="Open-loop planning on the nuScenes validation set.",
                 label="tab:L2", columns=OPENLOOP_COLUMNS, rows=rows, notes=_notes(desc, rows))


def closedloop_tables(methods: list[tuple[str, dict[str, Any]]], published: bool = True,
                      avg_l2: dict[str, float] | None = None) -> list[Table]:
    """Tables 2 and 3 from ``(label, closedloop summary)`` pairs; ``avg_l2``: optional open-loop Avg. L2 per label."""
    _check_labels(methods)
    avg_l2 = avg_l2 or {}
    desc, n220, v003 = None, False, False
    if methods:
        label = require_same_protocol(methods)
        s0 = methods[0][1]
        n220, v003 = s0.get("n_routes") == 220, s0.get("ability_mode") == "v003"
        desc = f"vdrive-eval closedloop, {label}"
    t2_user, t3_user = [], []
    for lab, s in methods:
        h = headline(s)
        t2_user.append(Row(lab, {"avg_l2_m": avg_l2.get(lab), **{c.key: h[c.key] for c in CLOSEDLOOP_COLUMNS[1:]}},
                           user=True))
        t3_user.append(Row(lab, {c.key: h[c.key] for c in ABILITY_COLUMNS}, user=True))
    t2_pub = _published("closedloop", "bench2drive" if methods else None, closedloop_ok=n220) if published else []
    t3_pub = _published("multiability", "bench2drive" if methods else None, closedloop_ok=n220 and v003) \
        if published else []
    t2 = Table("closedloop", "Closed-loop evaluation on Bench2Drive. Avg. L2 is averaged over the predictions "
               "in 2 seconds under 2 Hz.", "tab:b2d", CLOSEDLOOP_COLUMNS, t2_pub + t2_user,
               _notes(desc, t2_pub + t2_user))
    t3 = Table("multiability", "Multi-ability results on Bench2Drive.", "tab:ability", ABILITY_COLUMNS,
               t3_pub + t3_user, _notes(desc, t3_pub + t3_user))
    return [t2, t3]


# ----------------------------------------------------------------------------------------------- rendering

_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
_LATEX_SYMBOLS = {"†": r"$^\dagger$", "‡": r"$^\ddagger$", "↓": r"$\downarrow$", "↑": r"$\uparrow$"}


def latex_escape(text: str) -> str:
    out = "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)
    for sym, rep in _LATEX_SYMBOLS.items():
        out = out.replace(sym, rep)
    return out


def _cell(v: float | None, col: Column) -> str:
    return "-" if v is None else f"{v:.{col.digits}f}"


def _groups(columns: list[Column]) -> list[tuple[str, int]]:
    groups: list[tuple[str, int]] = []
    for c in columns:
        if groups and groups[-1][0] == c.group:
            groups[-1] = (c.group, groups[-1][1] + 1)
        else:
            groups.append((c.group, 1))
    return groups


def _group_header(t: Table, group: str) -> str:
    betters = {c.better for c in t.columns if c.group == group}
    return group + (f" {ARROW[betters.pop()]}" if len(betters) == 1 else "")


def _col_header(t: Table, c: Column) -> str:
    betters = {x.better for x in t.columns if x.group == c.group}
    return c.header if len(betters) == 1 else f"{c.header} {ARROW[c.better]}"


def _row_label(r: Row) -> str:
    return r.label + ("*" if r.star else "") + (_SYMBOL[r.mark] if r.mark else "")


def latex_fragment(t: Table) -> str:
    """The ``table`` environment (needs ``\\usepackage{booktabs}``)."""
    n = len(t.columns)
    lines = [r"\begin{table}[t]", r"\centering", r"\small", f"\\caption{{{latex_escape(t.caption)}}}",
             f"\\label{{{t.label}}}", r"\begin{tabular}{l" + "c" * n + "}", r"\toprule"]
    groups = _groups(t.columns)
    head, rules, start = ["Method"], [], 2
    for g, span in groups:
        head.append(f"\\multicolumn{{{span}}}{{c}}{{{latex_escape(_group_header(t, g))}}}")
        rules.append(f"\\cmidrule(lr){{{start}-{start + span - 1}}}")
        start += span
    lines += [" & ".join(head) + r" \\", " ".join(rules)]
    lines.append(" & ".join([""] + [latex_escape(_col_header(t, c)) for c in t.columns]) + r" \\")
    lines.append(r"\midrule")
    prev_user = None
    for r in t.rows:
        if prev_user is False and r.user:
            lines.append(r"\midrule")
        prev_user = r.user
        name = latex_escape(r.label) + ("*" if r.star else "")
        if r.cite_key:
            name += f"~\\cite{{{r.cite_key}}}"
        if r.mark:
            name += f"$^\\{r.mark}$"
        if r.user:
            name = f"\\textbf{{{name}}}"
        cells = [name]
        for c in t.columns:
            s = _cell(r.values.get(c.key), c)
            cells.append(f"\\textbf{{{s}}}" if t.is_best(r, c) else s)
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    if t.notes:
        lines += [r"\par\smallskip", r"\begin{minipage}{0.95\linewidth}\footnotesize"]
        lines += [latex_escape(nt) + r"\par" for nt in t.notes]
        lines.append(r"\end{minipage}")
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


def _bib_fields(entry: str) -> dict[str, str]:
    return {m.group(1).lower(): m.group(2).strip() for m in re.finditer(r"(\w+)\s*=\s*\{(.*?)\}\s*,?\s*$", entry, re.M)}


def _bibitem(key: str) -> str:
    f = _bib_fields(bibtex(key))
    venue = f.get("booktitle") or f.get("journal") or f.get("note") or ""
    parts = [p for p in (f.get("author", ""), f"\\emph{{{f.get('title', key)}}}", venue, f.get("year", "")) if p]
    # the BibTeX fields are already LaTeX; only the bare '&' would break it
    return f"\\bibitem{{{key}}} " + ". ".join(p.replace(" & ", r" \& ") for p in parts) + "."


def latex_document(tables: list[Table]) -> str:
    """A complete LaTeX document (article, booktabs) holding ``tables`` and the cited references."""
    keys = list(dict.fromkeys(r.cite_key for t in tables for r in t.rows if r.cite_key))
    body = "\n".join(latex_fragment(t) for t in tables)
    out = ["% Generated by vdrive-eval; compiles with pdflatex (article + booktabs).",
           r"\documentclass{article}", r"\usepackage{booktabs}",
           r"\usepackage[margin=1.5cm,landscape]{geometry}", r"\begin{document}", body]
    if keys:
        out += [r"\begin{thebibliography}{99}", *[_bibitem(k) for k in keys], r"\end{thebibliography}"]
    out.append(r"\end{document}")
    return "\n".join(out) + "\n"


def markdown(t: Table) -> str:
    head = ["Method"] + [c.flat_header for c in t.columns]
    lines = [f"**{t.caption}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in t.rows:
        name = _row_label(r) + (f" [{r.cite_key}]" if r.cite_key else "")
        if r.user:
            name = f"**{name}**"
        cells = []
        for c in t.columns:
            s = _cell(r.values.get(c.key), c)
            cells.append(f"**{s}**" if t.is_best(r, c) else s)
        lines.append("| " + " | ".join([name] + cells) + " |")
    lines.append("")
    lines += [f"{n}  " for n in t.notes]
    return "\n".join(lines) + "\n"


def html_table(t: Table) -> str:
    e = html.escape
    out = [f"<table class='vdrive'><caption>{e(t.caption)}</caption>", "<thead><tr><th rowspan='2'>Method</th>"]
    out += [f"<th colspan='{span}'>{e(_group_header(t, g))}</th>" for g, span in _groups(t.columns)]
    out.append("</tr><tr>" + "".join(f"<th>{e(_col_header(t, c))}</th>" for c in t.columns) + "</tr></thead><tbody>")
    for r in t.rows:
        name = e(_row_label(r)) + (f" <small>[{e(r.cite_key)}]</small>" if r.cite_key else "")
        cls = " class='user'" if r.user else ""
        cells = []
        for c in t.columns:
            s = e(_cell(r.values.get(c.key), c))
            cells.append(f"<td><b>{s}</b></td>" if t.is_best(r, c) else f"<td>{s}</td>")
        out.append(f"<tr{cls}><td>{name}</td>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    out += [f"<p class='note'>{e(n)}</p>" for n in t.notes]
    return "\n".join(out) + "\n"


HTML_STYLE = ("table.vdrive{border-collapse:collapse;margin:1em 0;font-family:sans-serif;font-size:14px}"
              "table.vdrive th,table.vdrive td{padding:3px 8px;text-align:right;border-bottom:1px solid #ccc}"
              "table.vdrive td:first-child,table.vdrive th:first-child{text-align:left}"
              "table.vdrive tr.user{background:#eef5ff}p.note{font-size:12px;color:#444;margin:2px 0}")


def csv_text(tables: list[Table]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "method", "source", "cite_key", "convention", "mark", "metric", "value", "best"])
    for t in tables:
        for r in t.rows:
            for c in t.columns:
                v = r.values.get(c.key)
                w.writerow([t.name, r.label, "user" if r.user else "published", r.cite_key or "", r.convention,
                            r.mark or "", c.key, "" if v is None else repr(float(v)), int(t.is_best(r, c))])
    return buf.getvalue()


def render(tables: list[Table], fmt: str) -> str:
    """Render ``tables`` in ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "latex":
        return latex_document(tables)
    if fmt == "latex-fragment":
        return "% requires \\usepackage{booktabs}\n" + "\n".join(latex_fragment(t) for t in tables)
    if fmt == "markdown":
        return "\n".join(markdown(t) for t in tables)
    if fmt == "csv":
        return csv_text(tables)
    if fmt == "html":
        body = "\n".join(html_table(t) for t in tables)
        return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>vdrive-eval tables</title>"
                f"<style>{HTML_STYLE}</style></head><body>\n{body}</body></html>\n")
    raise ValueError(f"unknown format {fmt!r}; expected one of {FORMATS}")
