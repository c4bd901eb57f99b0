#!/usr/bin/env bash
# Regenerate everything derived from the embedded default data, in dependency order:
# stored baseline predictions -> example ablation inputs and report -> CI gate baselines.
# Run after an intended change to the synthetic world or the baselines, then commit the results.
set -euo pipefail
cd "$(dirname "$0")/.."
vdrive-eval baseline constant-velocity --out predictions/constant_velocity.json
vdrive-eval baseline ego-mlp --out predictions/ego_mlp.json
vdrive-eval baseline ground-truth --out predictions/ground_truth.json
python reports/make_noise_variants.py predictions/ego_mlp.json 0.25 0.5 --seed 0
vdrive-eval ablation reports/baselines.toml
bash benchmarks/ci_gate.sh --update
