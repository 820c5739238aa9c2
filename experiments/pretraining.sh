#!/usr/bin/env bash
# Zero-shot transfer, synthetic pretraining and the KITTI learning curve, end to end:
#   1. a right-hand synthetic town-grid set (SUMO + rapier2d, LiDAR-like sensor);
#   2. INFER-Skip trained on it alone (zero-shot on KITTI);
#   3. INFER-Skip on all and on a quarter of the KITTI training folds, each from scratch and
#      fine-tuned from (2), with the same recipe and epochs (equal KITTI data);
#   4. one sweep scoring every model and the baselines on held-out KITTI fold 0, right-hand
#      and mirrored to left-hand (sweeps/pretraining.toml -> $OUT/sweep/results.md).
# The recipe is the CPU one of models/infer-skip-kitti-64 (64 x 64 cells of 2 m), shortened.
# About 8 minutes on 2 cores. Usage: bash experiments/pretraining.sh  (OUT=... to relocate)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/pretraining}
EPOCHS=${EPOCHS:-5}
cargo build --release --quiet
INFER=./target/release/infer
# The network these tables were made with, before the cv-prior recipe became the default:
# the paper's five channels and MSE on plain labels, Adam epsilon 1e-5, safety loss 0.1, one
# window per run of the scored tracks.
LEGACY=(--recipe paper --label-scale 1 --adam-epsilon 1e-5 --safety-weight 0.1 --train-filter paper --window-stride-s 0)
RECIPE=("${LEGACY[@]}" --grid-size 64 --resolution 2 --target-sigma 2 --batch-size 4 --lr 3e-4
        --epochs "$EPOCHS" --curriculum-epochs 3 --mirror-prob 0.5 --rotate-deg 5 --shift-m 2
        --val-fold 1 --test-fold 0 --checkpoint-every 1000)

"$INFER" generate scenarios/town-grid-rht.toml --out "$OUT/town-grid-rht" --shards 16
[ -e "$OUT/synth/best" ] || "$INFER" train --out "$OUT/synth" --data "$OUT/town-grid-rht" "${RECIPE[@]}"
for share in 1.0 0.25; do
  [ -e "$OUT/kitti-$share/best" ] || "$INFER" train --out "$OUT/kitti-$share" --train-fraction "$share" "${RECIPE[@]}"
  [ -e "$OUT/synth-kitti-$share/best" ] || "$INFER" train --out "$OUT/synth-kitti-$share" \
    --init "$OUT/synth/best" --train-fraction "$share" "${RECIPE[@]}"
done
"$INFER" sweep sweeps/pretraining.toml --out "$OUT/sweep"
