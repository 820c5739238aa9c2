#!/usr/bin/env bash
# The committed KITTI checkpoints and every table of their model cards: the best network
# (the mean-position recipe, `infer train`'s default, 128 x 128 cells of 1 m), the same at
# 64 x 64 x 2 m (`--recipe mean-position-64`), the cv-prior network, the paper's network
# trained the way that works here (`--recipe paper-network`) and the official training
# (`--recipe paper`), the last three at 64 x 64 cells of 2 m, validation fold 1,
# fold 0 held out; then each scored on fold 0 under both protocols, compared track by track
# with constant velocity and the copy solution, and diagnosed (per-step curves, rollout strips).
# Training is long on 2 cores (see the model cards for the measured times); a run that is
# interrupted continues with the same command (--resume).
# Usage: bash experiments/network-that-predicts.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/network-that-predicts}
cargo build --release --quiet
INFER=./target/release/infer
train() { # name, flags...
  local name=$1; shift
  if [ -e "$OUT/$name/last" ]; then "$INFER" train --out "$OUT/$name" --resume; else "$INFER" train --out "$OUT/$name" "$@"; fi
}
# The committed mean-position checkpoints of this script were trained before the recipe
# trained every observed step (the -w0- checkpoints' model cards give their commands) and
# before the default recipe became three networks of two epochs.
train mean-position --warmup-steps 15 --seeds 1 --epochs 3
train mean-position-64 --recipe mean-position-64 --warmup-steps 15
train cv-prior --recipe cv-prior
train paper-network --recipe paper-network
train paper --recipe paper --epochs 8 --curriculum-epochs 3
for name in mean-position mean-position-64 cv-prior paper-network paper; do
  ckpt="$OUT/$name/best"
  for protocol in paper strict; do
    "$INFER" eval --model "$ckpt" --only-fold 0 --protocol "$protocol" \
      --markdown "$OUT/$name/eval-$protocol.md"
    for base in cv frozen; do
      "$INFER" compare "$ckpt" "$base" --only-fold 0 --protocol "$protocol" --markdown "$OUT/$name/vs-$base-$protocol.md"
    done
  done
  "$INFER" diagnose "$ckpt" --only-fold 0 --out "$OUT/$name/diagnose"
done
