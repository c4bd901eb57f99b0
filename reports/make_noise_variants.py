"""Noise-perturbed variants of a stored prediction file, for the example ablation (reports/baselines.toml).

Adds independent Gaussian noise of standard deviation SIGMA metres to x and y of every waypoint
(numpy default_rng(seed), tokens in file order), keeps headings and commands, and writes
``reports/baselines-inputs/<stem>_noise<SIGMA>.json``. Regenerate with:

    python reports/make_noise_variants.py predictions/ego_mlp.json 0.25 0.5 --seed 0
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vdrive_eval.io.files import read_json, write_text_atomic


def perturb(raw: dict, sigma: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    out = dict(raw)
    out["method"] = f"{raw.get('method', 'predictions')} + N(0, {sigma:g} m) noise"
    out["predictions"] = {}
    for tok, rec in raw["predictions"].items():
        traj = np.asarray(rec["trajectory"], dtype=float)
        rec = dict(rec, trajectory=np.round(traj + rng.normal(0.0, sigma, traj.shape), 4).tolist())
        rec.pop("heading", None)  # a heading of the clean trajectory would not fit the noisy one
        out["predictions"][tok] = rec
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("predictions", type=Path)
    ap.add_argument("sigmas", type=float, nargs="+")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-dir", type=Path, default=Path(__file__).parent / "baselines-inputs")
    args = ap.parse_args()
    raw = read_json(args.predictions)
    for sigma in args.sigmas:
        path = args.out_dir / f"{args.predictions.stem}_noise{sigma:g}.json"
        write_text_atomic(path, json.dumps(perturb(raw, sigma, args.seed)) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
