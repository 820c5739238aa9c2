#!/usr/bin/env bash
# The trained networks behind the multi-seed experiments (README, "The paper's experiments"):
# the mean-position recipe at 64 x 64 cells of 2 m (`--recipe mean-position-64`, two epochs:
# the epoch-1 model was the best on validation in every run of it so far), three training
# seeds per variant, fold 0 held out and fold 1 validating as for every committed network.
# Seed 0 of the recipe itself is the committed models/infer-skip-mean-position-kitti-64 (with
# today's recipe, w0-recipe-s0: models/infer-skip-mean-position-w0-kitti-64).
#   recipe-s{1,2}           the recipe, seeds 1 and 2
#   no-mirror-s{0,1,2}      without mirror augmentation (right-hand traffic only)
#   sequences-s{0,1,2}      --split sequences: folds by sequence, so fold 0 is unseen streets
#   no-{road,obstacles,vehicles,lane}-s{0,1,2}  one network per input set (the paper's Table
#                           IV; KITTI's lane layer is empty, so no-lane reads what "all" reads)
#   synthetic-rht-s{0,1,2}  synthetic right-hand traffic only (the mix's arterial-rht-10hz-oracle,
#                           24,658 training vehicle-frames, KITTI has 22,797), no mirroring: made
#                           by `bash experiments/pretraining-mix.sh` first
#   pretrain-s{0,1,2}       the synthetic pretraining mix (experiments/pretraining-mix.sh): all
#                           ten sets, one epoch (111k vehicle-frames, 4.9x KITTI), validated on
#                           fold 1 of arterial-rht-10hz-oracle (--data; the other nine --mix)
#   kitti-F-s{0,1,2}        KITTI only on a share F of its training vehicles (0.5, 0.25, 0.1;
#                           --train-fraction, nested subsets seeded by the fold seed, so the same
#                           vehicles in both arms), four epochs (100% is recipe-sN)
#   finetune-F-s{0,1,2}     pretrain-sN fine-tuned on the same share F of KITTI (1, 0.5, 0.25,
#                           0.1): two epochs at 100%, four below, as the KITTI-only arm; w0- ones
#                           start from the committed models/infer-skip-mean-position-w0-
#                           pretrain-mix-64-seedN where it is there
#   w0-NAME                 any of the above with the recipe as it is now: every observed step
#                           trained (no --warmup-steps 15), recipe-s0 included (w0-recipe-s0)
# About 13 minutes per network (two epochs of 6-7 minutes on one core; the warm-up-15 ones 4-10);
# JOBS=2 (the default) runs two at once on the 2-core machine. A killed
# run resumes where its last checkpoint left it.
# The sweeps under sweeps/ read the networks from out/seeds (OUT=... only for your own sweeps).
# Usage: bash experiments/seeds.sh [NAME ...]   (default: every network above)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/seeds}
JOBS=${JOBS:-2}
INFER=${INFER:-./target/release/infer}  # INFER_BUILT=1: do not build it first
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
mkdir -p "$OUT"
# Two epochs unless a network's flags say otherwise (clap takes --epochs once).
RECIPE=(--recipe mean-position-64 --checkpoint-every 50)
MIX=${MIX:-data/pretraining}

# Epochs on a share of KITTI: two on all of it (as the recipe), four on a half or less, so
# the small shares still take a few hundred steps (the best epoch on validation is kept).
epochs() { if [ "$1" = 1 ]; then echo 2; else echo 4; fi; }

flags() {
  local name=$1 seed=${1##*-s}
  echo "--seed $seed"
  # Without the w0- prefix, --warmup-steps 15: the recipe as it was when the README's older
  # tables were made (it now trains every observed step), so they are what this reproduces.
  case "$name" in
    w0-*) name=${name#w0-} ;;
    *) echo "--warmup-steps 15" ;;
  esac
  case "$name" in
    recipe-s0) [ "$1" != "$name" ] || { echo "recipe-s0 is the committed checkpoint (w0-recipe-s0: the current recipe)" >&2; return 1; } ;;
    recipe-s*) ;;
    no-mirror-s*) echo "--mirror-prob 0" ;;
    sequences-s*) echo "--split sequences" ;;
    no-road-s*) echo "--drop road" ;;
    no-obstacles-s*) echo "--drop obstacles" ;;
    no-vehicles-s*) echo "--drop vehicles" ;;
    no-lane-s*) echo "--drop lane" ;;
    synthetic-rht-s*) echo "--data data/pretraining/arterial-rht-10hz-oracle --mirror-prob 0" ;;
    pretrain-s*)
      echo "--epochs 1 --data $MIX/arterial-rht-10hz-oracle"
      for d in "$MIX"/*/; do
        d=${d%/}
        [ "$(basename "$d")" = arterial-rht-10hz-oracle ] || echo "--mix $d"
      done ;;
    kitti-*-s*) share=${name#kitti-}; share=${share%-s*}; echo "--train-fraction $share --epochs $(epochs "$share")" ;;
    finetune-*-s*)
      share=${name#finetune-}; share=${share%-s*}
      # The committed pretrained network of that seed where there is one, else this run's.
      local seed=${name##*-s} init
      init=models/infer-skip-mean-position-w0-pretrain-mix-64-seed$seed
      if [ "$1" = "$name" ] || [ ! -e "$init/model.bpk" ]; then
        local pre=pretrain-s$seed
        [ "$1" = "$name" ] || pre=w0-$pre
        init=$OUT/$pre/best
      fi
      echo "--init $init --train-fraction $share --epochs $(epochs "$share")" ;;
    *) echo "unknown network $name" >&2; return 1 ;;
  esac
}

train() {
  local name=$1 extra
  [ -e "$OUT/$name.done" ] && return 0
  extra=$(flags "$name")
  local resume=() init
  [ -e "$OUT/$name/last" ] && resume=(--resume)
  grep -q -- --epochs <<<"$extra" || extra+=" --epochs 2"
  init=$(sed -n 's/.*--init \([^ ]*\).*/\1/p' <<<"$extra")
  if [ -n "$init" ] && [ ! -e "$init" ]; then
    echo "$name needs $init: train ${init#"$OUT/"} first" >&2
    return 1
  fi
  # shellcheck disable=SC2086
  if "$INFER" train --out "$OUT/$name" "${RECIPE[@]}" $extra "${resume[@]}" >"$OUT/$name.log" 2>&1; then
    touch "$OUT/$name.done"
  else
    echo "$name failed: $OUT/$name.log" >&2
    return 1
  fi
}

if [ $# -gt 0 ]; then names=("$@"); else
  names=(recipe-s1 recipe-s2 no-mirror-s0 no-mirror-s1 no-mirror-s2
         sequences-s0 sequences-s1 sequences-s2
         synthetic-rht-s0 synthetic-rht-s1 synthetic-rht-s2
         no-road-s0 no-road-s1 no-road-s2 no-obstacles-s0 no-obstacles-s1 no-obstacles-s2)
fi
for name in "${names[@]}"; do flags "$name" >/dev/null; done
# One failed network does not stop the others; the exit status says whether any failed.
running=0 failed=0
for name in "${names[@]}"; do
  if [ "$running" -ge "$JOBS" ]; then wait -n || failed=1; running=$((running - 1)); fi
  train "$name" &
  running=$((running + 1))
done
while [ "$running" -gt 0 ]; do wait -n || failed=1; running=$((running - 1)); done
exit "$failed"
