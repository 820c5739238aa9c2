#!/usr/bin/env bash
# The 5-fold result of the mean-position recipe at 64 x 64 cells of 2 m (`--recipe
# mean-position-64`; the default recipe is the same at 128 x 1 m): one network per held-out
# fold k (validated on fold k+1 mod 5, trained on the other three), each scored on its own
# held-out fold, the predictions pooled over the five folds, and the pool compared track by
# track with constant velocity and the copy solution (100 tracks instead of fold 0's 20), under
# both protocols. Fold 0's network is the committed models/infer-skip-mean-position-kitti-64.
# About 30 minutes of training per fold on 2 cores; an interrupted run continues with the same
# command (--resume). Usage: bash experiments/five-fold.sh  (OUT=... to relocate)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/five-fold}
# INFER=path runs another build (e.g. a copy, while the tree is being rebuilt).
if [ -z "${INFER:-}" ]; then cargo build --release --quiet; INFER=./target/release/infer; fi
mkdir -p "$OUT"
for k in 0 1 2 3 4; do
  if [ "$k" = 0 ]; then
    ckpt=models/infer-skip-mean-position-kitti-64
  else
    run="$OUT/fold-$k"
    if [ -e "$run/last" ]; then "$INFER" train --out "$run" --resume
    else "$INFER" train --out "$run" --recipe mean-position-64 --warmup-steps 15 --test-fold "$k" --val-fold $(((k + 1) % 5)); fi
    ckpt="$run/best"
  fi
  for protocol in paper strict; do
    "$INFER" eval --model "$ckpt" --only-fold "$k" --protocol "$protocol" \
      --save-predictions "$OUT/predictions-$protocol-fold-$k.json" --markdown "$OUT/eval-$protocol-fold-$k.md"
  done
done
for protocol in paper strict; do
  # One predictions file of all five folds (each track is in exactly one fold's file).
  python3 - "$OUT/predictions-$protocol.json" "$OUT"/predictions-"$protocol"-fold-?.json <<'PY'
import json, sys
parts = [json.load(open(p)) for p in sys.argv[2:]]
merged = {"predictor": "infer-skip (5 folds)", "tracks": [t for p in parts for t in p["tracks"]]}
json.dump(merged, open(sys.argv[1], "w"))
PY
  for base in cv frozen; do
    "$INFER" compare "$OUT/predictions-$protocol.json" "$base" --protocol "$protocol" \
      --markdown "$OUT/vs-$base-$protocol.md"
  done
done
