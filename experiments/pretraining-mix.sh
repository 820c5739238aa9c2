#!/usr/bin/env bash
# The synthetic pretraining mix: the ten scenario files of scenarios/pretraining/ (grid,
# spider, arterial, roundabout and highway networks, both handednesses, 5 to 20 Hz, LiDAR-like
# rays and oracle sensing), each generated with `infer generate` into $OUT/<name> (a dataset
# already there is resumed, not remade), then `infer data summary` of each: scenes, frames,
# trajectories per filter and the vehicle-frames in runs of >= 3 s that training windows are
# cut from (KITTI has 22,866). Summaries: $OUT/<name>.summary.txt and $OUT/summary.txt; each
# set's motion beside KITTI's (speed, acceleration, yaw rate, headway with their Wasserstein
# distances, docs/results.md "How the mix moves beside KITTI"): $OUT/<name>.motion.txt.
# MIX=pretraining-urban makes the second mix (scenarios/pretraining-urban/: signalled and
# all-way-stop junctions, dense queues, egos that drive) into data/pretraining-urban the same way.
# Usage: bash experiments/pretraining-mix.sh   (MIX=..., OUT=..., JOBS=..., INFER=... to change)
set -euo pipefail
cd "$(dirname "$0")/.."
MIX=${MIX:-pretraining}
OUT=${OUT:-data/$MIX}
JOBS=${JOBS:-2}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
mkdir -p "$OUT"
start=$(date +%s)
for f in "scenarios/$MIX"/*.toml; do
  name=$(basename "$f" .toml)
  "$INFER" generate "$f" --out "$OUT/$name" --jobs "$JOBS"
done
echo "generated in $(( $(date +%s) - start )) s with $JOBS workers"
: > "$OUT/summary.txt"
for f in "scenarios/$MIX"/*.toml; do
  name=$(basename "$f" .toml)
  "$INFER" data summary --data "$OUT/$name" > "$OUT/$name.summary.txt"
  echo "$name: $(tail -n 1 "$OUT/$name.summary.txt")" | tee -a "$OUT/summary.txt"
done
for f in "scenarios/$MIX"/*.toml; do
  name=$(basename "$f" .toml)
  "$INFER" data summary --data "$OUT/$name" --compare kitti > "$OUT/$name.motion.txt"
done
echo "motion beside KITTI: $OUT/<name>.motion.txt"
