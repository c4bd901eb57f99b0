"""VDRive beside the constant-velocity and ego-status MLP baselines, and the paper's ablations.

On the val split of a synthetic camera world (default: the default synthetic dataset,
``vdrive-eval synth --scenes 32 --seed 0 --camera``) under the default protocol (``vdrive``), this
trains the VDRive pipeline with CONFIG and one variant per ablation, each reusing the stages of the
main run whose config is unchanged (``train --reuse-from``), and reports L2 at 1/2/3 s and collision
for every row. Rows:

* baselines: constant velocity, ego-status MLP (trained on the train split's ground truth);
* VDRive with CONFIG;
* ablations: refinement head Transformer / LSTM / GRU / none; without the risky counterfactual scenes;
  without preference fine-tuning; critic weight ``omega_Q = 0``; and the VLA with / without the
  ego-status token (the paper's VLA sees only the image, the previous action and command).

Usage::

    python benchmarks/model_vs_baselines.py --work /tmp/vdrive-bench [--data DIR] [--config small]
        [--device auto] [--variants all|main] [--out reports/model/model_vs_baselines.md]

Writes ``OUT`` (markdown) and ``OUT`` with ``.json`` (every summary), and prints the table. Training
time on CPU: about one ``small`` run for the main row plus the changed stages of each variant.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def variants(main_cfg: dict) -> list[tuple[str, dict]]:
    """(row name, config overrides) of every ablation, relative to the main config."""
    ego = main_cfg["vla"]["ego_status"]
    out = [(f"refinement: {k}", {"refine": {"kind": k}}) for k in ("lstm", "gru", "none")
           if k != main_cfg["refine"]["kind"]]
    out += [("without risky counterfactual scenes", {"data": {"use_risky": False}}),
            ("without preference fine-tuning", {"finetune": {"enabled": False}}),
            ("omega_Q = 0 (no critic term)", {"policy": {"model": {"omega_q": 0.0}}}),
            ("VLA without ego status (paper inputs)" if ego else "VLA with ego status (extension)",
             {"vla": {"ego_status": not ego}})]
    return out


def _row(name: str, summary: dict, seconds: float | None) -> dict:
    m = summary["metrics"]
    return {"method": name, "n_evaluated": summary["n_evaluated"], "seconds": seconds,
            **{k: m[k] for k in ("l2_1s_m", "l2_2s_m", "l2_3s_m", "l2_avg_m", "collision_1s_pct",
                                 "collision_2s_pct", "collision_3s_pct", "collision_avg_pct")}}


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def markdown(rows: list[dict], header: str) -> str:
    cols = ["l2_1s_m", "l2_2s_m", "l2_3s_m", "l2_avg_m", "collision_1s_pct", "collision_2s_pct",
            "collision_3s_pct", "collision_avg_pct"]
    lines = [header, "",
             "| method | L2 1s (m) | L2 2s (m) | L2 3s (m) | L2 avg (m) | Col 1s (%) | Col 2s (%) | Col 3s (%) "
             "| Col avg (%) | n | train s |",
             "|---" * 11 + "|"]
    for r in rows:
        secs = "-" if r["seconds"] is None else f"{r['seconds']:.0f}"
        lines.append(f"| {r['method']} | " + " | ".join(_fmt(r[c]) for c in cols) + f" | {r['n_evaluated']} | {secs} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", required=True, type=Path, help="folder for the dataset (if generated) and the runs")
    ap.add_argument("--data", type=Path, default=None, help="camera world (default: generate the default one)")
    ap.add_argument("--config", default="small")
    ap.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    ap.add_argument("--variants", default="all", choices=["all", "main"])
    ap.add_argument("--protocol", default="vdrive")
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "model" / "model_vs_baselines.md")
    args = ap.parse_args(argv)

    import torch

    from vdrive_eval import baselines
    from vdrive_eval.evaluate import evaluate
    from vdrive_eval.io.files import write_json_atomic, write_text_atomic
    from vdrive_eval.io.groundtruth import groundtruth_from_dict
    from vdrive_eval.io.nuscenes import build_groundtruth
    from vdrive_eval.io.predictions import predictions_from_dict
    from vdrive_eval.model import pipeline
    from vdrive_eval.model.data import load_model_data

    args.work.mkdir(parents=True, exist_ok=True)
    data_dir = args.data
    if data_dir is None:
        from vdrive_eval.synth import default
        from vdrive_eval.synth.camera import render_camera

        data_dir = args.work / "default_camera_world"
        if not (data_dir / default.DEFAULT_VERSION / "vdrive_camera.json").exists():
            default.write_default_dataset(data_dir)
            render_camera(data_dir, default.DEFAULT_VERSION)
    version = next(p.parent.name for p in Path(data_dir).glob("*/vdrive_camera.json"))
    gt_val = groundtruth_from_dict(build_groundtruth(data_dir, version, split="val", frame="ego"), "val")
    gt_train = groundtruth_from_dict(build_groundtruth(data_dir, version, split="train", frame="ego"), "train")

    rows, summaries = [], {}

    def score(name: str, preds: dict, seconds: float | None) -> None:
        summary = evaluate(predictions_from_dict(preds, name), gt_val, args.protocol).summary
        summaries[name] = summary
        rows.append(_row(name, summary, seconds))
        print(markdown(rows[-1:], f"## {name}").splitlines()[-1], flush=True)

    score("constant velocity", baselines.constant_velocity(gt_val), None)
    t = time.perf_counter()
    mlp = baselines.EgoStatusMLP(seed=0).fit(gt_train)
    score("ego-status MLP", mlp.predict(gt_val), time.perf_counter() - t)

    train_data = load_model_data(data_dir, "train")
    val_data = load_model_data(data_dir, "val")
    main_cfg = pipeline.load_config(args.config)
    main_dir = args.work / f"run_{main_cfg['name']}"
    t = time.perf_counter()
    pipeline.train(main_cfg, train_data, main_dir, device=args.device, progress=False)
    main_s = time.perf_counter() - t
    score(f"VDRive ({main_cfg['name']})", pipeline.predictions_file(main_dir, val_data, args.device), main_s)
    if args.variants == "all":
        for i, (name, overrides) in enumerate(variants(main_cfg)):
            cfg = pipeline.load_config(args.config, overrides)
            run_dir = args.work / f"variant_{i}"
            t = time.perf_counter()
            pipeline.train(cfg, train_data, run_dir, device=args.device, progress=False, reuse_from=main_dir)
            score(f"VDRive, {name}", pipeline.predictions_file(run_dir, val_data, args.device), time.perf_counter() - t)
    device = "cuda" if (args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available())) else "cpu"
    header = (f"# VDRive vs baselines on {data_dir} (val, {len(gt_val)} samples), protocol {args.protocol}\n\n"
              f"L2 and collision averaged over the steps up to each horizon (protocol {args.protocol}); "
              f"config {args.config}; trained on {device}; 'train s' is the wall time of the run "
              f"(variants: only their changed stages).")
    text = markdown(rows, header)
    print(text)
    write_text_atomic(args.out, text)
    write_json_atomic(args.out.with_suffix(".json"), {"rows": rows, "summaries": summaries,
                                                      "config": main_cfg, "data": str(data_dir)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
