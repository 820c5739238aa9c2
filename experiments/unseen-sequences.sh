#!/usr/bin/env bash
# Unseen sequences: the mean-position network trained with folds by sequence (three training
# seeds, experiments/seeds.sh) against the baselines on held-out fold 0 of that split
# (sweeps/unseen-sequences.toml -> $OUT/results.md). About 35 minutes on the 2-core machine.
# Usage: bash experiments/unseen-sequences.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/unseen-sequences}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh sequences-s0 sequences-s1 sequences-s2
"$INFER" sweep sweeps/unseen-sequences.toml --out "$OUT"
