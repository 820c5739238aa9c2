#!/usr/bin/env bash
# Does synthetic pretraining pay (issue "Clearly ahead of constant velocity")? The offset-head
# recipe pretrained on the urban mix, then fine-tuned on a share of KITTI's training vehicles
# by the benchmark's nested cross-validation, against the same recipe trained on KITTI alone at
# the same share, paired by track and by seed:
#   1. the urban mix (scenarios/pretraining-urban/, 285k training vehicle-frames, 12.5x KITTI),
#      made by experiments/pretraining-mix.sh if it is not there;
#   2. one epoch on the whole mix per seed 0-2 (experiments/pretraining-urban/seed-N), validated
#      on fold 1 of the right-hand signalled arterial (fold 0 of it held out; no KITTI seen);
#   3. per share F of SHARES (default "0.1 0.25 1"), on the sequence split (every window of a
#      held-out sequence held out): `infer benchmark --train-fraction F` from scratch into
#      experiments/pretraining-urban/kitti-F, then the same with `--init
#      experiments/pretraining-urban/seed-{seed}/best` into experiments/pretraining-urban/pretrained-F,
#      set against the first (`--against`). Both arms train the same epochs: 3 at 100% (the
#      recipe's), 6 below, so the small shares still take a few hundred steps.
# Results: experiments/pretraining-urban/results/{kitti,pretrained}-F.{json,md}; the
# pretrained file's tables hold `network - network of ...kitti-F.json`, the answer. Every run
# folder is committed as it finishes (an unfinished one whole, `git add -f`), so the next
# machine resumes it.
# Every step resumes where it stopped (a killed pretraining from its last checkpoint, a
# benchmark from its finished and started networks), so the script may be run again until it
# is through. Cost on the 2-core machine: a pretraining epoch (4,618 windows, 1,155 batches)
# about 50 minutes per seed with two seeds at a time; a share's two benchmarks 15 networks each
# (at 100% about 10 minutes a network, two at a time).
# Usage: bash experiments/pretraining-urban.sh   (SHARES=..., JOBS=..., INFER=... to change)
set -euo pipefail
cd "$(dirname "$0")/.."
INFER=${INFER:-./target/release/infer}
JOBS=${JOBS:-2}
SHARES=${SHARES:-0.1 0.25 1}
MIX=data/pretraining-urban
PRE=experiments/pretraining-urban
LOGS=${LOGS:-out/pretraining-urban}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
[ -e "$MIX/spider-rht-signals-10hz-oracle/manifest.json" ] ||
  MIX=pretraining-urban INFER_BUILT=1 INFER="$INFER" JOBS="$JOBS" bash experiments/pretraining-mix.sh
mixes=()
for d in "$MIX"/*/; do
  d=${d%/}
  [ "$(basename "$d")" = arterial-rht-signals-10hz-oracle ] || mixes+=(--mix "$d")
done
pretrain() {
  local seed=$1 run=$PRE/seed-$1 more=("${mixes[@]}")
  if [ -e "$run/best/config.json" ] && [ -e "$run/done" ]; then return 0; fi
  # A resumed run takes its mixed sets from its config.json (naming them again is refused).
  [ -e "$run/last/config.json" ] && more=(--resume)
  "$INFER" train --recipe offset-head-64 --seed "$seed" --epochs 1 --checkpoint-every 50 \
    --data "$MIX/arterial-rht-signals-10hz-oracle" "${more[@]}" --out "$run" \
    > "$LOGS/pretrain-seed-$seed.log" 2>&1 && touch "$run/done"
}
mkdir -p "$LOGS" "$PRE/results"
pids=()
for seed in 0 1 2; do
  pretrain "$seed" & pids+=($!)
  # JOBS pretrainings at once.
  if [ "${#pids[@]}" -ge "$JOBS" ]; then wait "${pids[0]}"; pids=("${pids[@]:1}"); fi
done
for p in "${pids[@]}"; do wait "$p"; done
for seed in 0 1 2; do [ -e "$PRE/seed-$seed/done" ] || { echo "pretraining seed $seed failed: $LOGS/pretrain-seed-$seed.log" >&2; exit 1; }; done
for share in $SHARES; do
  epochs=6
  [ "$share" = 1 ] && epochs=3
  common=(--recipe offset-head-64 --seeds 3 --splits sequences --jobs "$JOBS" --train-fraction "$share" --epochs "$epochs")
  kitti=$PRE/results/kitti-$share.json
  "$INFER" benchmark "${common[@]}" --out "$PRE/kitti-$share" --results "$kitti"
  "$INFER" benchmark "${common[@]}" --init "$PRE/seed-{seed}/best" --out "$PRE/pretrained-$share" \
    --results "$PRE/results/pretrained-$share.json" --against "$kitti"
done
