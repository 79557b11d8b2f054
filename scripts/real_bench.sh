#!/usr/bin/env bash
# Rebuild the real-image development benchmark (docs/benchmarks.md, "Real images") where GitHub is reachable,
# then measure the default model on it. Usage: scripts/real_bench.sh [OUT] (default realbench/, git-ignored).
# REALBENCH_GIT_BASE replaces https://github.com (a directory of mirrors laid out <base>/<owner>/<name>);
# REALBENCH_CACHE is where the sparse clones live. Outputs JSON under runs/realbench/.
# The grounding mosaics (scripts/real_mosaic.py) need the default model's training set for its seen
# categories: REALBENCH_SPLIT_FROM (default data/v4_train, the recipe's); without it they are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-realbench}
PY=.venv/bin/python
L=.venv/bin/lgdkit
$PY scripts/real_bench.py "$OUT" --cache "${REALBENCH_CACHE:-$HOME/.cache/lgdkit-realbench}" \
    --git-base "${REALBENCH_GIT_BASE:-https://github.com}"
mkdir -p runs/realbench
for src in cornell jacquard; do
    $L --quiet data validate "$OUT/$src" --format "$src"
    $L --quiet eval --model default --data "$OUT/$src" --format "$src" --json > "runs/realbench/eval_$src.json"
done
SPLIT_FROM=${REALBENCH_SPLIT_FROM:-data/v4_train}
if [ -f "$SPLIT_FROM/info.json" ]; then
    for src in cornell jacquard; do
        rm -rf "$OUT/mosaic_$src"
        $PY scripts/real_mosaic.py "$OUT/$src" "$OUT/mosaic_$src" --format "$src" --split-from "$SPLIT_FROM"
        $L --quiet eval --model default --data "$OUT/mosaic_$src" --json > "runs/realbench/eval_mosaic_$src.json"
    done
else
    echo "mosaics skipped: $SPLIT_FROM/info.json not found (set REALBENCH_SPLIT_FROM to the training set)"
fi
