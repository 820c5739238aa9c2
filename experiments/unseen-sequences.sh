#!/usr/bin/env bash
# Unseen sequences: the mean-position network trained with folds by sequence (three training
# seeds, the w0- networks of experiments/seeds.sh: every observed step trained) against the
# baselines on held-out fold 0 of that split (sweeps/unseen-sequences.toml -> $OUT/results.md,
# and experiments/results/unseen-sequences.json, which the demo's report shows). About 30
# minutes on the 2-core machine (two networks at a time, then the third).
# Usage: bash experiments/unseen-sequences.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/unseen-sequences}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh w0-sequences-s0 w0-sequences-s1 w0-sequences-s2
"$INFER" sweep sweeps/unseen-sequences.toml --out "$OUT"
mkdir -p experiments/results
cp "$OUT/results.json" experiments/results/unseen-sequences.json
