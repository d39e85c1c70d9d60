"""Random batched gathers from a memory-mapped feature pack: kernel readahead on vs off.

A split larger than the free RAM is trained from ``DATA/.resident/<key>/*.npy`` memory maps
(``cogrnav.envs.features.FeatureStore``). Every training step gathers B random views, so a view
that is not in the page cache is a page fault, and on a fault Linux reads ahead around it by the
device's ``read_ahead_kb`` (8 MB on some VMs): about 160 unrelated views for every one wanted,
which also evicts the cache. This script times the same kind of gathers three ways, in rounds
so that they share the machine's state:

- ``normal``: the maps as numpy opens them (the kernel's default readahead);
- ``random``: ``madvise(MADV_RANDOM)`` on the maps (no readahead: only the faulting pages);
- ``willneed``: ``MADV_RANDOM`` plus ``madvise(MADV_WILLNEED)`` on exactly the batch's rows
  before the gather (the rows' reads are issued together instead of fault by fault).

It prints views/s and the bytes the process read from the disk per gathered view
(``/proc/self/io`` ``read_bytes``). Run it on a pack larger than the free RAM:

    python benchmarks/bench_mmap_gather.py --pack runs/study_robothor/.resident/58182aecf6bbf32a
"""

from __future__ import annotations

import argparse
import mmap
import time
from pathlib import Path

import numpy as np

FIELDS = ("visual", "det_features", "det_boxes", "det_scores", "det_mask")


def read_bytes() -> int:
    for line in Path("/proc/self/io").read_text().splitlines():
        if line.startswith("read_bytes:"):
            return int(line.split()[1])
    return 0


def open_maps(pack: Path, advice: int | None) -> dict[str, np.memmap]:
    maps: dict[str, np.memmap] = {}
    for k in FIELDS:
        m = np.load(pack / f"{k}.npy", mmap_mode="r")
        if advice is not None:
            m._mmap.madvise(advice)  # type: ignore[attr-defined]
        maps[k] = m
    return maps


def willneed(m: np.memmap, rows: np.ndarray) -> None:
    row = m.strides[0]
    base = m.offset % mmap.ALLOCATIONGRANULARITY
    page = mmap.PAGESIZE
    mm = m._mmap  # type: ignore[attr-defined]
    for r in rows:
        lo = base + int(r) * row
        start = lo - lo % page
        mm.madvise(mmap.MADV_WILLNEED, start, lo + row - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pack", type=Path, required=True, help="a DATA/.resident/<key> folder")
    ap.add_argument("--batch", type=int, default=64, help="views per gather (the trainer's B)")
    ap.add_argument("--gathers", type=int, default=100, help="gathers per mode per round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    modes = {
        "normal": open_maps(args.pack, None),
        "random": open_maps(args.pack, mmap.MADV_RANDOM),
        "willneed": open_maps(args.pack, mmap.MADV_RANDOM),
    }
    n = len(modes["normal"]["visual"])
    rng = np.random.default_rng(0)
    tot = {k: [0.0, 0, 0] for k in modes}  # seconds, views, bytes read
    for _ in range(args.rounds):
        for name, maps in modes.items():
            b0, t0 = read_bytes(), time.perf_counter()
            for _ in range(args.gathers):
                rows = np.sort(rng.choice(n, args.batch, replace=False))
                if name == "willneed":
                    for m in maps.values():
                        willneed(m, rows)
                for m in maps.values():
                    np.ascontiguousarray(m[rows])
            tot[name][0] += time.perf_counter() - t0
            tot[name][1] += args.gathers * args.batch
            tot[name][2] += read_bytes() - b0
    per_view = sum(m.strides[0] for m in modes["normal"].values())
    print(f"pack {args.pack}: {n} views, {per_view / 1e3:.1f} KB a view, B = {args.batch}")
    print(f"{'mode':<10} {'views/s':>10} {'KB read a view':>15} {'x normal':>9}")
    base = tot["normal"][1] / tot["normal"][0]
    for name, (s, v, b) in tot.items():
        print(f"{name:<10} {v / s:>10.0f} {b / v / 1e3:>15.1f} {v / s / base:>9.2f}")


if __name__ == "__main__":
    main()
