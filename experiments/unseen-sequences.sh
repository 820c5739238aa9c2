#!/usr/bin/env bash
# Unseen sequences: the mean-position network trained with folds by sequence on the clean split
# (three training seeds: the benchmark's outer fold 0, experiments/benchmark/sequences/fold-0,
# which experiments/benchmark.sh trains) against the baselines on held-out fold 0 of that split
# (sweeps/unseen-sequences.toml -> $OUT/results.md, and experiments/results/unseen-sequences.json,
# which the demo's report shows). Scoring only: about a minute on the 2-core machine.
# Usage: bash experiments/unseen-sequences.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/unseen-sequences}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
"$INFER" sweep sweeps/unseen-sequences.toml --out "$OUT"
mkdir -p experiments/results
cp "$OUT/results.json" experiments/results/unseen-sequences.json
