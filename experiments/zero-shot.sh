#!/usr/bin/env bash
# Zero-shot from simulation: the mean-position network trained on synthetic right-hand traffic
# only (three training seeds, experiments/seeds.sh; the synthetic set from
# experiments/pretraining-mix.sh), scored on every KITTI track with the baselines
# (sweeps/zero-shot.toml -> $OUT/results.md). Its fold-0 comparison with the KITTI-trained
# networks is experiments/handedness-transfer.sh. About 30 minutes of training on the 2-core
# machine when the networks are not there yet, then about 10 minutes of scoring.
# Usage: bash experiments/zero-shot.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/zero-shot}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
[ -e data/pretraining/arterial-rht-10hz-oracle/manifest.json ] || bash experiments/pretraining-mix.sh
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh synthetic-rht-s0 synthetic-rht-s1 synthetic-rht-s2
"$INFER" sweep sweeps/zero-shot.toml --out "$OUT"
