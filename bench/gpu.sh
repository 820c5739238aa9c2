#!/usr/bin/env bash
# The GPU figures (docs/results.md, "Training speed against PyTorch"): on a machine with an
# NVIDIA GPU, burn's CUDA backend against PyTorch CUDA at the bench's two shapes (training
# step and inference, as ratios), then one short training of the default recipe's first network
# on the GPU, timed. Prints every figure; writes nothing but target/ and $OUT (default
# /tmp/infer-gpu).
# Usage: bash bench/gpu.sh [cuda|wgpu]    (PYTHON=... a Python with torch built for CUDA)
set -euo pipefail
cd "$(dirname "$0")/.."
BACKEND=${1:-cuda}
OUT=${OUT:-/tmp/infer-gpu}
PYTHON=${PYTHON:-python3}
case "$BACKEND" in cuda|wgpu) ;; *) echo "bench/gpu.sh: backend must be cuda or wgpu, got '$BACKEND'" >&2; exit 2 ;; esac
command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
cargo build --release --quiet --features "$BACKEND"
INFER=./target/release/infer
"$PYTHON" -c 'import torch; assert torch.cuda.is_available(), "this torch sees no CUDA device"; print("torch", torch.__version__, torch.cuda.get_device_name(0))'
for mode in train infer; do
  INFER_PEER_DEVICE=cuda "$INFER" bench "$mode" --device "$BACKEND" --shapes 256x1,128x4,256x8 \
    --torch "$PYTHON" --torch-script bench/torch_peer.py
done
# The default recipe's first network, one epoch, on the GPU (the CPU's epoch time is in the docs).
mkdir -p "$OUT"
start=$(date +%s)
"$INFER" train --device "$BACKEND" --out "$OUT/train" --seeds 1 --epochs 1 --force
echo "one epoch of the default recipe's first network on $BACKEND: $(( $(date +%s) - start )) s"
