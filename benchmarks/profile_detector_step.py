"""Where one RT-DETR training step of the quick preset spends its time (``torch.profiler``).

    python benchmarks/profile_detector_step.py --threads 1

Batch 16 at 224 px, bf16 autocast where the CPU has it, synthetic labels (the cost does not
depend on the pixels), the preset's config (dense loss not included: see
``bench_detector_trunk.py --dense`` for its cost). Prints the wall time of the forward with
loss, the backward and the AdamW step (mean of ``--repeats`` steps after 2 warm-up steps),
then the profiler's top operators by self time for one more step. If the operators' self time
adds up to about the step's wall time, Python, the Hungarian matching and the loss
bookkeeping are small, and a faster step needs fewer FLOPs.
"""

from __future__ import annotations

import argparse

import torch
from detector_batch import synthetic_batch, train_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rows", type=int, default=20, help="operators to list")
    ap.add_argument("--no-bf16", action="store_true", help="float32 instead of bf16 autocast")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from torch.profiler import ProfilerActivity, profile

    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.detr import build_detr, fast_layout

    cfg = PerceptionConfig.preset("quick").detr
    amp = not args.no_bf16
    x, labels = synthetic_batch(torch.Generator().manual_seed(0))
    torch.manual_seed(0)
    m = fast_layout(build_detr(cfg, [f"c{i}" for i in range(22)]).train())
    opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], foreach=True)

    def step() -> tuple[float, float, float]:
        return train_step(m, opt, x, labels, amp)

    for _ in range(2):
        step()
    parts = [step() for _ in range(args.repeats)]
    fwd, bwd, upd = (1e3 * sum(p[i] for p in parts) / len(parts) for i in range(3))
    print(f"torch threads {args.threads}, bf16 {amp}, batch 16 at 224 px, {args.repeats} steps")
    print(f"forward+loss {fwd:.0f} ms, backward {bwd:.0f} ms, AdamW {upd:.0f} ms, "
          f"step {fwd + bwd + upd:.0f} ms")  # fmt: skip
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
    table = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows)
    print(table)


if __name__ == "__main__":
    main()
