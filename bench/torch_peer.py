"""The PyTorch peer of `infer bench train|infer` on any torch device.

Runs the reference network of `../shared/bench/infer_skip_torch.py` (imported from there, so the
layout is the one the CPU figures use) the same way: random inputs, a SEQ-frame truncated-BPTT
window, forward + backward + clipping + Adam for `train`, forward only for `infer`, five
iterations, the median after the first printed as `ms_per_frame_sample=`. On CUDA every
iteration ends with a synchronisation, as burn's figure ends by reading the weights back.

Usage: INFER_PEER_DEVICE=cuda python bench/torch_peer.py HW BATCH SEQ [train|infer]
(`infer bench train --torch PYTHON --torch-script bench/torch_peer.py` passes the arguments.)
INFER_PEER_REFERENCE names the reference file if it is not at ../shared/bench/.
"""
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn as nn


def reference():
    default = Path(__file__).resolve().parent.parent.parent / "shared" / "bench" / "infer_skip_torch.py"
    path = Path(os.environ.get("INFER_PEER_REFERENCE", default))
    if not path.is_file():
        sys.exit(f"torch_peer.py: the reference network {path} does not exist (set INFER_PEER_REFERENCE)")
    spec = importlib.util.spec_from_file_location("infer_skip_torch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.InferSkip


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    hw, batch, seq = map(int, sys.argv[1:4])
    mode = sys.argv[4] if len(sys.argv) > 4 else "train"
    if mode not in ("train", "infer"):
        sys.exit(f"torch_peer.py: mode must be train or infer, got {mode!r}")
    device = torch.device(os.environ.get("INFER_PEER_DEVICE", "cpu"))
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    torch.manual_seed(0)
    model = reference()().to(device)
    opt = torch.optim.Adam(model.parameters(), 1e-4)

    def zeros(ch, r):
        z = torch.zeros(batch, ch, hw // r, hw // r, device=device)
        return (z, z.clone())

    times = []
    for it in range(5):
        sync()
        start = time.perf_counter()
        st = [zeros(64, 8), zeros(16, 2), zeros(32, 4)]
        if mode == "train":
            loss = 0
            for _ in range(seq):
                x = torch.rand(batch, 5, hw, hw, device=device)
                y = torch.rand(batch, 1, hw, hw, device=device)
                out, st = model(x, st)
                loss = loss + ((out - y) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
        else:
            with torch.no_grad():
                for _ in range(seq):
                    out, st = model(torch.rand(batch, 5, hw, hw, device=device), st)
        sync()
        ms = (time.perf_counter() - start) * 1000 / (seq * batch)
        times.append(ms)
        print(f"torch {torch.__version__} {device} {mode} hw={hw} batch={batch} seq={seq} iter {it}: {ms:.2f} ms per frame-sample")
    print(f"ms_per_frame_sample={statistics.median(times[1:]):.3f}")


if __name__ == "__main__":
    main()
