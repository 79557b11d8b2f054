#!/usr/bin/env bash
# Reproduces the embedded default model (lgdkit/assets/default) with the project's own commands, as it was
# made (docs/benchmarks.md §4 records the run: data seeds, steps, wall time, figures).
set -euo pipefail
cd "$(dirname "$0")/.."
L=".venv/bin/lgdkit"
train=(--data data/train --preset cpu --out runs/default --batch-size 64 --lr 1e-3 --warmup-steps 300
       --ckpt-every 250 --val-every 1000 --threads 1)
$L data generate data/train --scenes 3328 --seed 0 --split base --workers 2
$L data generate data/test --scenes 300 --seed 1000 --split all --workers 2
# a 6000-step cosine schedule, time-boxed at step 3750, then annealed over 400 steps on a 4150-step schedule
[ -f runs/default/checkpoint/config.json ] || $L train "${train[@]}" --max-steps 6000 --stop-after 3750
$L train "${train[@]}" --max-steps 4150 --resume
$L eval --model runs/default --data data/test --json | tee runs/default_eval.json
.venv/bin/python -m lgdkit.model.io runs/default lgdkit/assets/default 32   # fp16, default K = 32
