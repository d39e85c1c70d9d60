"""Env throughput, side by side in one run: the single gym env, the batched env returning full
observations, the batched env returning view indices (``observations="indices"``, with the
sequential and the vectorised ``fast_episodes`` sampler), and the resident feature store's gather
(observations/s, float32 and bf16).

    python benchmarks/bench_env.py                      # on a tiny generated dataset
    python benchmarks/bench_env.py --data data/quick --seconds 3

Random actions; finished episodes reset (the single env by ``reset()``, the batched one by its
same-step autoreset), so reset cost is included.
"""

from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro
from rich.console import Console
from rich.table import Table

from cogrnav.envs.core import EnvConfig
from cogrnav.envs.objectnav import ObjectNavEnv
from cogrnav.envs.vector import BatchedObjectNav
from cogrnav.offline.reader import OfflineDataset


@dataclass
class BenchConfig:
    """Env throughput benchmark."""

    data: Path | None = None
    """dataset root; default: the tests' tiny dataset written to a temp folder"""
    split: str = "train"
    """split whose scenes are sampled"""
    batch_sizes: tuple[int, ...] = (1, 16, 64, 256)
    """batched env sizes (full observations)"""
    index_batch_sizes: tuple[int, ...] = (16, 256, 1024, 4096)
    """batched env sizes in ``observations="indices"`` mode"""
    gather_batch_sizes: tuple[int, ...] = (256, 1024)
    """batch sizes of the feature-store gather measurement"""
    seconds: float = 2.0
    """time per measurement"""
    obs_features: bool = True
    """gather the ResNet / detection observations (False: zeros)"""
    max_steps: int = 30
    """episode cap (training default)"""
    float32_cache: bool = False
    """keep features as float32 in RAM (EnvConfig.float32_cache)"""


def _bench_single(ds: OfflineDataset, cfg: BenchConfig) -> float:
    env = ObjectNavEnv(
        ds,
        EnvConfig(
            split=cfg.split,
            max_steps=cfg.max_steps,
            obs_features=cfg.obs_features,
            float32_cache=cfg.float32_cache,
        ),
    )
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < cfg.seconds:
        for _ in range(100):
            _, _, term, trunc, _ = env.step(int(rng.integers(6)))
            if term or trunc:
                env.reset()
        n += 100
    return n / (time.perf_counter() - t0)


def _bench_batched(
    ds: OfflineDataset, cfg: BenchConfig, B: int, indices: bool = False, fast: bool = False
) -> float:
    env = BatchedObjectNav(
        ds,
        B,
        EnvConfig(
            split=cfg.split,
            max_steps=cfg.max_steps,
            obs_features=cfg.obs_features,
            float32_cache=cfg.float32_cache,
            observations="indices" if indices else "full",
            fast_episodes=fast,
        ),
    )
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    env.step(rng.integers(0, 6, size=B))  # warm-up: loads every scene's features once
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < cfg.seconds:
        env.step(rng.integers(0, 6, size=B))
        n += B
    return n / (time.perf_counter() - t0)


def _bench_gather(ds: OfflineDataset, cfg: BenchConfig) -> Table:
    """Observations/s gathered from the resident store (random views, one read per field)."""
    import torch

    from cogrnav.envs.features import FeatureStore

    torch.set_num_threads(1)
    env = BatchedObjectNav(ds, 1, EnvConfig(split=cfg.split, observations="indices"))
    table = Table(title="FeatureStore.gather: observations/s (1 thread)")
    for col in ("store", "out dtype", "B", "observations/s"):
        table.add_column(col, justify="right")
    for store_dtype, out in (("float16", torch.float32), ("bfloat16", torch.bfloat16)):
        store = FeatureStore.for_env(env, dtype=store_dtype)  # type: ignore[arg-type]
        g = torch.Generator().manual_seed(0)
        for B in cfg.gather_batch_sizes:
            views = [torch.randint(store.num_views, (B,), generator=g) for _ in range(8)]
            store.gather(views[0], out)
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < cfg.seconds:
                store.gather(views[n % 8], out)
                n += 1
            rate = n * B / (time.perf_counter() - t0)
            table.add_row(store_dtype, str(out).replace("torch.", ""), str(B), f"{rate:,.0f}")
    return table


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(BenchConfig, args=argv)
    tmp = None
    root = cfg.data
    if root is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.datasets import write_dataset

        tmp = tempfile.TemporaryDirectory(prefix="cogrnav-bench-")
        root = write_dataset(Path(tmp.name) / "tiny", images=False)
    ds = OfflineDataset(root, cache_size=64)
    for name in ds.split(cfg.split):  # load features up front so both sides measure stepping
        sc = ds.scene(name)
        if cfg.obs_features:
            sc.resnet()
            sc.detections()
    table = Table(
        title=f"env transitions/s on {root} ({cfg.split}, obs_features={cfg.obs_features})"
    )
    for col in ("env", "B", "transitions/s", "per env/s", "x single"):
        table.add_column(col, justify="right")
    single = _bench_single(ds, cfg)
    table.add_row("ObjectNavEnv", "1", f"{single:,.0f}", f"{single:,.0f}", "1.0")
    for B in cfg.batch_sizes:
        r = _bench_batched(ds, cfg, B)
        table.add_row("BatchedObjectNav", str(B), f"{r:,.0f}", f"{r / B:,.0f}", f"{r / single:.1f}")
    for fast in (False, True):
        name = "BatchedObjectNav (indices" + (", fast_episodes)" if fast else ")")
        for B in cfg.index_batch_sizes:
            r = _bench_batched(ds, cfg, B, indices=True, fast=fast)
            table.add_row(name, str(B), f"{r:,.0f}", f"{r / B:,.0f}", f"{r / single:.1f}")
    Console().print(table)
    if cfg.obs_features:
        Console().print(_bench_gather(ds, cfg))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
