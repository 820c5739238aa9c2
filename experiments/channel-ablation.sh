#!/usr/bin/env bash
# The paper's channel ablation (Table IV) as the paper ran it: one mean-position network per
# input set (all channels; without road; without obstacles; without lane; without the other
# vehicles), three training seeds each, with the recipe as it is now (experiments/seeds.sh, its
# w0- networks: 64 x 64 cells of 2 m, two epochs, every observed step trained), scored with the
# baselines on held-out KITTI fold 0, on the sequences with a map and on every track
# (sweeps/channel-ablation.toml -> $OUT/results.md, and experiments/results/channel-ablation.json,
# which the demo's report shows). KITTI's lane layer is empty, so "without lane" reads what
# "all" reads: three more seeds of it with one input channel fewer, a measure of run-to-run
# variation. The three seeds of "all" are committed (models/infer-skip-mean-position-w0-kitti-64,
# -seed1, -seed2; `seeds.sh w0-recipe-sN` remakes them); the other twelve networks take about
# 13 minutes each, two at a time on the 2-core machine: about 80 minutes.
# Usage: bash experiments/channel-ablation.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/channel-ablation}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
names=()
for set in recipe no-road no-obstacles no-vehicles no-lane; do
  for seed in 0 1 2; do [ "$set" = recipe ] || names+=("w0-$set-s$seed"); done
done
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh "${names[@]}"
"$INFER" sweep sweeps/channel-ablation.toml --out "$OUT"
mkdir -p experiments/results
cp "$OUT/results.json" experiments/results/channel-ablation.json
