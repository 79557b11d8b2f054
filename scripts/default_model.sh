#!/usr/bin/env bash
# Reproduces the embedded default model (lgdkit/assets/default) with the project's own commands, as it was
# made (docs/benchmarks.md §4 records the run: data seeds, steps, wall time, figures).
set -euo pipefail
cd "$(dirname "$0")/.."
L=".venv/bin/lgdkit"
train=(--data data/train --preset cpu --out runs/default --batch-size 64 --lr 1e-3 --warmup-steps 300
       --ckpt-every 250 --val-every 2000 --threads 1)
$L data generate data/train --scenes 10000 --seed 0 --split base --workers 2
$L data generate data/test --scenes 300 --seed 1000 --split all --workers 2
# a 10,000-step cosine schedule (continues a stopped run), then 4,000 more steps on a 14,000-step schedule
$L train "${train[@]}" --max-steps 10000 $([ -f runs/default/checkpoint/config.json ] && echo --resume)
$L train "${train[@]}" --max-steps 14000 --resume
$L eval --model runs/default --data data/test --json | tee runs/default_eval.json
.venv/bin/python -m lgdkit.model.io runs/default lgdkit/assets/default 32   # fp16, default K = 32
