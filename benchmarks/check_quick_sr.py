"""Does a throughput setting change what the quick preset learns? Val SR side by side, per seed.

    python benchmarks/check_quick_sr.py --data runs/quick/data --seeds 0 1

Trains the quick preset's ``--variant`` (default gal_tvd: no prior needed) once per setting and
seed, then scores each run's final checkpoint greedily on the same val episodes (the first
``--episodes`` of the fixed list, balanced over room types). Settings (``--settings``):

* ``fp32-16``: float32, 16 envs (the quick preset before bf16 and resident features);
* ``bf16-16``: ``--amp bf16``, 16 envs;
* ``bf16-64``: ``--amp bf16``, 64 envs (4x fewer, larger updates for the same frames).

Prints the table (SR per seed, mean, train frames/s) and writes JSON. A difference smaller than
the spread between seeds of one setting is not evidence of a change.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

SETTINGS: dict[str, dict[str, Any]] = {
    "fp32-16": dict(amp="off", num_envs=16),
    "bf16-16": dict(amp="bf16", num_envs=16),
    "bf16-64": dict(amp="bf16", num_envs=64),
    "bf16-128": dict(amp="bf16", num_envs=128),
}


@dataclass
class CheckConfig:
    data: Path
    """Offline dataset root (the quick dataset)."""
    variant: str = "gal_tvd"
    """Model variant to train."""
    prior: Path | None = None
    """Prior file (COGR variants only)."""
    seeds: tuple[int, ...] = (0, 1)
    """Training seeds per setting."""
    settings: tuple[str, ...] = ("fp32-16", "bf16-16", "bf16-64")
    """Which settings to compare (keys of SETTINGS)."""
    total_frames: int | None = None
    """Training frames (None: the quick preset's)."""
    episodes: int = 200
    """Val episodes per run."""
    out: Path = Path("benchmarks/results/check_quick_sr.json")
    """Where to write the JSON results."""
    runs: Path | None = None
    """Keep the runs here (None: a temporary folder); re-running resumes finished runs."""


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(CheckConfig, args=argv, description=__doc__)
    import torch

    from cogrnav.envs.episodes import load_episode_list
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.train.config import preset
    from cogrnav.train.launch import train
    from cogrnav.train.policy import load_policy

    torch.set_num_threads(1)
    base = cfg.runs or Path(tempfile.mkdtemp(prefix="check_quick_sr_"))
    eps = load_episode_list(cfg.data, "val")
    by_room: dict[str, list[Any]] = {}
    for e in eps:
        by_room.setdefault(e.room_type, []).append(e)
    eps = [e for grp in zip(*by_room.values(), strict=False) for e in grp][: cfg.episodes]
    rows: list[dict[str, Any]] = []
    for name in cfg.settings:
        for seed in cfg.seeds:
            kw: dict[str, Any] = dict(SETTINGS[name])
            if cfg.total_frames:
                kw["total_frames"] = cfg.total_frames
            out = base / f"{name}_s{seed}"
            tc = preset("quick", data=cfg.data, variant=cfg.variant, prior=cfg.prior, out=out,
                        seed=seed, progress=False, resume=(out / "config.json").exists(), **kw)  # fmt: skip
            t = time.perf_counter()
            res = train(tc, echo=False)
            wall = time.perf_counter() - t
            recs = evaluate(cfg.data, "val", load_policy(out), episodes=eps, num_envs=200,
                            progress=False)  # fmt: skip
            sr = float(sum(r["success"] for r in recs) / len(recs))
            spl = float(sum(r["spl"] for r in recs) / len(recs))
            rows.append({"setting": name, "seed": seed, "val_sr": sr, "val_spl": spl,
                         "fps": res["fps"], "wall_s": wall})  # fmt: skip
            print(f"{name} seed {seed}: val SR {100 * sr:.1f} %, {res['fps']:.0f} frames/s, "
                  f"{wall:.0f} s", flush=True)  # fmt: skip

    from rich.console import Console
    from rich.table import Table

    tab = Table(title=f"quick preset, {cfg.variant}: greedy val SR on {len(eps)} episodes")
    for c in ("setting", *[f"seed {s}" for s in cfg.seeds], "mean", "train frames/s"):
        tab.add_column(c, justify="right")
    for name in cfg.settings:
        rs = [r for r in rows if r["setting"] == name]
        srs = [100 * r["val_sr"] for r in rs]
        tab.add_row(name, *[f"{x:.1f}" for x in srs], f"{sum(srs) / len(srs):.1f}",
                    f"{sum(r['fps'] for r in rs) / len(rs):,.0f}")  # fmt: skip
    Console().print(tab)
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    cfg.out.write_text(json.dumps({"config": {k: str(v) for k, v in vars(cfg).items()},
                                   "results": rows}, indent=1, default=str))  # fmt: skip
    print(f"wrote {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
