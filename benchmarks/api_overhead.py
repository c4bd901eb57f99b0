"""What streaming through ``OpenLoopMetric`` costs against one ``evaluate`` call on the same data.

On a val-sized synthetic set (the generator of ``benchmarks/openloop_speed.py``: 6,019 samples, 40
agents each, 6 steps) already in memory, in one run, alternating A B A B ... (--repeat times each):

* A: ``vdrive_eval.evaluate(gt, preds, protocol)``, one call on the whole predictions object;
* B: ``OpenLoopMetric(gt, protocol)`` built, fed the same predictions in shuffled batches of
  ``--batch`` samples (numpy float64, or CPU float32 torch tensors with ``--torch``; the batches are
  cut before timing, as a model hands them over), then ``compute()``.

CPU time (``time.process_time``) of each, the median of each, and the median of the ratios B / A of
each B to the A run just before it: the figure a reader should take (wall times on a shared machine
move with its load, and a pair shares the load of its moment). The summaries of A and B
are checked to be equal. Writes a Markdown table to --out (default benchmarks/results/api_overhead.md).

    python benchmarks/api_overhead.py [--samples 6019] [--agents 40] [--repeat 5] [--batch 1 --batch 64]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import vdrive_eval as ve
from vdrive_eval.io.groundtruth import groundtruth_from_dict
from vdrive_eval.io.predictions import predictions_from_dict

HERE = Path(__file__).resolve().parent


def _make_set():
    spec = importlib.util.spec_from_file_location("openloop_speed", HERE / "openloop_speed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.make_set


def _batches(preds, batch: int, order: np.ndarray, as_torch: bool) -> list[tuple[list[str], object]]:
    """The updates a validation loop would make: (tokens, trajectories) per batch, made before timing (a
    model hands over its output; slicing it is not the metric's cost)."""
    tokens = [str(t) for t in preds.tokens]
    traj = preds.trajectory
    if as_torch:
        import torch  # noqa: PLC0415

        traj = torch.tensor(traj, dtype=torch.float32)
    out = []
    for a in range(0, len(order), batch):
        rows = order[a:a + batch]
        out.append(([tokens[i] for i in rows], traj[rows] if not as_torch else traj[torch.from_numpy(rows)]))
    return out


def _stream(gt, protocol, batches: list[tuple[list[str], object]]):
    metric = ve.OpenLoopMetric(gt, protocol)
    for tokens, traj in batches:
        metric.update(tokens, traj)
    return metric.compute()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=6019)
    ap.add_argument("--agents", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--batch", type=int, action="append", help="samples per update (repeatable; default 1 and 64)")
    ap.add_argument("--protocol", action="append", help="protocols (repeatable; default vdrive and uniad)")
    ap.add_argument("--torch", action="store_true", help="also feed CPU float32 torch tensors")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "api_overhead.md")
    args = ap.parse_args(argv)
    batches = args.batch or [1, 64]
    protocols = args.protocol or ["vdrive", "uniad"]

    gt_raw, pred_raw = _make_set()(args.samples, args.agents)
    gt = groundtruth_from_dict(gt_raw, "synthetic benchmark set")
    preds = predictions_from_dict(pred_raw, "synthetic predictions", horizon=gt.horizon)
    order = np.random.default_rng(0).permutation(len(preds))
    kinds = [("numpy float64", False)] + ([("torch float32 (CPU)", True)] if args.torch else [])

    rows = []
    for proto in protocols:
        for batch in batches:
            for kind, as_torch in kinds:
                a_times, b_times = [], []
                updates = _batches(preds, batch, order, as_torch)
                for _ in range(args.repeat):
                    t0 = time.process_time()
                    a = ve.evaluate(gt, preds, proto)
                    a_times.append(time.process_time() - t0)
                    t0 = time.process_time()
                    b = _stream(gt, proto, updates)
                    b_times.append(time.process_time() - t0)
                if not as_torch:  # float32 tensors round the predictions: another evaluation
                    keep = ("metrics", "per_step", "by_command", "n_evaluated", "excluded")
                    assert {k: a.summary[k] for k in keep} == {k: b.summary[k] for k in keep}
                ma, mb = statistics.median(a_times), statistics.median(b_times)
                # each B against the A just before it (the same load on a shared machine), then the median
                ratio = statistics.median(b / a for a, b in zip(a_times, b_times))
                rows.append(f"| `{proto}` | {batch} | {kind} | {len(updates)} | {ma:.3f} s | {mb:.3f} s | {ratio:.2f}x |")
                print(rows[-1], flush=True)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    text = "\n".join([
        f"{args.samples:,} samples, {args.agents} agents each, 6 steps, in memory; CPU time, median of "
        f"{args.repeat} runs alternating A and B (B / A: the median of each B over the A just before it), on {os.cpu_count()} CPU cores, load average {load:.1f} at the end "
        f"(`python benchmarks/api_overhead.py{' --torch' if args.torch else ''}`, which writes this table).",
        "",
        "| protocol | batch | input | updates | A: one `evaluate` | B: `OpenLoopMetric` updates + `compute` | B / A (paired) |",
        "| --- | ---: | --- | ---: | ---: | ---: | ---: |",
        *rows,
        ""])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(args.out)
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
