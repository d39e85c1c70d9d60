"""Evaluate run folders with the evaluator's (view, target) cache on and off; compare the records.

    python tools/compare_pair_cache.py --data runs/quick/data runs/quick3/runs/cogr_tvd_s0 runs/quick3/runs/pr_s0/stage2

For each run and split (val, test: the dataset's fixed episode lists), prints both wall times,
the SR, the number of pairs computed and whether the per-episode records are identical; exits 1
if any differ.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--splits", nargs="+", default=["val", "test"])
    ap.add_argument("runs", type=Path, nargs="+")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.offline.reader import OfflineDataset
    from cogrnav.train.policy import load_policy

    ds = OfflineDataset(args.data)
    ok = True
    for run in args.runs:
        for split in args.splits:
            recs, cols = {}, []
            for cached in (False, True):
                pol = load_policy(run)
                pol.pair_cache = cached
                t = time.perf_counter()
                recs[cached] = evaluate(ds, split, pol, progress=False)
                dt = time.perf_counter() - t
                sr = sum(r["success"] for r in recs[cached]) / len(recs[cached])
                pairs = pol._pairs.n if pol._pairs is not None else "-"
                cols.append(f"{'cache' if cached else 'full'} {dt:.2f} s SR {sr:.3f} pairs {pairs}")
            same = recs[True] == recs[False]
            ok &= same
            print(f"{run} {split}: {' | '.join(cols)} | identical: {same}", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
