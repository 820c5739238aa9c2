#!/usr/bin/env bash
# The benchmark (docs/benchmark.md): nested cross-validation of the mean-position recipe at
# 64 x 64 (three seeds per outer fold, both split kinds) against every baseline. Networks are
# kept in experiments/benchmark/<split>/fold-<k>/seed-<s>/ (split.json, best/, last/); finished
# ones are reused, an unfinished one resumes exactly, and the results are written to
# experiments/results/benchmark.json (shown first in the demo's report) and .md beside it.
# About 50 minutes per pair of networks on the 2-core machine (3 epochs); `--no-train` scores
# only what is finished (the baselines on every fold, in seconds).
# Usage: bash experiments/benchmark.sh [--no-train]   (JOBS=..., INFER=... to change)
set -euo pipefail
cd "$(dirname "$0")/.."
INFER=${INFER:-./target/release/infer}
[ -n "${INFER_BUILT:-}" ] || cargo build --release --quiet
"$INFER" benchmark --recipe mean-position-64 --seeds 3 --splits sequences,trajectories --jobs "${JOBS:-2}" \
  --out experiments/benchmark --results experiments/results/benchmark.json "$@"
