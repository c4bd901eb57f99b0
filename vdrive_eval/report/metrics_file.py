"""Saved metric JSON (``openloop --format json`` / ``closedloop --format json``): loading, protocol, headline values.

One place says, for every headline metric, its key, its label and which direction is better, so that
the tables, the comparison and the CI gate agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vdrive_eval.errors import input_error

OPENLOOP_FORMAT = "vdrive-eval/openloop-metrics"
CLOSEDLOOP_FORMAT = "vdrive-eval/closedloop-metrics"


@dataclass(frozen=True)
class Metric:
    """A headline metric: ``path`` into the metric JSON, ``better`` is ``lower`` or ``higher``."""

    key: str
    label: str
    better: str
    path: tuple[str, ...]
    unit: str = ""


def _ol(key: str, label: str, unit: str) -> Metric:
    return Metric(key, label, "lower", ("metrics", key), unit)


OPENLOOP_METRICS: tuple[Metric, ...] = (
    _ol("l2_1s_m", "L2 1s", "m"), _ol("l2_2s_m", "L2 2s", "m"), _ol("l2_3s_m", "L2 3s", "m"),
    _ol("l2_avg_m", "L2 avg", "m"),
    _ol("collision_1s_pct", "Collision 1s", "%"), _ol("collision_2s_pct", "Collision 2s", "%"),
    _ol("collision_3s_pct", "Collision 3s", "%"), _ol("collision_avg_pct", "Collision avg", "%"),
)
CLOSEDLOOP_METRICS: tuple[Metric, ...] = (
    Metric("driving_score", "Driving Score", "higher", ("driving_score",)),
    Metric("success_rate_pct", "Success Rate", "higher", ("success_rate_pct",), "%"),
    Metric("efficiency", "Efficiency", "higher", ("efficiency",)),
    Metric("comfortness", "Comfortness", "higher", ("comfortness",)),
    Metric("merging_pct", "Merging", "higher", ("abilities", "merging_pct"), "%"),
    Metric("overtaking_pct", "Overtaking", "higher", ("abilities", "overtaking_pct"), "%"),
    Metric("emergency_brake_pct", "Emergency Brake", "higher", ("abilities", "emergency_brake_pct"), "%"),
    Metric("give_way_pct", "Give Way", "higher", ("abilities", "give_way_pct"), "%"),
    Metric("traffic_sign_pct", "Traffic Sign", "higher", ("abilities", "traffic_sign_pct"), "%"),
    Metric("mean_pct", "Mean ability", "higher", ("abilities", "mean_pct"), "%"),
)


def metrics_of(kind: str) -> tuple[Metric, ...]:
    return OPENLOOP_METRICS if kind == "openloop" else CLOSEDLOOP_METRICS


def validate_summary(summary: Any, source: str) -> dict[str, Any]:
    """Check that ``summary`` is an open- or closed-loop metric object; return it."""
    if not isinstance(summary, dict):
        raise input_error("expected a JSON object (the output of openloop/closedloop --format json)", source)
    kind = summary.get("kind")
    expected = {"openloop": OPENLOOP_FORMAT, "closedloop": CLOSEDLOOP_FORMAT}
    if kind not in expected:
        raise input_error(f"kind is {kind!r}, expected 'openloop' or 'closedloop' "
                          "(write it with vdrive-eval openloop/closedloop --format json)", source, field="kind")
    if summary.get("format") != expected[kind]:
        raise input_error(f"format is {summary.get('format')!r}, expected {expected[kind]!r}", source, field="format")
    for m in metrics_of(kind):
        node: Any = summary
        for part in m.path[:-1]:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict) or m.path[-1] not in node:
            raise input_error("missing", source, field=".".join(m.path))
        v = node[m.path[-1]]
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise input_error(f"{v!r} is not a number or null", source, field=".".join(m.path))
    if kind == "openloop":
        for k in ("protocol", "protocol_version"):
            if k not in summary:
                raise input_error("missing", source, field=k)
        if summary.get("n_evaluated", 1) == 0:
            raise input_error("no sample was evaluated (n_evaluated is 0)", source, field="n_evaluated")
    return summary


def load_metrics(path: str | Path) -> dict[str, Any]:
    """Read and validate a saved metric JSON file."""
    from vdrive_eval.io.files import read_json  # noqa: PLC0415

    return validate_summary(read_json(path), str(path))


def headline(summary: dict[str, Any]) -> dict[str, float | None]:
    """key -> value of every headline metric of ``summary`` (None where unavailable)."""
    out = {}
    for m in metrics_of(summary["kind"]):
        node: Any = summary
        for part in m.path:
            node = node[part]
        out[m.key] = None if node is None else float(node)
    return out


def protocol_label(summary: dict[str, Any]) -> str:
    """The convention that produced ``summary``: two summaries are comparable iff their labels are equal.

    Open loop: ``name@vN`` of the protocol. Closed loop: benchmark, Driving-Score denominator and
    ability mode (the Traffic Sign convention).
    """
    if summary["kind"] == "openloop":
        return f"{summary['protocol']}@v{summary['protocol_version']}"
    return (f"{summary.get('benchmark', 'Bench2Drive')} closed loop, {summary.get('n_routes')} routes, "
            f"ability mode {summary.get('ability_mode')}")


def require_same_protocol(summaries: list[tuple[str, dict[str, Any]]]) -> str:
    """The common protocol label of ``(label, summary)`` pairs; InputError if kinds or protocols differ."""
    kinds = {s["kind"] for _, s in summaries}
    if len(kinds) > 1:
        raise input_error("cannot mix open-loop and closed-loop metrics: "
                          + ", ".join(f"{lab}: {s['kind']}" for lab, s in summaries))
    labels = {protocol_label(s) for _, s in summaries}
    if len(labels) > 1:
        raise input_error("metrics from different protocols cannot share one table or comparison: "
                          + "; ".join(f"{lab}: {protocol_label(s)}" for lab, s in summaries))
    return labels.pop()
