#!/usr/bin/env bash
# Reproduces the embedded default model (lgdkit/assets/default) with the project's own commands, as it was
# made (docs/benchmarks.md §4 records the run: data seeds, steps, wall time, figures).
set -euo pipefail
cd "$(dirname "$0")/.."
L=".venv/bin/lgdkit"
# The last stages train on the realistic world, made of the mesh asset library (issue 15).
ASSETS="${LGDKIT_ASSETS:-assets}"
if ! $L --quiet data assets check "$ASSETS" > /dev/null; then
    echo "default_model.sh: no asset library at $ASSETS: run 'bash scripts/get_assets.sh $ASSETS' first" \
         "(needs apt and GitHub once; docs/formats.md, 'Asset libraries'), or set LGDKIT_ASSETS." >&2
    exit 2
fi
# Stages 16-18 add asset library version 3 (YCB's textured scans): `bash scripts/get_assets.sh assets_v3 3`.
ASSETS_V3="${LGDKIT_ASSETS_V3:-assets_v3}"
if ! $L --quiet data assets check "$ASSETS_V3" > /dev/null; then
    echo "default_model.sh: no version-3 asset library at $ASSETS_V3: run 'bash scripts/get_assets.sh assets_v2 2'" \
         "and 'bash scripts/get_assets.sh $ASSETS_V3 3' first (docs/formats.md, 'Asset libraries'), or set" \
         "LGDKIT_ASSETS_V3." >&2
    exit 2
fi
# Stages 19-21 add asset library version 4 (OCRTOC's scans): `bash scripts/get_assets.sh assets_v4 4`.
ASSETS_V4="${LGDKIT_ASSETS_V4:-assets_v4}"
if ! $L --quiet data assets check "$ASSETS_V4" > /dev/null; then
    echo "default_model.sh: no version-4 asset library at $ASSETS_V4: run 'bash scripts/get_assets.sh $ASSETS_V4 4'" \
         "after version 3 (docs/formats.md, 'Asset libraries'), or set LGDKIT_ASSETS_V4." >&2
    exit 2
fi
train=(--data data/train --preset cpu --out runs/default --batch-size 64 --lr 1e-3 --warmup-steps 300
       --ckpt-every 250 --val-every 2000 --threads 1)
$L data generate data/train --scenes 10000 --seed 0 --split base --workers 2
$L data generate data/test --scenes 300 --seed 1000 --split all --workers 2
# a 10,000-step cosine schedule (continues a stopped run), then 4,000 more steps on a 14,000-step schedule
$L train "${train[@]}" --max-steps 10000 $([ -f runs/default/checkpoint/config.json ] && echo --resume)
$L train "${train[@]}" --max-steps 14000 --resume
# twice the scenes (the same seed: scenes 10,000-19,999 are added, only their images are encoded), then
# 8,000 steps from the 14,000-step model on all 20,000, selected on a separate validation set
$L data generate data/train --scenes 20000 --seed 0 --split base --workers 2
$L data generate data/val --scenes 200 --seed 2000 --split all --workers 2
$L train --data data/train --init runs/default --out runs/default_20k --batch-size 64 --lr 5e-4 --warmup-steps 200 \
    --max-steps 8000 --ckpt-every 250 --val-data data/val --val-every 2000 --threads 2 \
    $([ -f runs/default_20k/checkpoint/config.json ] && echo --resume)
# once more: 30,000 scenes, 6,000 steps from the 20,000-scene model
$L data generate data/train --scenes 30000 --seed 0 --split base --workers 2
$L train --data data/train --init runs/default_20k --out runs/default_30k --batch-size 64 --lr 3e-4 --warmup-steps 200 \
    --max-steps 6000 --ckpt-every 250 --val-data data/val --val-every 2000 --threads 2 \
    $([ -f runs/default_30k/checkpoint/config.json ] && echo --resume)
# once more: 45,000 scenes, 8,000 steps from the 30,000-scene model
$L data generate data/train --scenes 45000 --seed 0 --split base --workers 2
$L train --data data/train --init runs/default_30k --out runs/default_45k --batch-size 64 --lr 3e-4 --warmup-steps 200 \
    --max-steps 8000 --ckpt-every 250 --val-data data/val --val-every 2000 --threads 2 \
    $([ -f runs/default_45k/checkpoint/config.json ] && echo --resume)
# 15,000 scenes whose other objects may be of unseen categories that no prompt names (as Grasp-Anything++'s
# training images), 3,000 steps from the 45,000-scene model
$L data generate data/train_all --scenes 15000 --seed 3000 --split base --distractors all --workers 2
$L train --data data/train_all --init runs/default_45k --out runs/distr_all --batch-size 64 --lr 3e-4 --warmup-steps 200 \
    --max-steps 3000 --ckpt-every 250 --val-data data/val --val-every 1000 --threads 2 \
    $([ -f runs/distr_all/checkpoint/config.json ] && echo --resume)
# the stride-8 stage's detail joins the image features (vision_fine; its input weights start at zero, so the
# model starts as stage 6), 3,000 steps on the same scenes (their images are encoded again: new features)
$L train --data data/train_all --init runs/distr_all --set vision_fine=true --out runs/fine --batch-size 64 --lr 3e-4 \
    --warmup-steps 200 --max-steps 3000 --ckpt-every 250 --val-data data/val --val-every 1000 --threads 2 \
    $([ -f runs/fine/checkpoint/config.json ] && echo --resume)
# the learned ranking, on that model's own samples (everything else frozen)
$L train --data data/train_all --init runs/fine --stage scorer --set samples=32 --out runs/fine_scorer \
    --max-steps 800 --lr 1e-3 --warmup-steps 50 --val-data data/val --val-every 200 --ckpt-every 200 --threads 2 \
    $([ -f runs/fine_scorer/checkpoint/config.json ] && echo --resume)
# a larger selection set (7,333 samples) than data/val: the shipped model was chosen on it (docs/benchmarks.md §4)
$L data generate data/val2 --scenes 2500 --seed 4000 --split all --workers 2
$L eval --model runs/fine_scorer --data data/val2 --json | tee runs/default_eval_val2.json
$L eval --model runs/fine_scorer --data data/test --json | tee runs/default_eval.json
# 10. the realistic world (issue 15): real-object meshes, photographic tables, oblique and closer cameras;
#     1,500 steps from stage 9 on its 6,000 base scenes, selected on its own validation seeds and the real images
W=(--assets "$ASSETS" --asset-prob 0.6 --max-tilt 45 --camera-dist 0.30 0.55)
$L data generate data/rw_val --scenes 400 --seed 8000 --split all --workers 2 "${W[@]}"
$L data generate data/rw_test --scenes 300 --seed 7000 --split all --workers 2 "${W[@]}"
$L data generate data/rw_train --scenes 6000 --seed 6000 --split base --distractors all --workers 2 "${W[@]}"
$L train --data data/rw_train --init runs/fine_scorer --out runs/rw --batch-size 64 --lr 3e-4 --warmup-steps 200 \
    --max-steps 1500 --ckpt-every 250 --val-data data/rw_val --val-every 500 --threads 2 \
    $([ -f runs/rw/checkpoint/config.json ] && echo --resume)
# 11. its learned ranking
$L train --data data/rw_train --init runs/rw --stage scorer --set samples=32 --out runs/rw_scorer \
    --max-steps 800 --lr 1e-3 --warmup-steps 50 --val-data data/rw_val --val-every 200 --ckpt-every 200 --threads 2 \
    $([ -f runs/rw_scorer/checkpoint/config.json ] && echo --resume)
for d in rw_val rw_test test; do $L eval --model runs/rw_scorer --data data/$d --json | tee runs/rw_eval_$d.json; done
# 12. its score calibrated on the validation seeds (rankings unchanged): --conf reads as P(success)
$L eval --model runs/rw_scorer --data data/rw_val --calibrate runs/rw_calibrated --json
# 13. the same world path-traced (issue 15): 6,000 base scenes rendered by Mitsuba 3 (16 spp; needs the render
#     extra, `pip install -e '.[render]'`), 900 steps from stage 10 (not 12: its ranking is retrained in 14)
.venv/bin/python -c "import mitsuba" 2> /dev/null || .venv/bin/pip install -q -e '.[render]'
$L data generate data/rx_mts --scenes 6000 --seed 9100 --split base --distractors all --workers 2 --renderer mitsuba "${W[@]}"
$L train --data data/rx_mts --init runs/rw --out runs/mx --batch-size 64 --lr 1e-4 --warmup-steps 30 \
    --max-steps 900 --ckpt-every 300 --val-data data/rw_val --val-every 900 --threads 2 \
    $([ -f runs/mx/checkpoint/config.json ] && echo --resume)
# 14. its learned ranking, on its own samples of the Mitsuba scenes
$L train --data data/rx_mts --init runs/mx --stage scorer --set samples=32 --out runs/mx_scorer \
    --max-steps 600 --lr 1e-3 --warmup-steps 50 --val-data data/rw_val --val-every 600 --ckpt-every 200 --threads 2 \
    $([ -f runs/mx_scorer/checkpoint/config.json ] && echo --resume)
for d in rw_val rw_test test; do $L eval --model runs/mx_scorer --data data/$d --json | tee runs/mx_eval_$d.json; done
# 15. (shipped) its score calibrated on the validation seeds, as stage 12
$L eval --model runs/mx_scorer --data data/rw_val --calibrate runs/mx_calibrated --json
.venv/bin/python -m lgdkit.model.io runs/mx_calibrated lgdkit/assets/default 32   # fp16, default K = 32
# 16. the version-3 world (issue 15): 3,000 TinyRenderer and 2,000 path-traced base scenes of asset library
#     version 3, stage 15 (as packed above) fine-tuned on both together
V3=(--assets "$ASSETS_V3" --asset-prob 0.6 --max-tilt 45 --camera-dist 0.30 0.55)
$L data generate data/v3_val --scenes 400 --seed 8400 --split all --workers 2 "${V3[@]}"
$L data generate data/v3_test --scenes 300 --seed 7400 --split all --workers 2 "${V3[@]}"
$L data generate data/v3_train --scenes 3000 --seed 9300 --split base --distractors all --workers 2 "${V3[@]}"
$L data generate data/v3_mts_train --scenes 2000 --seed 9400 --split base --distractors all --workers 2 \
    --renderer mitsuba "${V3[@]}"
$L train --data data/v3_train --data data/v3_mts_train --init default --out runs/m3 --batch-size 64 --lr 1e-4 \
    --warmup-steps 30 --max-steps 900 --ckpt-every 300 --val-data data/rw_val --val-every 900 --threads 2 \
    $([ -f runs/m3/checkpoint/config.json ] && echo --resume)
# 17. its learned ranking on the same scenes
$L train --data data/v3_train --data data/v3_mts_train --init runs/m3 --stage scorer --set samples=32 \
    --out runs/m3_scorer --max-steps 600 --lr 1e-3 --warmup-steps 50 --val-data data/rw_val --val-every 600 \
    --ckpt-every 200 --threads 2 $([ -f runs/m3_scorer/checkpoint/config.json ] && echo --resume)
for d in rw_val rw_test test v3_val v3_test; do $L eval --model runs/m3_scorer --data data/$d --json | tee runs/m3_eval_$d.json; done
# 18. (shipped in sessions 11-14) its score calibrated on the validation seeds, as stage 12
$L eval --model runs/m3_scorer --data data/rw_val --calibrate runs/m3_calibrated --json
.venv/bin/python -m lgdkit.model.io runs/m3_calibrated lgdkit/assets/default 32   # fp16, default K = 32
# 19. the version-4 world (issue 15): stages 16-18's recipe on asset library version 4, from stage 18 (as
#     packed above)
V4=(--assets "$ASSETS_V4" --asset-prob 0.6 --max-tilt 45 --camera-dist 0.30 0.55)
$L data generate data/v4_val --scenes 400 --seed 8600 --split all --workers 2 "${V4[@]}"
$L data generate data/v4_test --scenes 300 --seed 7600 --split all --workers 2 "${V4[@]}"
$L data generate data/v4_train --scenes 3000 --seed 9600 --split base --distractors all --workers 2 "${V4[@]}"
$L data generate data/v4_mts_train --scenes 2000 --seed 9700 --split base --distractors all --workers 2 \
    --renderer mitsuba "${V4[@]}"
$L train --data data/v4_train --data data/v4_mts_train --init default --out runs/m9 --batch-size 64 --lr 1e-4 \
    --warmup-steps 30 --max-steps 900 --ckpt-every 300 --val-data data/rw_val --val-every 900 --threads 2 \
    $([ -f runs/m9/checkpoint/config.json ] && echo --resume)
# 20. its learned ranking on the same scenes
$L train --data data/v4_train --data data/v4_mts_train --init runs/m9 --stage scorer --set samples=32 \
    --out runs/m9_scorer --max-steps 600 --lr 1e-3 --warmup-steps 50 --val-data data/rw_val --val-every 600 \
    --ckpt-every 200 --threads 2 $([ -f runs/m9_scorer/checkpoint/config.json ] && echo --resume)
for d in rw_val rw_test test v3_val v3_test v4_val v4_test; do
    $L eval --model runs/m9_scorer --data data/$d --json | tee runs/m9_eval_$d.json
done
# 21. (shipped) its score calibrated on the validation seeds, as stage 12
$L eval --model runs/m9_scorer --data data/rw_val --calibrate runs/m9_calibrated --json
.venv/bin/python -m lgdkit.model.io runs/m9_calibrated lgdkit/assets/default 32   # fp16, default K = 32
