"""Evaluation throughput: 1,000 greedy episodes, the full-observation path vs the resident path.

    python benchmarks/bench_eval.py --data runs/quick/data --checkpoint runs/quick/runs/cogr_tvd_s0

Rows, side by side in one run on the same episodes (the split's fixed list, 250 per room type):

* ``full obs, fp32``: the env copies every feature array per step (the evaluator before the
  resident store); ``resident, fp32, no pair cache``: view indices + one gather and the full
  forward per step; ``resident, fp32, pair cache``: today's default, where the (view, target)
  part of the forward (graph, fusion) runs once per pair (``Policy.pair_cache``); the three
  must give identical records, checked here; ``resident, bf16``: the default under bf16
  autocast (``--amp bf16``; records may differ where two logits tie to within bf16 rounding).

Without ``--checkpoint`` an untrained quick-size COGR+TVD is used: it rarely calls Done, so every
episode runs to its cap (100 steps, 200 in living rooms), the slowest case. The store's one-off
load is reported separately (``load s``). Run on a quiet machine.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro


@dataclass
class BenchConfig:
    data: Path
    """Offline dataset root (with episodes/{split}.jsonl)."""
    checkpoint: Path | None = None
    """A run folder or checkpoint; None: an untrained quick-size cogr_tvd (worst case)."""
    split: str = "test"
    """Split whose fixed episode list is evaluated."""
    episodes: int = 1000
    """Episodes (the first N of the list, balanced over room types by construction of the list)."""
    num_envs: int = 256
    """Episodes stepped together."""
    threads: int = 1
    """torch threads."""
    out: Path = Path("benchmarks/results/bench_eval.json")
    """Where to write the JSON results."""


def _untrained(data: Path) -> Any:
    import torch

    from cogrnav.models import ModelConfig
    from cogrnav.offline.reader import OfflineDataset
    from cogrnav.train.builder import build_for_family
    from cogrnav.train.policy import Policy

    fam = OfflineDataset(data).family
    torch.manual_seed(0)
    prior = torch.rand(len(fam.targets), len(fam.categories)).numpy()
    agent, build = build_for_family(
        ModelConfig.preset("cogr_tvd", hidden_dim=128, state_dim=128), fam, prior
    )
    return Policy(agent.eval(), "cpu", {"model_build": build})


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(BenchConfig, args=argv, description=__doc__)
    import torch

    from cogrnav.envs.core import EnvConfig
    from cogrnav.envs.episodes import load_episode_list
    from cogrnav.envs.features import cached_store
    from cogrnav.envs.vector import BatchedObjectNav
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.offline.reader import OfflineDataset
    from cogrnav.train.policy import load_policy

    torch.set_num_threads(cfg.threads)
    ds = OfflineDataset(cfg.data, cache_size=64)
    eps = load_episode_list(ds.root, cfg.split)
    if len(eps) > cfg.episodes:  # round-robin over room types, so every type stays represented
        by_room: dict[str, list[Any]] = {}
        for e in eps:
            by_room.setdefault(e.room_type, []).append(e)
        order = [e for group in zip(*by_room.values(), strict=False) for e in group]
        eps = sorted(order[: cfg.episodes], key=lambda e: e.id)
    policy = load_policy(cfg.checkpoint) if cfg.checkpoint else _untrained(cfg.data)
    rows: list[dict[str, Any]] = []

    def timed(
        name: str, amp: Any, config: EnvConfig | None, pair_cache: bool = True
    ) -> list[dict[str, Any]]:
        pol = policy  # the same weights in every row
        pol.amp = amp
        pol.pair_cache = pair_cache
        t = time.perf_counter()
        recs = evaluate(ds, cfg.split, pol, episodes=eps, num_envs=cfg.num_envs,
                        progress=False, config=config)  # fmt: skip
        dt = time.perf_counter() - t
        steps = sum(r["length"] for r in recs)
        pairs = pol._pairs.n if pair_cache and pol._pairs is not None else None
        rows.append({"row": name, "seconds": dt, "episodes": len(recs), "steps": steps,
                     "steps_per_s": steps / dt, "sr": sum(r["success"] for r in recs) / len(recs),
                     "pairs_computed": pairs})  # fmt: skip
        return recs

    # Load the resident store once up front so that the rows time stepping, not HDF5 reads.
    t = time.perf_counter()
    probe = BatchedObjectNav(ds, 1, EnvConfig.for_eval(cfg.split, observations="indices"),
                             episodes=eps)  # fmt: skip
    cached_store(probe, "float16")
    cached_store(probe, "bfloat16")
    load_s = time.perf_counter() - t
    for name in ds.split(cfg.split):  # and the full path's per-scene caches
        ds.scene(name).resnet()
        ds.scene(name).detections()
    full = timed("full obs, fp32", None, EnvConfig.for_eval(cfg.split))
    fast = timed("resident, fp32, no pair cache", None, None, pair_cache=False)
    cached = timed("resident, fp32, pair cache (default)", None, None)
    timed("resident, bf16, pair cache", torch.bfloat16, None)
    identical = full == fast == cached

    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"{len(eps)} greedy episodes on {cfg.split} ({cfg.num_envs} envs, "
                      f"{cfg.threads} thread(s)); store load {load_s:.1f} s; "
                      f"fp32 records identical: {identical}")  # fmt: skip
    for c in ("path", "seconds", "agent steps", "pairs computed", "steps/s", "SR", "x full"):
        tab.add_column(c, justify="right")
    base = rows[0]["seconds"]
    for r in rows:
        pc = "-" if r["pairs_computed"] is None else f"{r['pairs_computed']:,}"
        tab.add_row(r["row"], f"{r['seconds']:.1f}", f"{r['steps']:,}", pc, f"{r['steps_per_s']:,.0f}",
                    f"{100 * r['sr']:.1f}", f"{base / r['seconds']:.1f}")  # fmt: skip
    Console().print(tab)
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    cfg.out.write_text(json.dumps({"config": {k: str(v) for k, v in vars(cfg).items()},
                                   "load_s": load_s, "identical": identical, "results": rows},
                                  indent=1))  # fmt: skip
    print(f"wrote {cfg.out}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
