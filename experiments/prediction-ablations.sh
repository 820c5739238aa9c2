#!/usr/bin/env bash
# Which changes make an INFER-Skip network predict: quick runs on the KITTI folds (64 x 64 cells
# of 2 m, the 59 scored training tracks, one window each, 3 epochs of rollout from the start), each
# scored on held-out fold 0 against constant velocity and the copy solution with the paired
# comparison of `infer compare`. Rows: the cv-prior recipe; without its prior (the paper's five
# channels, logits, cross-entropy, clean-peak feedback); with the prior as input channels only
# (no log-prior on the output); without the constant-turn-rate channel; with a broader
# log-prior (gain 0.25); with the resize-convolution decoder (nearest-neighbour doubling then a
# 3x3 convolution, aligned with the input grid), with and without the residual; with the
# soft-argmax position (the spatial softmax's mean, trained by its distance to the truth), with
# the residual and, on the resize decoder at lr 1e-3, without it. The committed checkpoints' runs are in
# experiments/network-that-predicts.sh. About 4 minutes a row on 2 cores (80 s an epoch).
# Usage: bash experiments/prediction-ablations.sh  (ROWS="cv-prior no-prior" to run a subset)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/prediction-ablations}
EPOCHS=${EPOCHS:-3}
ROWS=${ROWS:-"cv-prior no-prior channels-only no-turn-channel broad-residual nearest-conv channels-only-nearest-conv soft-argmax channels-only-soft-argmax"}
cargo build --release --quiet
INFER=${INFER:-./target/release/infer}
QUICK=(--recipe cv-prior --train-filter paper --window-stride-s 0 --epochs "$EPOCHS" --curriculum-epochs 0 --checkpoint-every 1000)
for row in $ROWS; do
  case $row in
    cv-prior) flags=() ;;
    no-prior) flags=(--prior false) ;;
    channels-only) flags=(--prior-gain 0) ;;
    no-turn-channel) flags=(--turn-channel false) ;;
    broad-residual) flags=(--prior-gain 0.25) ;;
    nearest-conv) flags=(--upsampling nearest-conv) ;;
    channels-only-nearest-conv) flags=(--prior-gain 0 --upsampling nearest-conv) ;;
    soft-argmax) flags=(--position mean) ;;
    channels-only-soft-argmax) flags=(--position mean --prior-gain 0 --upsampling nearest-conv --lr 1e-3) ;;
    *) echo "unknown row $row" >&2; exit 2 ;;
  esac
  [ -e "$OUT/$row/best" ] || "$INFER" train --out "$OUT/$row" "${QUICK[@]}" "${flags[@]}"
  for base in cv frozen; do
    "$INFER" compare "$OUT/$row/best" "$base" --only-fold 0 --markdown "$OUT/$row/vs-$base.md"
  done
done
