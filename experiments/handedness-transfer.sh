#!/usr/bin/env bash
# Left- versus right-hand transfer of learned models, three training seeds each: the
# mean-position network trained on KITTI with and without mirror augmentation, and trained on
# synthetic right-hand traffic only (experiments/seeds.sh; the synthetic set comes from
# experiments/pretraining-mix.sh), scored with the baselines on held-out fold 0 of KITTI and of
# a right- and a left-hand synthetic set, each in both handednesses
# (sweeps/handedness-transfer.toml -> $OUT/results.md, its verdicts and transfer matrix).
# About 90 minutes of training on the 2-core machine, then 15 minutes of scoring.
# Usage: bash experiments/handedness-transfer.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/handedness-transfer}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
[ -e data/pretraining/arterial-rht-10hz-oracle/manifest.json ] || bash experiments/pretraining-mix.sh
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh recipe-s1 recipe-s2 no-mirror-s0 no-mirror-s1 no-mirror-s2 \
  synthetic-rht-s0 synthetic-rht-s1 synthetic-rht-s2
"$INFER" sweep sweeps/handedness-transfer.toml --out "$OUT"
