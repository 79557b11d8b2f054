#!/usr/bin/env bash
# Every figure in docs/benchmarks.md, measured on this machine with the embedded default model.
# Outputs JSON under runs/figures/.
set -euo pipefail
cd "$(dirname "$0")/.."
L=".venv/bin/lgdkit"
O=runs/figures
mkdir -p "$O"
$L --quiet eval --model default --data data/test --json > "$O/eval_ddim10.json"
$L --quiet eval --model default --data data/test --samples 8 --json > "$O/eval_ddim10_k8.json"
$L --quiet eval --model default --data data/test --limit 300 --samples 8 --json > "$O/eval_ddim10_first300.json"
$L --quiet eval --model default --data data/test --limit 300 --samples 8 --sampler ddpm --json \
    > "$O/eval_ddpm1000_first300.json"
$L --quiet eval --model default --data data/test --samples 8 --empty-prompt --json > "$O/eval_empty_prompt.json"
$L --quiet bench latency --runs 20 --warmup 2 --ddpm --ddpm-runs 3 --threads 1 --json > "$O/latency.json"
$L --quiet bench latency --runs 20 --warmup 2 --ddpm --ddpm-runs 3 --threads 1 --samples 8 --json > "$O/latency_k8.json"
$L --quiet bench training --data data/train --steps 30 --threads 1 --json > "$O/training.json"
$L --quiet bench sim --trials 30 --json > "$O/sim.json"
