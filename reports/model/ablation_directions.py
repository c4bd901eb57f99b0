"""Does each of the paper's ablation directions hold for VDRive `small`? (issue 31, item 4)

Reads the per-seed rows of ``reports/model/model_vs_baselines.json`` (written by
``benchmarks/model_vs_baselines.py``: the main config and every ablation variant trained for the same
seeds, each variant reusing the main run's unchanged stages) and writes
``reports/model/ablation_directions.md`` and ``.json``. For every ablation and each of L2 avg and
collision avg (both lower is better) it pairs the variant with the main run of the same seed,
d = variant - main, and gives the mean of d over the seeds with its 95 % t interval (sd of d over the
seeds, n - 1 degrees of freedom): "holds" when the interval lies above 0 (the variant is worse, as the
paper's direction says it should be), "reversed" when it lies below 0, otherwise "not resolved". The
interval covers training noise only (the seeds), on the same 8 val scenes; `vdrive-eval ablation
reports/model_ablation.toml` gives the scene-bootstrap intervals of the first seed.

    python reports/model/ablation_directions.py            # rewrite the report
    python reports/model/ablation_directions.py --check    # exit 1 if the stored report is stale
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "model_vs_baselines.json"
OUT = HERE / "ablation_directions.md"
MAIN = "VDRive (small)"
METRICS = (("l2_avg_m", "L2 avg (m)"), ("collision_avg_pct", "Col avg (%)"))

#: ablation row -> (the paper's claim, whether the paper says the variant is worse than the main method)
PAPER = {
    "VDRive, refinement: lstm": ("Table 4b: the transformer (cross-attention) head beats the LSTM one", True),
    "VDRive, refinement: gru": ("Table 4b: the transformer (cross-attention) head beats the GRU one", True),
    "VDRive, refinement: none": ("Sec. 3: the refinement module refines the VLA's trajectory (no ablation "
                                 "without it)", True),
    "VDRive, without risky counterfactual scenes": ("Table 4a: real plus generated risky scenes beat either "
                                                    "source alone", True),
    "VDRive, without preference fine-tuning": ("Sec. 3: the preference (DPO) stage aligns the VLA with the "
                                               "rewards (no ablation reported)", True),
    "VDRive, omega_Q = 0 (no critic term)": ("Sec. 3: the critic term of the Diffusion-QL objective (no "
                                             "ablation reported)", True),
    "VDRive, tokenizer codebook 32": ("no tokenizer-size ablation in the paper", None),
    "VDRive, tokenizer codebook 128": ("no tokenizer-size ablation in the paper", None),
    "VDRive, VLA without ego status (paper inputs)": ("not an ablation of the paper: its VLA has no "
                                                      "ego-status token (our extension)", None),
    "VDRive, paper refinement head (+ c, MLP(U) only)": ("not an ablation of the paper: this is its head; "
                                                         "`small` extends it", None),
}

#: two-sided 95 % quantiles of Student's t for 1..10 degrees of freedom
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)


def paired(rows: list[dict], variant: str, key: str) -> dict | None:
    """Mean, sd and 95 % t interval over the seeds of (variant - main) for metric ``key``."""
    main = {r["seed"]: r[key] for r in rows if r["method"] == MAIN}
    diffs = [(r["seed"], r[key] - main[r["seed"]]) for r in rows if r["method"] == variant and r["seed"] in main]
    if not diffs:
        return None
    d = [x for _, x in sorted(diffs)]
    mean = statistics.fmean(d)
    if len(d) < 2:
        return {"seeds": [s for s, _ in sorted(diffs)], "diffs": d, "mean": mean, "sd": None, "ci": None}
    sd = statistics.stdev(d)
    half = T975[min(len(d) - 1, len(T975)) - 1] * sd / math.sqrt(len(d))
    return {"seeds": [s for s, _ in sorted(diffs)], "diffs": d, "mean": mean, "sd": sd, "ci": [mean - half, mean + half]}


def verdict(stat: dict | None, worse_expected: bool | None) -> str:
    if stat is None:
        return "not trained"
    if stat["ci"] is None:
        return "one seed: no interval"
    lo, hi = stat["ci"]
    sign = "worse" if lo > 0 else "better" if hi < 0 else None
    if worse_expected is None:
        return {"worse": "variant worse", "better": "variant better", None: "not resolved"}[sign]
    if sign is None:
        return "not resolved"
    return "holds" if (sign == "worse") == worse_expected else "reversed"


def build(source: dict) -> dict:
    rows = source["rows"]
    out = []
    for variant, (claim, worse) in PAPER.items():
        if not any(r["method"] == variant for r in rows):
            continue
        entry = {"variant": variant, "paper": claim, "paper_says_variant_worse": worse}
        for key, _ in METRICS:
            stat = paired(rows, variant, key)
            entry[key] = dict(stat or {}, verdict=verdict(stat, worse))
        out.append(entry)
    return {"source": "reports/model/model_vs_baselines.json", "main": MAIN, "seeds": source["seeds"],
            "written_by": "python reports/model/ablation_directions.py", "ablations": out}


def _cell(stat: dict) -> str:
    if "mean" not in stat:
        return "-"
    if stat["ci"] is None:
        return f"{stat['mean']:+.3f}"
    return f"{stat['mean']:+.3f} [{stat['ci'][0]:+.3f}, {stat['ci'][1]:+.3f}]"


def markdown(res: dict) -> str:
    lines = ["| ablation of `small` | the paper | seeds | L2 avg: variant - main (m) [95 % t] | L2 | "
             "Col avg: variant - main (%) [95 % t] | Col |", "|---|---|---|---|---|---|---|"]
    for e in res["ablations"]:
        seeds = ", ".join(str(s) for s in e["l2_avg_m"].get("seeds", []))
        lines.append(f"| {e['variant'].removeprefix('VDRive, ')} | {e['paper']} | {seeds} | {_cell(e['l2_avg_m'])} | "
                     f"{e['l2_avg_m']['verdict']} | {_cell(e['collision_avg_pct'])} | "
                     f"{e['collision_avg_pct']['verdict']} |")
    lines += ["", f"Written by `{res['written_by']}` from `{res['source']}`: per seed, the variant minus `small` of "
              "the same seed on the default camera world's val split (`vdrive@2`); the mean over the seeds and its "
              "95 % t interval. holds: the interval lies above 0, the variant is worse, as the paper's direction "
              "says; reversed: below 0; not resolved: the interval contains 0. Rows the paper has no claim on say "
              "which way the interval lies. The interval is over training seeds only, on the same 8 val scenes."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the stored report differs from a fresh one")
    args = ap.parse_args()
    res = build(json.loads(SOURCE.read_text(encoding="utf-8")))
    text, js = markdown(res), json.dumps(res, indent=1) + "\n"
    if args.check:
        stored = [p.read_text(encoding="utf-8") if p.exists() else None for p in (OUT, OUT.with_suffix(".json"))]
        stale = stored != [text, js]
        print("stale: rerun python reports/model/ablation_directions.py" if stale else "up to date")
        return 1 if stale else 0
    for path, body in ((OUT, text), (OUT.with_suffix(".json"), js)):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(body, encoding="utf-8")
        tmp.replace(path)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
