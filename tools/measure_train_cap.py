"""Measure what training episode cap a scene family needs (docs/paper-mapping.md item 24).

Bakes a few RoboThor-like training apartments and AI2-Thor-like training rooms with the world
stage only (no ResNet / detections: the graph and the visibility map are all the episode sampler
needs), draws training episodes with the training sampler's rule (``envs.episodes.sample_task``:
scenes round-robin, target uniform among the visible types, start uniform among the views where
it is reachable and not visible) and prints the distribution of their optimal lengths (BFS
actions + Done) per family. The lineage's 30-step cap is then read as a share (and a multiple)
of the iTHOR distribution, and the same share (multiple) of the apartments' gives their cap.

    python tools/measure_train_cap.py --out /tmp/capdata
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def lengths(root: Path, split: str, n: int, seed: int) -> np.ndarray:
    from cogrnav.envs.episodes import make_episode_list
    from cogrnav.offline.reader import OfflineDataset

    ds = OfflineDataset(root)
    eps = make_episode_list(ds, split, per_room_type=max(1, n // 4), seed=seed, robothor_total=n)
    return np.asarray([e.optimal_length for e in eps])


def describe(x: np.ndarray) -> dict[str, float]:
    q = np.percentile(x, [50, 90, 95, 99])
    return {
        "episodes": int(x.size),
        "mean": round(float(x.mean()), 2),
        "median": float(q[0]),
        "p90": float(q[1]),
        "p95": float(q[2]),
        "p99": float(q[3]),
        "max": int(x.max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="where to bake the scenes")
    ap.add_argument(
        "--apartments", nargs="+", default=[f"Train_{i}_1" for i in range(1, 7)],
        help="RoboThor-like training apartments to bake (6 layouts by default)",
    )  # fmt: skip
    ap.add_argument(
        "--rooms", nargs="+",
        default=[f"FloorPlan{b + i}" for b in (0, 200, 300, 400) for i in range(1, 6)],
        help="AI2-Thor-like training rooms to bake (5 per room type by default)",
    )  # fmt: skip
    ap.add_argument("--ithor", type=Path, default=None, help="use this dataset, not --rooms")
    ap.add_argument("--image-size", type=int, default=300, help="300 = the lineage's views")
    ap.add_argument("--episodes", type=int, default=4000, help="episodes drawn per family")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    from cogrnav.sources.bake import BakeConfig, bake

    def world(family: str, scenes: list[str]) -> Path:
        (root,) = bake(
            BakeConfig(
                out=a.out / family, preset="smoke", family=family,  # type: ignore[arg-type]
                scenes=scenes, image_size=a.image_size, perception=False, episodes=False,
                workers=a.workers, progress=False,
            )
        )  # fmt: skip
        return root

    il = lengths(
        a.ithor if a.ithor is not None else world("ithor", list(a.rooms)),
        "train", a.episodes, a.seed,
    )  # fmt: skip
    rl = lengths(world("robothor", list(a.apartments)), "train", a.episodes, a.seed)
    it, rt = describe(il), describe(rl)
    share = float((il <= 30).mean())
    res = {
        "ithor": it,
        "robothor": rt,
        "ithor_share_within_30": round(share, 4),
        "robothor_share_within_30": round(float((rl <= 30).mean()), 4),
        "robothor_cap_same_share": float(np.quantile(rl, share)),
        "robothor_cap_same_multiple_of_median": round(30 / it["median"] * rt["median"], 1),
        "robothor_cap_same_multiple_of_mean": round(30 / it["mean"] * rt["mean"], 1),
    }
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
