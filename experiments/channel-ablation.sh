#!/usr/bin/env bash
# The paper's channel ablation (Table IV) as the paper ran it: one mean-position network
# trained per input set (all channels; without road; without obstacles), three training seeds
# each (experiments/seeds.sh; seed 0 of "all" is the committed checkpoint), scored with the
# baselines on held-out KITTI fold 0, on the sequences with a map and on every track
# (sweeps/channel-ablation.toml -> $OUT/results.md). About an hour of training on the 2-core
# machine (estimated from the other networks of experiments/seeds.sh: not run to the end yet). Usage: bash experiments/channel-ablation.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/channel-ablation}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh recipe-s1 recipe-s2 no-road-s0 no-road-s1 no-road-s2 \
  no-obstacles-s0 no-obstacles-s1 no-obstacles-s2
"$INFER" sweep sweeps/channel-ablation.toml --out "$OUT"
