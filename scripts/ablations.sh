#!/usr/bin/env bash
# The comparison table of docs/benchmarks.md: LGD, its ablations and GR-ConvNet + text, trained on the same
# data with the same budget (STEPS steps of batch BATCH), evaluated on the same test set. The table in
# docs/benchmarks.md was measured with data/train at 10,000 scenes (scripts/default_model.sh later grows it to
# 30,000: pass DATA=... to compare on a fixed set).
set -euo pipefail
cd "$(dirname "$0")/.."
L=".venv/bin/lgdkit"
DATA=${DATA:-data/train}
TEST=${TEST:-data/test}
STEPS=${STEPS:-1000}
BATCH=${BATCH:-32}
OUT=${OUT:-runs/table}
mkdir -p "$OUT"
common=(--data "$DATA" --preset cpu --max-steps "$STEPS" --batch-size "$BATCH" --lr 1e-3 --warmup-steps 100
        --ckpt-every 500 --val-every 1000000 --threads 1)
run() {  # name, extra train args...; eval args come from EVAL_ARGS
  local name=$1; shift
  [ -f "$OUT/$name/checkpoint/config.json" ] || $L --quiet train "${common[@]}" --out "$OUT/$name" "$@"
  $L --quiet eval --model "$OUT/$name" --data "$TEST" --json ${EVAL_ARGS:-} > "$OUT/$name.json"
  echo "$name: $(cat "$OUT/$name.json")"
}
run lgd
run lgd_no_attention --set lambda_attention=0   # the paper's loss (lgdkit's attention supervision off)
run lgd_paper_head --set lambda_attention=0 --set denoiser_local=false   # the paper's f and loss
run lgd_no_contrastive --set lambda_contrastive=0
run lgd_no_x0_tilde --set use_x0_tilde=false
EVAL_ARGS=--empty-prompt run lgd_empty_prompt --empty-prompt
run grconvnet_text --set head='"grconvnet"'
