#!/usr/bin/env bash
# Synthetic pretraining and the KITTI learning curve, with the recipe as it is now (the
# mean-position network at 64 x 64 cells of 2 m, every observed step trained; the w0- networks
# of experiments/seeds.sh), three training seeds per arm and share:
#   1. the pretraining mix (experiments/pretraining-mix.sh: ten synthetic sets, 111k training
#      vehicle-frames, 4.9x KITTI), if it is not there;
#   2. one epoch on the whole mix per seed (w0-pretrain-s{0,1,2}, 42-53 minutes each on the
#      2-core machine beside another training), validated on fold 1 of the right-hand arterial
#      set (committed: models/infer-skip-mean-position-w0-pretrain-mix-64-seed{0,1,2});
#   3. at 100%, 50%, 25% and 10% of the KITTI training vehicles (`--train-fraction`: nested
#      subsets seeded by the fold seed, so both arms and every seed see the same vehicles): the
#      network fine-tuned from pretrained seed N (`--init`, w0-finetune-F-sN) and the network trained
#      on KITTI alone (w0-kitti-F-sN; at 100% the three committed seeds,
#      models/infer-skip-mean-position-w0-kitti-64*), two epochs at 100%, four below;
#   4. `infer sweep sweeps/pretraining.toml`: every network with the baselines on held-out KITTI
#      fold 0, each fine-tune paired with KITTI alone at its share -> $OUT/results.md, and
#      experiments/results/pretraining.json, which the demo's report shows.
# Two networks at a time on the 2-core machine: the pretrainings about 2.5 hours (skipped while
# the committed ones are there), the 21 fine-tunes and KITTI-only runs about 105 minutes, the
# sweep under 5 minutes; a killed run resumes from its last checkpoint, so the script may be
# run again until it is through.
# Usage: bash experiments/pretraining.sh   (OUT=... to relocate the sweep)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-out/pretraining}
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
[ -e data/pretraining/spider-rht-5-20hz-rays/manifest.json ] || INFER_BUILT=1 INFER="$INFER" bash experiments/pretraining-mix.sh
seeds() { OUT=out/seeds INFER_BUILT=1 INFER="$INFER" bash experiments/seeds.sh "$@"; }
# The pretrained networks are committed (models/infer-skip-mean-position-w0-pretrain-mix-64-seedN)
# and the fine-tunes start from them; `bash experiments/seeds.sh w0-pretrain-sN` trains one again
# into out/seeds (the fine-tunes read it there only where the committed one is absent).
for s in 0 1 2; do
  [ -e "models/infer-skip-mean-position-w0-pretrain-mix-64-seed$s/model.bpk" ] || seeds "w0-pretrain-s$s"
done
names=()
for s in 0 1 2; do
  for share in 1 0.5 0.25 0.1; do
    names+=("w0-finetune-$share-s$s")
    [ "$share" = 1 ] || names+=("w0-kitti-$share-s$s")
  done
done
seeds "${names[@]}"
"$INFER" sweep sweeps/pretraining.toml --out "$OUT"
mkdir -p experiments/results
cp "$OUT/results.json" experiments/results/pretraining.json
