#!/usr/bin/env bash
# Frame rate with three seeds (README, "Frame rate (paper Fig. 5b)"): the three committed seeds
# of the mean-position network trained at 10 Hz with the recipe as it is now
# (models/infer-skip-mean-position-w0-kitti-64*), scored with the baselines on held-out KITTI
# fold 0 resampled to 5, 6, 7.5, 10, 15 and 20 Hz (sweeps/frame-rate.toml -> $OUT/results.md,
# and experiments/results/frame-rate.json, which the demo's report shows). About 3 minutes on
# the 2-core machine (30 cells, --jobs 2).
# Usage: bash experiments/frame-rate.sh   (OUT=... to relocate the sweep)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/frame-rate}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
"$INFER" sweep sweeps/frame-rate.toml --out "$OUT" --jobs 2
mkdir -p experiments/results
cp "$OUT/results.json" experiments/results/frame-rate.json
