"""Peak memory and time of ``gt build`` and ``openloop`` on a 20,000-sample ground truth.

A synthetic nuScenes dataroot of 500 scenes of 39-41 keyframes (``vdrive-eval synth``; made in a
temporary folder unless --dataroot names one) is turned into a ground truth with ``gt build``
(JSON, and the compact ``.npz`` form), then evaluated with ``openloop`` on both forms (the JSON
with the cache off, so that it is really parsed; then with the cache on, its first run writing the
compact copy and a later one reading it) against constant-velocity predictions. Every
figure is the median of --repeat runs of the whole process, from GNU ``/usr/bin/time``. The table
goes to --out (default benchmarks/results/load_20k.md).

    python benchmarks/load_20k.py [--dataroot DIR] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(cmd: list[str], env: dict | None = None) -> tuple[float, float, float]:
    """(CPU s, wall s, peak MiB) of one run of ``cmd``."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as fh:
        proc = subprocess.run(["/usr/bin/time", "-f", "%e %U %S %M", "-o", fh.name, *cmd],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} exited with {proc.returncode}: {proc.stderr[-500:]}")
        wall, user, sys_, kib = fh.read().split()[-4:]
    return float(user) + float(sys_), float(wall), int(kib) / 1024.0


def median_run(cmd: list[str], repeat: int, env: dict | None = None) -> tuple[float, float, float]:
    runs = [run(cmd, env) for _ in range(repeat)]
    return tuple(statistics.median(r[j] for r in runs) for j in range(3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataroot", type=Path, default=None, help="An existing synthetic dataroot to use.")
    ap.add_argument("--scenes", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "load_20k.md")
    args = ap.parse_args()
    exe = shutil.which("vdrive-eval") or "vdrive-eval"
    env_off = dict(os.environ, VDRIVE_EVAL_CACHE="0")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        root = args.dataroot
        if root is None:
            root = tmp / "data"
            subprocess.run([exe, "synth", "--out", str(root), "--scenes", str(args.scenes), "--val-fraction", "0.3",
                            "--scene-length", "39", "41", "--seed", "0"], check=True, stdout=subprocess.DEVNULL)
        gt_json, gt_npz, preds = tmp / "gt.json", tmp / "gt.npz", tmp / "preds.json"
        build = [exe, "gt", "build", "--dataroot", str(root), "--split", "all", "--out"]
        rows = [("`gt build --out gt.json`", median_run(build + [str(gt_json)], args.repeat)),
                ("`gt build --out gt.npz`", median_run(build + [str(gt_npz)], args.repeat))]
        subprocess.run([exe, "baseline", "constant-velocity", "--gt", str(gt_json), "--out", str(preds)], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env_off)
        head = json.loads(gt_json.read_text().split("\n", 1)[0].rsplit(',"samples":[', 1)[0] + "}")
        lines = gt_json.read_text().splitlines()[1:-1]
        n = len(lines)
        agents = sum(line.count('"category"') for line in lines)
        ol = [exe, "openloop", str(preds), "--format", "json", "--gt"]
        rows += [("`openloop --gt gt.json` (cache off)", median_run(ol + [str(gt_json)], args.repeat, env_off)),
                 ("`openloop --gt gt.npz`", median_run(ol + [str(gt_npz)], args.repeat, env_off))]
        # the default: the cache on; its first run writes the compact copy (a fresh cache folder each time)
        firsts = []
        for k in range(args.repeat):
            env_on = dict(os.environ, VDRIVE_EVAL_CACHE="1", VDRIVE_EVAL_CACHE_DIR=str(tmp / f"cache{k}"))
            firsts.append(run(ol + [str(gt_json)], env_on))
        rows += [("`openloop --gt gt.json` (cache on, first run: writes the copy)",
                  tuple(statistics.median(r[j] for r in firsts) for j in range(3))),
                 ("`openloop --gt gt.json` (cache on, later runs)", median_run(ol + [str(gt_json)], args.repeat, env_on))]
        size_json, size_npz = gt_json.stat().st_size / 1e6, gt_npz.stat().st_size / 1e6
    out = [f"{n:,} samples, {agents / n:.1f} agents each on average ({args.scenes} synthetic scenes, ground truth "
           f"v{head.get('version')}: {size_json:.0f} MB JSON, {size_npz:.0f} MB `.npz`); median of {args.repeat} runs "
           f"on {os.cpu_count()} CPU cores (`python benchmarks/load_20k.py`, which writes this table).", "",
           "| command | CPU | wall | peak memory |", "| --- | --- | --- | --- |"]
    out += [f"| {label} | {c:.1f} s | {w:.1f} s | {m:.0f} MiB |" for label, (c, w, m) in rows]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    from vdrive_eval.errors import run_main

    raise SystemExit(run_main(main))
