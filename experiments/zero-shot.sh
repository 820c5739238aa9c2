#!/usr/bin/env bash
# Zero-shot from simulation: the mean-position network trained on synthetic right-hand traffic
# only and on the whole synthetic pretraining mix (the committed pretrained networks of
# experiments/pretraining.sh), three training seeds each with the recipe as it is now
# (experiments/seeds.sh's w0- networks; the synthetic sets from experiments/pretraining-mix.sh),
# scored on every KITTI track with the
# baselines (sweeps/zero-shot.toml -> $OUT/results.md, and experiments/results/zero-shot.json,
# which the demo's report shows). Its fold-0 comparison with the KITTI-trained networks is
# experiments/handedness-transfer.sh, which trains the same networks (about 13 minutes each,
# two at a time, when they are not there yet); then about 10 minutes of scoring.
# Usage: bash experiments/zero-shot.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/zero-shot}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
[ -e data/pretraining/arterial-rht-10hz-oracle/manifest.json ] || bash experiments/pretraining-mix.sh
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh w0-synthetic-rht-s0 w0-synthetic-rht-s1 w0-synthetic-rht-s2
"$INFER" sweep sweeps/zero-shot.toml --out "$OUT"
mkdir -p experiments/results
cp "$OUT/results.json" experiments/results/zero-shot.json
