"""The default first run against cache off, a cached run and the ``json.load`` floor, in one run.

On an existing JSON ground truth (``gt build`` output; e.g. the 20,000-sample set of
``benchmarks/load_20k.py``) and predictions (constant velocity, made here unless --preds names a
file), it runs, in turn, --repeat times: ``vdrive-eval openloop`` with the cache off; the default
first run (cache on, an empty cache folder: it writes the compact copy); a later run (the copy read);
and the floor, a bare ``json.load`` of the same ground truth and predictions. Each figure is the
median over the rounds of GNU ``/usr/bin/time``'s CPU, wall and peak memory of the whole process;
each ratio is taken within a round (the same load on the machine) and its median reported. It also
checks that the three runs print the same bytes. Writes --out (Markdown) and the same numbers as JSON
beside it.

    python benchmarks/first_run.py --gt gt.json [--preds preds.json] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(cmd: list[str], env: dict | None = None) -> tuple[tuple[float, float, float], bytes]:
    """((CPU s, wall s, peak MiB), stdout) of one run of ``cmd``."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as fh:
        proc = subprocess.run(["/usr/bin/time", "-f", "%e %U %S %M", "-o", fh.name, *cmd], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, env=env)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} exited with {proc.returncode}: {proc.stderr[-500:]!r}")
        wall, user, sys_, kib = fh.read().split()[-4:]
    return (float(user) + float(sys_), float(wall), int(kib) / 1024.0), proc.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gt", type=Path, required=True, help="A JSON ground truth (as gt build writes it).")
    ap.add_argument("--preds", type=Path, default=None, help="Predictions (default: constant velocity, made here).")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "first_run.md")
    args = ap.parse_args()
    exe = shutil.which("vdrive-eval") or "vdrive-eval"
    # a fixed time stamp in the manifests, so that the three runs' outputs can be compared byte for byte
    base = dict(os.environ, SOURCE_DATE_EPOCH=os.environ.get("SOURCE_DATE_EPOCH", "1800000000"))
    env_off = dict(base, VDRIVE_EVAL_CACHE="0")
    rows: dict[str, list] = {"off": [], "first": [], "hit": [], "floor": []}
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        preds = args.preds
        if preds is None:
            preds = tmp / "preds.json"
            subprocess.run([exe, "baseline", "constant-velocity", "--gt", str(args.gt), "--out", str(preds)],
                           check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env_off)
        cmd = [exe, "openloop", str(preds), "--format", "json", "--gt", str(args.gt)]
        floor = [sys.executable, "-c", "import json, sys\nfor p in sys.argv[1:]:\n    json.load(open(p))",
                 str(args.gt), str(preds)]
        run(floor)  # warm the page cache
        for k in range(args.repeat):
            cache = tmp / f"cache{k}"  # empty: this round's first run writes the copy
            env_on = dict(base, VDRIVE_EVAL_CACHE_DIR=str(cache))
            env_on.pop("VDRIVE_EVAL_CACHE", None)
            off, out_off = run(cmd, env_off)
            first, out_first = run(cmd, env_on)
            hit, out_hit = run(cmd, env_on)
            fl, _ = run(floor)
            same = same and out_off == out_first == out_hit
            for key, r in (("off", off), ("first", first), ("hit", hit), ("floor", fl)):
                rows[key].append(r)
            print(f"round {k + 1}: off {off[0]:.1f} s, first {first[0]:.1f} s, hit {hit[0]:.1f} s, "
                  f"floor {fl[0]:.1f} s CPU", flush=True)
            shutil.rmtree(cache, ignore_errors=True)
        size = args.gt.stat().st_size / 1e6
        n = json.loads(out_off).get("n_samples")
    med = {k: tuple(statistics.median(r[j] for r in v) for j in range(3)) for k, v in rows.items()}
    ratio = lambda a, b: statistics.median(x[0] / y[0] for x, y in zip(rows[a], rows[b]))  # noqa: E731
    ratios = {"first_over_off": ratio("first", "off"), "hit_over_floor": ratio("hit", "floor"),
              "first_over_hit": ratio("first", "hit"), "off_over_floor": ratio("off", "floor")}
    label = {"off": "`openloop --gt gt.json` (cache off)",
             "first": "`openloop --gt gt.json` (cache on, first run: writes the copy; the default)",
             "hit": "`openloop --gt gt.json` (cache on, later runs)",
             "floor": "floor: bare `json.load` of the ground truth and predictions"}
    lines = [f"{n:,} samples ({size:.0f} MB JSON ground truth); median of {args.repeat} rounds on "
             f"{os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f} at the end "
             "(`python benchmarks/first_run.py`, which writes this table).", "",
             "| command | CPU | wall | peak memory |", "| --- | --- | --- | --- |"]
    lines += [f"| {label[k]} | {c:.1f} s | {w:.1f} s | {m:.0f} MiB |" for k, (c, w, m) in med.items()]
    spread = lambda a, b: "-".join(f"{f(x[0] / y[0] for x, y in zip(rows[a], rows[b])):.2f}"  # noqa: E731
                                   for f in (min, max))
    lines += ["", f"CPU ratios, each the median of the rounds' own (their range over the rounds): first run / "
                  f"cache off {ratios['first_over_off']:.2f}x ({spread('first', 'off')}), cached run / floor "
                  f"{ratios['hit_over_floor']:.2f}x ({spread('hit', 'floor')}), cache off / floor "
                  f"{ratios['off_over_floor']:.2f}x ({spread('off', 'floor')}). The three runs print the same bytes: "
                  f"{'yes' if same else 'NO'}."]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps(
        {"samples": n, "gt_mb": round(size, 1), "repeat": args.repeat, "cpu_cores": os.cpu_count(),
         "load_average_end": round(os.getloadavg()[0], 2), "same_output": same,
         "median": {k: {"cpu_s": round(c, 3), "wall_s": round(w, 3), "peak_mib": round(m, 1)}
                    for k, (c, w, m) in med.items()},
         "runs": {k: [[round(x, 3) for x in r] for r in v] for k, v in rows.items()},
         "ratios": {k: round(v, 4) for k, v in ratios.items()}}, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    from vdrive_eval.errors import run_main

    raise SystemExit(run_main(main))
