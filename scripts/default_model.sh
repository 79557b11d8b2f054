#!/usr/bin/env bash
# Reproduces the embedded default model (lgdkit/assets/default) with the project's own commands.
# docs/benchmarks.md records the run that made the shipped one (data seeds, steps, wall time, figures).
set -euo pipefail
cd "$(dirname "$0")/.."
L=".venv/bin/lgdkit"
SCENES=${SCENES:-3328}
STEPS=${STEPS:-6000}
$L data generate data/train --scenes "$SCENES" --seed 0 --split base --workers 2
$L data generate data/test --scenes 300 --seed 1000 --split all --workers 2
$L train --data data/train --preset cpu --out runs/default --max-steps "$STEPS" --batch-size 64 --lr 1e-3 \
    --warmup-steps 300 --ckpt-every 250 --val-every 1000 --threads 1 ${RESUME:+--resume}
$L eval --model runs/default --data data/test --json | tee runs/default_eval.json
.venv/bin/python -m lgdkit.model.io runs/default lgdkit/assets/default
