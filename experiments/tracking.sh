#!/usr/bin/env bash
# Tracking by prediction (paper Table V) with the committed networks beside the baselines, on
# the networks' held-out KITTI fold 0 (paper filter): association with KITTI's recorded
# det_02_pointrcnn detections and with detections made from the labels (0.3 m of noise),
# online (strict protocol) over the next 1 s and with the paper protocol over the next 2 s.
# Constant velocity runs beside every model. Tables: $OUT/*.txt; reports: $OUT/*.json.
# Usage: bash experiments/tracking.sh   (INFER=path/to/infer to use another binary)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/tracking}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
mkdir -p "$OUT"
# The three-network ensemble (128 x 128, each network with its mirror image, blended with cv;
# the best model before the seven-network one) takes about 10 minutes a run on 2 cores; the
# others seconds.
for model in ctrv markov frozen models/infer-skip-mean-position-kitti-64 models/infer-skip-paper-network-kitti-64 \
  models/infer-skip-mean-position-w0-ensemble-kitti-128; do
  name=$(basename "$model")
  for det in recorded labels; do
    "$INFER" track --model "$model" --only-fold 0 --detections "$det" \
      --json "$OUT/$name-$det-strict-1s.json" | tee "$OUT/$name-$det-strict-1s.txt"
    "$INFER" track --model "$model" --only-fold 0 --detections "$det" --protocol paper --horizon-s 2 \
      --json "$OUT/$name-$det-paper-2s.json" | tee "$OUT/$name-$det-paper-2s.txt"
  done
done
