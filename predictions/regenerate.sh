#!/usr/bin/env bash
# Regenerate everything derived from the embedded default data, in dependency order:
# stored baseline predictions -> example ablation inputs and report, then *check* (never rewrite)
# the CI gate baselines and list the golden files that moved. Run after an intended change to the
# synthetic world or the baselines; then follow CHANGELOG-goldens.md (an entry naming what moved
# and why, `benchmarks/ci_gate.sh --update ENTRY` if the gate's numbers moved on purpose,
# `python benchmarks/goldens.py update ENTRY`) and commit the results with the changelog.
set -euo pipefail
cd "$(dirname "$0")/.."
vdrive-eval baseline constant-velocity --out predictions/constant_velocity.json
vdrive-eval baseline ego-mlp --out predictions/ego_mlp.json
vdrive-eval baseline ground-truth --out predictions/ground_truth.json
python reports/make_noise_variants.py predictions/ego_mlp.json 0.25 0.5 --seed 0
vdrive-eval ablation reports/baselines.toml
bash benchmarks/ci_gate.sh || echo "the CI gate's numbers moved: if intended, bash benchmarks/ci_gate.sh --update ENTRY" >&2
# VDRive (`small` and `small_temporal` configs, 3-5 minutes of CPU training each), only with --with-model:
if [[ "${1:-}" == "--with-model" ]]; then
  work=$(mktemp -d)
  vdrive-eval synth --out "$work/synth_cam" --scenes 32 --seed 0 --camera
  vdrive-eval train --config small --data "$work/synth_cam" --out "$work/runs/small" --device cpu
  vdrive-eval run --checkpoint "$work/runs/small" --data "$work/synth_cam" --split val --out predictions/vdrive_small.json
  vdrive-eval train --config small_temporal --data "$work/synth_cam" --out "$work/runs/small_temporal" --device cpu
  vdrive-eval run --checkpoint "$work/runs/small_temporal" --data "$work/synth_cam" --split val \
    --out predictions/vdrive_small_temporal.json
fi
python benchmarks/goldens.py check || true  # lists every golden that moved (each needs a changelog entry)
