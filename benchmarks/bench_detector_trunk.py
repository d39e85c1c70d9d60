"""RT-DETR training step with the whole backbone trained vs a frozen, cached trunk, side by side.

    python benchmarks/bench_detector_trunk.py --threads 2
    python benchmarks/bench_detector_trunk.py --threads 2 --frozen 0 --levels 234 1234
    python benchmarks/bench_detector_trunk.py --threads 2 --frozen 0 --dense

``--dense`` adds a row with the training-only one-to-many loss on the encoder tokens
(``DetrTrainConfig.dense_aux``, ``cogrnav.perception.dense``) on top of the whole-backbone step.

``--levels`` adds, for the whole-backbone setting, one row per set of ResNet-18 stages fed to
the encoder (``DetrTrainConfig.levels``; ``1234`` adds the stride-4 map).

Times one training step of the quick preset's RT-DETR (batch 16 at 224 px, bf16 autocast where
the CPU has it, synthetic labels; forward with loss, backward, AdamW) for each
``DetrTrainConfig.frozen_stages`` value, in one run, on random inputs (the cost does not depend
on the pixels). ``frozen_stages = 0`` decodes nothing either, so the ratios are the model's
alone; real training with 0 also decodes and resizes 16 JPEGs a step, which a cached trunk
does not.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch
from detector_batch import synthetic_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=6, help="timed steps per setting (1 warm-up)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds over the settings")
    ap.add_argument("--frozen", type=int, nargs="+", default=[0, 2, 3, 4])
    ap.add_argument("--levels", nargs="+", default=["234"], help="stage sets, e.g. 234 1234")
    ap.add_argument("--dense", action="store_true", help="add a row with the dense aux loss")
    ap.add_argument("--no-bf16", action="store_true", help="float32 instead of bf16 autocast")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.dense import dense_loss
    from cogrnav.perception.detr import (
        build_detr,
        fast_layout,
        forward_cached,
        trunk_prefix,
    )

    base = PerceptionConfig.preset("quick").detr
    cats = [f"c{i}" for i in range(22)]
    amp = not args.no_bf16
    g = torch.Generator().manual_seed(0)
    x, labels = synthetic_batch(g)
    setups: dict[str, tuple] = {}
    runs = [(k, "234") for k in args.frozen if k] + [
        (0, lv) for lv in args.levels if 0 in args.frozen
    ]
    runs.sort(key=lambda r: (r[0] != 0, r[1] != "234"))
    dense_of: dict[str, bool] = {}
    if args.dense and 0 in args.frozen:
        runs.append((0, "234+dense"))
    for k, lv in runs:
        dense = lv.endswith("+dense")
        lv = lv.removesuffix("+dense")
        cfg = dataclasses.replace(base, frozen_stages=k, levels=tuple(int(c) for c in lv))
        torch.manual_seed(0)
        m = fast_layout(build_detr(cfg, cats).train())
        if k:
            net = m.model.backbone.model
            for mod in [net.embedder, *net.encoder.stages[:k]]:
                mod.requires_grad_(False)
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
                levels = [f.float().contiguous(memory_format=torch.channels_last)
                          for f in trunk_prefix(m, x, k)]  # fmt: skip
        else:
            levels = []
        opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], foreach=True)
        name = f"{k} / {lv}" + (" + dense" if dense else "")
        setups[name] = (m, opt, levels, k)
        dense_of[name] = dense
    times: dict[str, list[float]] = {name: [] for name in setups}
    for _ in range(args.rounds):
        for name, (m, opt, levels, k) in setups.items():
            for r in range(args.repeats + 1):
                t0 = time.perf_counter()
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
                    out = (
                        forward_cached(m, levels, k, labels)
                        if k
                        else m(pixel_values=x, labels=labels)
                    )
                loss = out.loss
                if dense_of[name]:
                    shapes = [tuple(t.shape[-2:]) for t in out.encoder_last_hidden_state]
                    loss = loss + dense_loss(out.enc_outputs_class, out.enc_outputs_coord_logits,
                                             labels, shapes, 224)[0]  # fmt: skip
                opt.zero_grad()
                loss.backward()
                opt.step()
                if r:  # the first step of each round warms the caches up
                    times[name].append(time.perf_counter() - t0)
    ref = float(np.median(next(iter(times.values()))))
    print(f"torch threads {args.threads}, bf16 {amp}, batch 16 at 224 px")
    print(f"{'frozen / levels':>22} {'ms/step':>9} {'images/s':>9} {'speed-up':>9}")
    for name, t in times.items():
        med = float(np.median(t))
        print(f"{name:>22} {1e3 * med:9.0f} {16 / med:9.1f} {ref / med:8.2f}x")


if __name__ == "__main__":
    main()
