"""Training throughput: the batched trainer (resident features, bf16) vs faithful A3C, side by side.

    python benchmarks/bench_train.py --data data/smoke --prior prior.json --frames 12000

Rows, all in this one process run on the same cores (so their ratios are meaningful):

* ``quick``: ``cogrnav train --preset quick --variant cogr_tvd`` (the preset's envs, rollout,
  model size, threads, and ``--amp auto``);
* ``quick, amp off``: the same in float32 (what bf16 autocast buys);
* ``quick, 2 threads``: the same with 2 torch threads instead of the preset's 1;
* ``quick, PR stage 2``: the same with a frozen GAL+TVD teacher (its forward counts);
* ``paper size``: the same trainer with the paper's LSTM / state width 512;
* ``quick, 2 runs at once``: two ``quick`` trainings (seeds 0 and 1) side by side, each in its
  own spawned process at 1 thread with the features shared (what ``cogrnav run --jobs 2``
  does); frames/s is the *sum* of the two runs' counts: the machine's throughput, not one
  run's speed;
* ``a3c`` rows: the lineage's Hogwild A3C (``--workers`` processes x 1 thread), at the quick
  and at the paper model size; the ``x A3C`` column divides by the A3C row of the same size.

frames/s is the trainer's own steady count (after setup: dataset, feature store, model);
``--device cuda`` runs the batched rows on the GPU and is skipped with a message when there is
none. Results are printed as a table and written as JSON (``--out``). Numbers depend on the
machine: run on a quiet one.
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


@dataclass
class BenchConfig:
    """What to benchmark."""

    data: Path | None = None
    """Offline dataset root; None: write the tiny test dataset to a temporary folder."""
    prior: Path | None = None
    """Prior file for the COGR rows; None: a uniform prior written next to the runs."""
    frames: int = 12000
    """Training frames per batched row."""
    a3c_frames: int = 3000
    """Training frames per A3C row (A3C is ~20x slower: fewer frames keep the run short)."""
    workers: int = 2
    """A3C worker processes (the lineage uses one env per worker)."""
    device: str = "cpu"
    """Device of the batched rows: cpu or cuda (skipped with a message without a GPU)."""
    skip_a3c: bool = False
    """Leave the A3C rows out (e.g. on a GPU machine)."""
    out: Path = Path("benchmarks/results/bench_train.json")
    """Where to write the JSON results."""


def _tiny_dataset(tmp: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.datasets import write_dataset

    return write_dataset(tmp / "data")


def _uniform_prior(data: Path, out: Path) -> Path:
    from cogrnav.commonsense.prior import save_prior, uniform_prior
    from cogrnav.offline.reader import OfflineDataset

    fam = OfflineDataset(data).family
    save_prior(uniform_prior(list(fam.targets), list(fam.categories)), out)
    return out


def _job_init() -> None:
    import torch

    from cogrnav.envs.features import share_cpu_stores

    torch.set_num_threads(1)
    share_cpu_stores()


def _train_quiet(c: Any) -> dict[str, Any]:
    from cogrnav.train.launch import train

    return train(c, echo=False)


def run(cfg: BenchConfig) -> list[dict[str, Any]]:
    from cogrnav.train.config import preset
    from cogrnav.train.launch import train

    tmp = Path(tempfile.mkdtemp(prefix="bench_train_"))
    data = cfg.data or _tiny_dataset(tmp)
    prior = cfg.prior or _uniform_prior(data, tmp / "prior.json")
    quiet: dict[str, Any] = dict(progress=False, checkpoint_every=10**12)

    def batched(name: str, frames: int, **kw: Any) -> dict[str, Any]:
        c = preset("quick", data=data, prior=prior, variant="cogr_tvd", out=tmp / name,
                   total_frames=frames, log_every=max(frames // 3, 1), device=cfg.device,
                   **quiet, **kw)  # fmt: skip
        t = time.perf_counter()
        r = train(c, echo=False)
        return {"row": name, "trainer": "batched", "fps": r["fps"], "frames": r["frames"],
                "wall_s": time.perf_counter() - t, "num_envs": c.num_envs,
                "threads": c.threads, "amp": c.amp, "hidden": kw.get("hidden_dim", 128)}  # fmt: skip

    def side_by_side(name: str, frames: int) -> dict[str, Any]:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        cs = [preset("quick", data=data, prior=prior, variant="cogr_tvd", out=tmp / f"{name}_{i}",
                     seed=i, total_frames=frames, log_every=max(frames // 3, 1),
                     device=cfg.device, **quiet)
              for i in range(2)]  # fmt: skip
        t = time.perf_counter()
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(2, mp_context=ctx, initializer=_job_init) as ex:
            res = list(ex.map(_train_quiet, cs))
        return {"row": name, "trainer": "batched x2", "fps": sum(r["fps"] for r in res),
                "per_run_fps": [r["fps"] for r in res], "frames": sum(r["frames"] for r in res),
                "wall_s": time.perf_counter() - t, "num_envs": cs[0].num_envs,
                "threads": cs[0].threads, "amp": cs[0].amp, "hidden": 128}  # fmt: skip

    def a3c(name: str, **kw: Any) -> dict[str, Any]:
        c = preset("quick", data=data, prior=prior, variant="cogr_tvd", out=tmp / name,
                   trainer="a3c", workers=cfg.workers, imitation_coef=0.0,
                   total_frames=cfg.a3c_frames, log_every=max(cfg.a3c_frames // 3, 1),
                   device="cpu", **quiet, **kw)  # fmt: skip
        t = time.perf_counter()
        r = train(c, echo=False)
        return {"row": name, "trainer": "a3c", "fps": r["fps_steady"], "fps_wall": r["fps"],
                "frames": r["frames"], "wall_s": time.perf_counter() - t,
                "workers": cfg.workers, "hidden": kw.get("hidden_dim", 128)}  # fmt: skip

    rows = [
        batched("quick", cfg.frames),
        batched("quick, amp off", cfg.frames, amp="off"),
        batched("quick, 2 threads", cfg.frames, threads=2),
    ]
    # A short GAL+TVD run is the frozen teacher of the PR row (its quality does not matter here).
    teacher = tmp / "teacher"
    train(preset("quick", data=data, variant="gal_tvd", out=teacher, total_frames=512,
                 device=cfg.device, **quiet), echo=False)  # fmt: skip
    rows.append(batched("quick, PR stage 2", cfg.frames, teacher=teacher))
    paper = dict(hidden_dim=512, state_dim=512)
    rows.append(batched("paper size (512)", cfg.frames, **paper))
    rows.append(side_by_side("quick, 2 runs at once (sum)", cfg.frames))
    if not cfg.skip_a3c:
        rows.append(a3c("a3c, quick size"))
        rows.append(a3c("a3c, paper size (512)", **paper))
    ref = {r["hidden"]: r["fps"] for r in rows if r["trainer"] == "a3c"}
    for r in rows:
        if r["trainer"].startswith("batched") and r["hidden"] in ref:
            r["x_a3c"] = r["fps"] / ref[r["hidden"]]
    return rows


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(BenchConfig, args=argv, description=__doc__)
    if cfg.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            print("bench_train: --device cuda but no CUDA device is visible; skipped")
            return 0
    rows = run(cfg)
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"training frames/s (cogr_tvd, {cfg.device}; A3C on CPU)")
    for c in ("row", "setting", "frames/s", "x A3C (same size)", "wall (s)"):
        t.add_column(c)
    for r in rows:
        if r["trainer"].startswith("batched"):
            setting = (
                f"{r['num_envs']} envs, {r['threads']} thread(s), amp {r['amp']}, H {r['hidden']}"
            )
            if r["trainer"] == "batched x2":
                per = " + ".join(f"{f:,.0f}" for f in r["per_run_fps"])
                setting = f"2 processes: {setting} each ({per})"
        else:
            setting = f"{r['workers']} workers x 1 thread, H {r['hidden']}"
        x = f"{r['x_a3c']:.1f}" if "x_a3c" in r else "-"
        t.add_row(r["row"], setting, f"{r['fps']:,.0f}", x, f"{r['wall_s']:.1f}")
    Console().print(t)
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    cfg.out.write_text(
        json.dumps({"config": {k: str(v) for k, v in vars(cfg).items()}, "results": rows}, indent=1)
    )
    print(f"wrote {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
