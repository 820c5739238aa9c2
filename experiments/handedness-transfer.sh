#!/usr/bin/env bash
# Left- versus right-hand transfer of learned models, three training seeds each: the
# mean-position network with the recipe as it is now (experiments/seeds.sh's w0- networks: 64 x
# 64 cells of 2 m, two epochs, every observed step trained) trained on KITTI with mirror
# augmentation (the three committed seeds, models/infer-skip-mean-position-w0-kitti-64*), on
# KITTI without it, and on synthetic right-hand traffic only (the set comes from
# experiments/pretraining-mix.sh), scored with the baselines on held-out fold 0 of KITTI and of
# a right- and a left-hand synthetic set, each in both handednesses
# (sweeps/handedness-transfer.toml -> $OUT/results.md, its verdicts and transfer matrix, and
# experiments/results/handedness-transfer.json, which the demo's report shows). Six networks of
# about 13 minutes on one core, two at a time (about 40 minutes), then some minutes of scoring.
# Usage: bash experiments/handedness-transfer.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/handedness-transfer}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
[ -e data/pretraining/arterial-rht-10hz-oracle/manifest.json ] || bash experiments/pretraining-mix.sh
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh w0-no-mirror-s0 w0-no-mirror-s1 w0-no-mirror-s2 \
  w0-synthetic-rht-s0 w0-synthetic-rht-s1 w0-synthetic-rht-s2
"$INFER" sweep sweeps/handedness-transfer.toml --out "$OUT"
mkdir -p experiments/results
cp "$OUT/results.json" experiments/results/handedness-transfer.json
