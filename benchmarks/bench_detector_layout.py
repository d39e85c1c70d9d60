"""Channels-last vs contiguous convolutions for the quick preset's RT-DETR on CPU, side by side.

    python benchmarks/bench_detector_layout.py --threads 2

Times one bf16 training step (batch 16, synthetic labels; forward with loss, backward, AdamW)
and inference (batch 32, model only) at 224 px with both memory layouts, in one run, on random
inputs (the cost does not depend on the pixels). ``cogrnav.perception.detr.fast_layout`` is what
training, evaluation and export use.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from detector_batch import synthetic_batch, train_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=6)
    ap.add_argument("--no-bf16", action="store_true", help="float32 instead of bf16 autocast")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.detr import build_detr

    cfg = PerceptionConfig.preset("quick").detr
    cats = [f"c{i}" for i in range(22)]
    amp = not args.no_bf16
    g = torch.Generator().manual_seed(0)
    rows = []
    for layout in (torch.contiguous_format, torch.channels_last):
        torch.manual_seed(0)
        m = build_detr(cfg, cats).train().to(memory_format=layout)
        opt = torch.optim.AdamW(m.parameters(), lr=1e-4, foreach=True)
        x, labels = synthetic_batch(g, layout=layout)
        fwd, step = [], []
        for _ in range(args.repeats):
            f, b, o = train_step(m, opt, x, labels, amp)
            fwd.append(f)
            step.append(f + b + o)
        m.eval()
        xi = torch.randn(32, 3, 224, 224, generator=g).contiguous(memory_format=layout)
        inf = []
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                m(pixel_values=xi)
                inf.append((time.perf_counter() - t0) / 32)
        k = max(1, args.repeats // 3) if args.repeats > 1 else 0  # drop warm-up repeats
        rows.append(
            (str(layout).split(".")[-1], np.mean(step[k:]), np.mean(fwd[k:]), np.mean(inf[k:]))
        )
    print(f"RT-DETR (quick), 224 px, {'bf16' if amp else 'fp32'}, {args.threads} threads")
    print("| layout | train step (batch 16) | its forward + loss | inference per view |")
    print("|---|---:|---:|---:|")
    for name, st, fw, inf in rows:
        print(f"| {name} | {st:.3f} s | {fw:.3f} s | {inf * 1e3:.1f} ms |")
    (_, s0, f0, i0), (_, s1, f1, i1) = rows
    print(
        f"channels_last speed-up: step {s0 / s1:.2f}x, forward {f0 / f1:.2f}x, inference {i0 / i1:.2f}x"
    )


if __name__ == "__main__":
    main()
