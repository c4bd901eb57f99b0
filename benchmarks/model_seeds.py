"""VDRive's own numbers over seeds on every protocol, the driving score included (issue 31, item 3).

Two steps, so that the scores can be recomputed without training:

* ``train``: for each config (``small``: with the ego-status token; ``small_temporal``: the paper's
  inputs only, plus the camera sweep) and each seed, ``vdrive-eval train`` and ``vdrive-eval run`` on
  the default camera world (``vdrive-eval synth --scenes 32 --seed 0 --camera``), each under GNU
  ``/usr/bin/time`` (wall, CPU and peak memory of the training process); the val predictions go to
  ``reports/model-inputs/seeds/`` and the times to ``reports/model-inputs/seeds/runs.json``. The
  ego-status MLP is trained per seed the same way (``vdrive-eval baseline ego-mlp --seed``).
* ``score`` (the default): every stored prediction file scored on the embedded default data (its val
  split, ground truth v4) under every protocol family at its latest version (``vdrive@2``,
  ``pdms-nuscenes@1``, ``uniad@1``, ``uniad-stp3@1``, ``vad@2``, ``sparsedrive@1``, ``bev-planner@1``,
  ``omnidrive@1``), each seed with its scene-bootstrap interval (1000 resamples, seed 0), and mean ± sd
  over the seeds; written to
  ``reports/model/seeds.md`` and ``.json``. ``tests/model/test_model_seeds.py`` reruns this step.

    python benchmarks/model_seeds.py train --work /tmp/seeds [--seeds 0 1 2] [--configs small small_temporal]
    python benchmarks/model_seeds.py score
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SEEDS_DIR = REPO / "reports" / "model-inputs" / "seeds"
OUT = REPO / "reports" / "model" / "seeds.md"
#: every protocol family at its latest version (the first two lead the report's first table)
PROTOCOLS = ("vdrive@2", "pdms-nuscenes@1", "uniad@1", "uniad-stp3@1", "vad@2", "sparsedrive@1", "bev-planner@1",
             "omnidrive@1")
L2_COL = ("l2_avg_m", "collision_avg_pct")
HEADLINE = {"pdms-nuscenes": ("pdms", "nc", "dac", "ddc", "ttc", "ep", "c"),
            **{name.split("@")[0]: L2_COL for name in PROTOCOLS if not name.startswith("pdms")}}
LABELS = {"constant_velocity": "constant velocity", "ego_mlp": "ego-status MLP",
          "vdrive_small": "VDRive (small: with ego status)",
          "vdrive_small_temporal": "VDRive (small_temporal: the paper's inputs + camera sweep)"}
N_BOOTSTRAP = 1000


def _timed(cmd: list[str]) -> dict:
    """Run ``cmd`` under GNU time: wall s, CPU s, peak MiB (exit status checked)."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as fh:
        proc = subprocess.run(["/usr/bin/time", "-f", "%e %U %S %M", "-o", fh.name, *cmd], capture_output=True,
                              text=True)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} exited with {proc.returncode}:\n{proc.stderr[-2000:]}")
        wall, user, sys_, kib = fh.read().split()[-4:]
    return {"wall_s": float(wall), "cpu_s": float(user) + float(sys_), "peak_mib": round(int(kib) / 1024.0, 1)}


def train(args: argparse.Namespace) -> None:
    from vdrive_eval.io.files import write_json_atomic, write_text_atomic  # noqa: PLC0415
    from vdrive_eval.model import pipeline  # noqa: PLC0415
    from vdrive_eval.synth.default import camera_world  # noqa: PLC0415

    exe = str(Path(sys.executable).with_name("vdrive-eval"))
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    data_dir, _ = camera_world(None, work)
    SEEDS_DIR.mkdir(parents=True, exist_ok=True)
    runs_file = SEEDS_DIR / "runs.json"
    runs = json.loads(runs_file.read_text()) if runs_file.exists() else {}
    for seed in args.seeds:
        out = SEEDS_DIR / f"ego_mlp_seed{seed}.json"
        runs[out.name] = _timed([exe, "baseline", "ego-mlp", "--seed", str(seed), "--out", str(out)])
        for name in args.configs:
            cfg = pipeline.load_config(name, {"seed": seed})
            cfg_file = work / f"{name}_seed{seed}.config.json"
            cfg_file.write_text(json.dumps(cfg))
            run_dir = work / f"run_{name}_seed{seed}"
            t = _timed([exe, "train", "--config", str(cfg_file), "--data", str(data_dir), "--out", str(run_dir),
                        "--device", "cpu", "--quiet"])
            # model_vs_baselines.py resumes this run for its rows and ablations, and reports this time
            write_json_atomic(run_dir / "bench_train_s.json",
                              {"seconds": t["wall_s"], "note": "wall time of vdrive-eval train (benchmarks/model_seeds.py)"})
            preds = work / f"{name}_seed{seed}.json"
            _timed([exe, "run", "--checkpoint", str(run_dir), "--data", str(data_dir), "--split", "val",
                    "--out", str(preds), "--device", "cpu"])
            data = json.loads(preds.read_text())
            data["meta"] = {k: v for k, v in data.get("meta", {}).items() if k != "run_dir"}  # no machine paths
            dest = SEEDS_DIR / f"vdrive_{name}_seed{seed}.json"
            write_text_atomic(dest, json.dumps(data))
            runs[dest.name] = dict(t, config=name, seed=seed, threads=cfg.get("threads"))
            write_text_atomic(runs_file, json.dumps(runs, indent=1, sort_keys=True) + "\n")
            print(f"{dest.name}: trained in {t['wall_s']:.0f} s wall, {t['cpu_s']:.0f} s CPU, {t['peak_mib']:.0f} MiB",
                  flush=True)
    write_text_atomic(runs_file, json.dumps(runs, indent=1, sort_keys=True) + "\n")


def _method_files() -> dict[str, list[tuple[int | None, Path]]]:
    """method key -> [(seed, predictions file)]; constant velocity is the stored, seedless one."""
    out: dict[str, list[tuple[int | None, Path]]] = {"constant_velocity": [(None, REPO / "predictions" /
                                                                             "constant_velocity.json")]}
    for path in sorted(SEEDS_DIR.glob("*_seed*.json")):
        key, seed = path.stem.rsplit("_seed", 1)
        out.setdefault(key, []).append((int(seed), path))
    return out


def score_all() -> dict:
    from vdrive_eval.io.groundtruth import default_groundtruth_path  # noqa: PLC0415
    from vdrive_eval.io.gt_load import load_groundtruth  # noqa: PLC0415
    from vdrive_eval.io.predictions import load_predictions  # noqa: PLC0415
    from vdrive_eval.openloop.compare import metric_intervals  # noqa: PLC0415
    from vdrive_eval.openloop.evaluate import evaluate  # noqa: PLC0415
    from vdrive_eval.openloop.protocol import load_protocol  # noqa: PLC0415

    gt = load_groundtruth(default_groundtruth_path())
    runs_file = SEEDS_DIR / "runs.json"
    runs = json.loads(runs_file.read_text()) if runs_file.exists() else {}
    methods = {}
    for key, files in _method_files().items():
        per_seed = []
        for seed, path in files:
            preds = load_predictions(path, horizon=gt.horizon)
            entry: dict = {"seed": seed, "predictions": str(path.relative_to(REPO)), "run": runs.get(path.name)}
            for name in PROTOCOLS:
                proto = load_protocol(name)
                res = evaluate(preds, gt, proto)
                ci = metric_intervals(res.values, gt, proto, N_BOOTSTRAP, 0)
                entry[proto.name] = {k: {"value": res.summary["metrics"][k], "ci": list(ci[k])}
                                     for k in HEADLINE[proto.name]}
            per_seed.append(entry)
        agg = {}
        for name in PROTOCOLS:
            pname = name.split("@")[0]
            agg[pname] = {}
            for k in HEADLINE[pname]:
                vals = [e[pname][k]["value"] for e in per_seed]
                agg[pname][k] = {"mean": statistics.fmean(vals),
                                 "sd": statistics.stdev(vals) if len(vals) > 1 else None}
        methods[key] = {"label": LABELS.get(key, key), "seeds": per_seed, "aggregate": agg}
    return {"ground_truth": "vdrive_eval/data/default_gt.json (the embedded synthetic val split, ground truth v4)",
            "protocols": list(PROTOCOLS), "n_bootstrap": N_BOOTSTRAP, "bootstrap_seed": 0,
            "written_by": "python benchmarks/model_seeds.py score", "methods": methods}


def _with_ci(stat: dict) -> str:
    """One seed's value with its 95 % interval: ``0.312 [0.242, 0.390]``."""
    return f"{stat['value']:.3f} [{stat['ci'][0]:.3f}, {stat['ci'][1]:.3f}]"


def _seed(entry: dict) -> str:
    return "-" if entry["seed"] is None else str(entry["seed"])


def _cell(a: dict, digits: int) -> str:
    return f"{a['mean']:.{digits}f}" + ("" if a["sd"] is None else f" ± {a['sd']:.{digits}f}")


def markdown(res: dict) -> str:
    lines = ["# VDRive over seeds on every protocol", "",
             f"Scored on {res['ground_truth']} by `{res['written_by']}` from the prediction files in "
             "`reports/model-inputs/seeds/` (trained by `python benchmarks/model_seeds.py train`); protocols "
             "`vdrive@2` (L2 and collision averaged up to each horizon; Avg over 1, 2, 3 s) and `pdms-nuscenes@1` "
             "(NAVSIM's PDM sub-scores open loop, an extension: METRICS.md). Cells: mean ± sd over the seeds "
             "(sample sd); the per-seed table gives each seed's value with its 95% scene-bootstrap interval "
             f"({res['n_bootstrap']} resamples, seed {res['bootstrap_seed']}).", "",
             "| method | seeds | L2 avg (m) ↓ | Col avg (%) ↓ | PDMS ↑ | NC ↑ | DAC ↑ | DDC ↑ | TTC ↑ | EP ↑ | C ↑ |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in res["methods"].values():
        seeds = ", ".join(_seed(e) for e in m["seeds"])
        a = m["aggregate"]
        cells = [_cell(a["vdrive"]["l2_avg_m"], 3), _cell(a["vdrive"]["collision_avg_pct"], 3)]
        cells += [_cell(a["pdms-nuscenes"][k], 3) for k in HEADLINE["pdms-nuscenes"]]
        lines.append(f"| {m['label']} | {seeds} | " + " | ".join(cells) + " |")
    lines += ["", "| method | seed | L2 avg (m) [95% CI] | PDMS [95% CI] | train wall s | train CPU s | peak MiB |",
              "|---|---|---|---|---|---|---|"]
    for m in res["methods"].values():
        for e in m["seeds"]:
            l2, pd = e["vdrive"]["l2_avg_m"], e["pdms-nuscenes"]["pdms"]
            run = e["run"] or {}
            fmt = lambda v: "-" if v is None else f"{v:.0f}"  # noqa: E731
            lines.append(f"| {m['label']} | {_seed(e)} | {_with_ci(l2)} | {_with_ci(pd)} | {fmt(run.get('wall_s'))} | "
                         f"{fmt(run.get('cpu_s'))} | {fmt(run.get('peak_mib'))} |")
    lines += ["", "Times and peak memory: GNU time of each `vdrive-eval train` (the MLP: `vdrive-eval baseline "
              "ego-mlp`) on a shared 2-core CPU machine, so a loose guide; constant velocity trains nothing."]
    others = [p for p in res["protocols"] if p.split("@")[0] not in ("vdrive", "pdms-nuscenes")]
    lines += ["", "## Every protocol", "",
              "L2 avg (m) / collision avg (%) under each protocol's own conventions (METRICS.md), mean ± sd over "
              "the seeds; the same prediction files.", "",
              "| method | seeds | " + " | ".join(f"`{p}` L2 | `{p}` Col" for p in others) + " |",
              "|---|---|" + "---|---|" * len(others)]
    for m in res["methods"].values():
        seeds = ", ".join(_seed(e) for e in m["seeds"])
        cells = [_cell(m["aggregate"][p.split("@")[0]][k], 3) for p in others for k in L2_COL]
        lines.append(f"| {m['label']} | {seeds} | " + " | ".join(cells) + " |")
    lines += ["", "Every seed with its 95% scene-bootstrap interval:", "",
              "| method | seed | protocol | L2 avg (m) [95% CI] | Col avg (%) [95% CI] |", "|---|---|---|---|---|"]
    for m in res["methods"].values():
        for e in m["seeds"]:
            for p in others:
                l2, col = (e[p.split("@")[0]][k] for k in L2_COL)
                lines.append(f"| {m['label']} | {_seed(e)} | `{p}` | {_with_ci(l2)} | {_with_ci(col)} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="step")
    tr = sub.add_parser("train")
    tr.add_argument("--work", type=Path, required=True)
    tr.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    tr.add_argument("--configs", nargs="+", default=["small", "small_temporal"])
    sc = sub.add_parser("score")
    sc.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    if args.step == "train":
        train(args)
        return
    out = getattr(args, "out", OUT)
    res = score_all()
    for path, text in ((out, markdown(res)), (out.with_suffix(".json"), json.dumps(res, indent=1) + "\n")):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    print(f"wrote {out} and {out.with_suffix('.json')}")


if __name__ == "__main__":
    from vdrive_eval.errors import run_main

    raise SystemExit(run_main(main))
