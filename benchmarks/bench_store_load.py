"""How long a run waits for its resident feature store, side by side in one run.

    python benchmarks/bench_store_load.py --data data/quick --split train

Rows (the same split, dtype and scenes; seconds and views/s):

* ``scene files``: ``FeatureStore.for_env(pack=False)``, every view's ResNet map and detection
  rows read from the scenes' HDF5 files (what every run did before packs);
* ``pack: build + load``: the first run on a dataset: the split packed into ``.npy`` files (in a
  fresh temporary folder), then copied into RAM;
* ``pack: reuse``: every later run: one sequential read of the packed files into RAM.

The pack is written to a temporary folder next to the dataset (same disk) and removed at the
end. The reuse row reads files the OS has just written, so it is served mostly from the page
cache, as it is for back-to-back runs on a machine with the RAM to spare.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import tyro


@dataclass
class StoreLoadBench:
    data: Path
    """Baked dataset root."""
    split: str = "train"
    """Split whose scenes make the store."""
    dtype: str = "bfloat16"
    """Store dtype (bfloat16: the trainer's under bf16 autocast; float16 otherwise)."""
    threads: int = 1
    """torch threads."""


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(StoreLoadBench, args=argv, description=__doc__)
    import torch
    from rich.console import Console
    from rich.table import Table

    from cogrnav.envs.core import EnvConfig
    from cogrnav.envs.features import FeatureStore
    from cogrnav.envs.vector import BatchedObjectNav

    torch.set_num_threads(cfg.threads)
    env = BatchedObjectNav(cfg.data, 1, EnvConfig(split=cfg.split, observations="indices"))
    tmp = Path(tempfile.mkdtemp(prefix=".bench-pack-", dir=cfg.data))
    rows: list[tuple[str, float]] = []
    try:
        for name, kw in (
            ("scene files", {"pack": False}),
            ("pack: build + load", {"pack": True, "mmap_dir": tmp}),
            ("pack: reuse", {"pack": True, "mmap_dir": tmp}),
        ):
            for a in env.arrays:  # every row starts without the reader's per-scene caches
                drop = getattr(a.scene, "drop_feature_cache", None)
                if callable(drop):
                    drop()
            t = time.perf_counter()
            store = FeatureStore.for_env(env, cfg.dtype, resident="ram", **kw)  # type: ignore[arg-type]
            rows.append((name, time.perf_counter() - t))
            views, gb = store.num_views, store.nbytes / 1e9
            del store
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    tab = Table(title=f"resident store load: {cfg.data} {cfg.split}, {views:,} views, {gb:.2f} GB")
    for c in ("source", "seconds", "views/s", "x scene files"):
        tab.add_column(c, justify="right")
    for name, sec in rows:
        tab.add_row(name, f"{sec:.1f}", f"{views / sec:,.0f}", f"{rows[0][1] / sec:.1f}")
    Console().print(tab)
    return 0


if __name__ == "__main__":
    sys.exit(main())
