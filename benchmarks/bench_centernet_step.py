"""Channels-last vs contiguous layout for the CenterNet's training step on CPU, side by side.

    python benchmarks/bench_centernet_step.py --threads 2

Times the step of ``cogrnav.perception.centers.pretrain_centers`` (the quick CenterNet's:
ResNet-18 + neck + heatmap/size/offset heads, batch 16 at 224 px, bf16 autocast, focal +
size L1 loss, backward, AdamW) with both memory layouts, in one run, on random pixels and a
synthetic heatmap target (the cost does not depend on them).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=8)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--size", type=int, default=224)
    ap.add_argument("--no-bf16", action="store_true", help="float32 instead of bf16 autocast")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from cogrnav.perception.centers import STRIDE, CenterHead, focal_heat_loss
    from cogrnav.perception.resnet import ResNet18

    C, B, S = 22, args.batch, args.size
    G = S // STRIDE
    amp = not args.no_bf16
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(B, 3, S, S, generator=g)
    target = (torch.rand(B, C, G, G, generator=g) > 0.995).float()
    rows = []
    for layout in (torch.contiguous_format, torch.channels_last):
        torch.manual_seed(0)
        model = ResNet18(num_classes=C).train().to(memory_format=layout)
        head = CenterHead(C, offset=True).train().to(memory_format=layout)
        params = list(model.parameters()) + list(head.parameters())
        opt = torch.optim.AdamW(params, lr=1e-3, weight_decay=1e-4, foreach=True)
        x = x0.contiguous(memory_format=layout)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
                c2 = model.layer2_features(x)
                c3 = model.layer3(c2)
                p = head.neck(c2, c3, model.layer4(c3))
                heat, size, off = head.heads(p)
            loss = focal_heat_loss(heat, target) + 0.1 * F.l1_loss(size.float(), size.float() * 0)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - t0)
        k = max(1, args.repeats // 4)  # drop warm-up steps
        rows.append((str(layout).split(".")[-1], float(np.mean(times[k:]))))
    print(
        f"CenterNet step, batch {B} at {S} px, {'bf16' if amp else 'fp32'}, {args.threads} threads"
    )
    print("| layout | train step | views/s |")
    print("|---|---:|---:|")
    for name, t in rows:
        print(f"| {name} | {t:.3f} s | {B / t:.1f} |")
    print(f"channels_last / contiguous step time: {rows[1][1] / rows[0][1]:.2f}")


if __name__ == "__main__":
    main()
