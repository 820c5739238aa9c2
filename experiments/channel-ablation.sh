#!/usr/bin/env bash
# The paper's channel ablation (Table IV) as the paper ran it: one INFER-Skip network trained
# per input set (all five channels; without road; without obstacles; without lane markings),
# same recipe and seed, then scored on held-out KITTI fold 0 with the baselines
# (sweeps/channel-ablation.toml -> $OUT/sweep/results.md). The recipe is the short CPU one of
# experiments/pretraining.sh with 8 epochs and the rollout phased in over 4 (scheduled
# sampling: the plain switch to full rollout destabilised every run). About 10 minutes on 2
# cores.
# Usage: bash experiments/channel-ablation.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/channel-ablation}
EPOCHS=${EPOCHS:-8}
cargo build --release --quiet
INFER=./target/release/infer
# The network these tables were made with, before the cv-prior recipe became the default:
# the paper's five channels and MSE on plain labels, Adam epsilon 1e-5, safety loss 0.1, one
# window per run of the scored tracks.
LEGACY=(--recipe paper --label-scale 1 --adam-epsilon 1e-5 --safety-weight 0.1 --train-filter paper --window-stride-s 0)
RECIPE=("${LEGACY[@]}" --grid-size 64 --resolution 2 --target-sigma 2 --batch-size 4 --lr 3e-4
        --epochs "$EPOCHS" --curriculum-epochs 3 --rollout-ramp-epochs 4 --mirror-prob 0.5 --rotate-deg 5 --shift-m 2
        --val-fold 1 --test-fold 0 --checkpoint-every 1000)
for variant in all no-road no-obstacles no-lane; do
  flag=()
  [ "$variant" = all ] || flag=(--drop "${variant#no-}")
  [ -e "$OUT/$variant/best" ] || "$INFER" train --out "$OUT/$variant" "${flag[@]}" "${RECIPE[@]}"
done
"$INFER" sweep sweeps/channel-ablation.toml --out "$OUT/sweep"
