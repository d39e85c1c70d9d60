"""``cogrnav run``: the whole pipeline on a preset — the main job.

    cogrnav run --preset quick --out runs/quick

1. bake the preset's embedded dataset           -> OUT/data
2. build the offline prior(s) M                  -> OUT/priors/*.json (+ heatmaps)
3. train baseline, cogr, cogr_tvd and PR (stage 1 gal_tvd, stage 2 cogr_tvd)  -> OUT/runs/*
4. score every checkpoint on val, the best on test; tables I-IV, curves, trajectories -> OUT/report

Every step is resumable: re-running the same command skips what is finished and continues a
killed bake or training run. No download and no API key are needed: the default prior is the
offline sentence-embedding stand-in (labelled as such), not an LLM.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import tyro


@dataclass
class RunConfig:
    """The end-to-end job."""

    out: Path = Path("runs/quick")
    """Output folder (data/, priors/, runs/, report/)."""
    preset: Literal["smoke", "quick", "paper"] = "quick"
    """smoke = seconds (tests), quick = a new user's first job on 2 CPU cores, paper = GPU budgets."""
    family: Literal["ithor", "robothor"] = "ithor"
    """Scene family to run on."""
    prior: Literal["embedding", "scenes", "uniform"] = "embedding"
    """Prior used by the COGR models: embedding = offline WEAK STAND-IN for the LLM (MiniLM),
    scenes = visual co-occurrence of the training scenes. For a real LLM build the prior with
    `cogrnav commonsense --source llm ...` and pass it as --prior-file."""
    prior_file: Path | None = None
    """Use this prior file instead of building one (e.g. a GPT-4o mini prior)."""
    extra_priors: list[str] = field(default_factory=list)
    """More prior sources (embedding/scenes/uniform) to train cogr_tvd+PR with, for Table III."""
    variants: list[str] = field(default_factory=lambda: ["baseline", "cogr", "cogr_tvd", "pr"])
    """What to train: model variants and `pr` (gal_tvd teacher + cogr_tvd student)."""
    seeds: list[int] = field(default_factory=lambda: [0])
    """Training seeds (several give 95% intervals in the tables)."""
    trainer: Literal["batched", "a3c"] = "batched"
    """Batched synchronous trainer (fast) or the lineage's Hogwild A3C."""
    total_frames: int | None = None
    """Override the training preset's frames per run."""
    device: str = "auto"
    """Torch device for training and evaluation."""
    data: Path | None = None
    """Use an already baked dataset instead of baking the preset's."""
    shift: str | None = None
    """Placement shift of the TEST scenes (cogrnav.scenes.SHIFTS), e.g. fig1."""
    split_scheme: Literal["contiguous", "odd_even"] = "contiguous"
    """AI2-Thor val/test scenes: contiguous 21-25 val / 26-30 test (default) or odd/even (the
    split before issue 11; pass it to continue a dataset baked then)."""
    glove_file: Path | None = None
    """GloVe file for the node features (e.g. glove.6B.300d.txt; needed by `--preset paper`,
    whose model uses the paper's 300-d vectors). None: the bundled 50-d vectors."""
    progress: bool = True
    """Progress bars."""


def _say(msg: str) -> None:
    from rich.console import Console

    Console(stderr=True).rule(f"[bold]{msg}")


def build_prior(source: str, family: str, out: Path, data: Path) -> Path:
    """Build (or reuse) the prior file of one source."""
    from cogrnav.commonsense.cli import main as commonsense

    path = out / f"{source}_{family}.json"
    if path.exists():
        return path
    args = ["build", "--source", source, "--family", family, "--out", str(path)]
    args += ["--heatmap", str(path.with_suffix(".png"))]
    if source == "scenes":
        args += ["--data", str(data), "--scenes-allow-unseen"]
    rc = commonsense(args)
    if rc:
        raise SystemExit(f"cogrnav run: building the {source} prior failed (exit {rc})")
    return path


def run(cfg: RunConfig) -> Path:
    """Run the pipeline; returns the report folder."""
    from cogrnav.evaluate.report import ReportConfig, write_report
    from cogrnav.sources.bake import BakeConfig, bake
    from cogrnav.train.config import preset as train_preset
    from cogrnav.train.launch import train, train_pr
    from cogrnav.train.run import read_run_info

    t0 = time.perf_counter()
    out = cfg.out
    if cfg.data is None:
        _say(f"1/4 bake the {cfg.preset} dataset")
        (data,) = bake(
            BakeConfig(
                out=out / "data",
                preset=cfg.preset,
                family=cfg.family,
                shift=cfg.shift,
                split_scheme=cfg.split_scheme,
                progress=cfg.progress,
            )
        )
    else:
        data = cfg.data
    _say("2/4 commonsense prior")
    priors: dict[str, Path] = {}
    if cfg.prior_file is not None:
        priors[cfg.prior_file.stem] = cfg.prior_file
    else:
        priors[cfg.prior] = build_prior(cfg.prior, cfg.family, out / "priors", data)
    for src in cfg.extra_priors:
        priors[src] = build_prior(src, cfg.family, out / "priors", data)
    main_prior = next(iter(priors.values()))

    _say("3/4 train")
    jobs: list[tuple[str, str, Path, int]] = []  # (name, variant|pr, prior, seed)
    for seed in cfg.seeds:
        for v in cfg.variants:
            jobs.append((v, v, main_prior, seed))
        for label, p in list(priors.items())[1:]:
            jobs.append((f"pr_{label}", "pr", p, seed))
    for name, what, prior, seed in jobs:
        run_dir = out / "runs" / f"{name}_s{seed}"
        over = {
            "data": data,
            "out": run_dir,
            "prior": prior,
            "seed": seed,
            "trainer": cfg.trainer,
            "device": cfg.device,
            "progress": cfg.progress,
            "tags": {"pipeline": cfg.preset},
        }
        if cfg.total_frames:
            over["total_frames"] = cfg.total_frames
        tcfg = train_preset(cfg.preset, **over)
        if cfg.glove_file is not None:
            tcfg = dataclasses.replace(
                tcfg, model=dataclasses.replace(tcfg.model, glove_file=str(cfg.glove_file))
            )
        if what == "pr":
            if read_run_info(run_dir / "stage2").get("status") == "done":
                continue
            train_pr(
                dataclasses.replace(tcfg, resume=(run_dir / "stage1" / "config.json").exists())
            )
        else:
            if read_run_info(run_dir).get("status") == "done":
                continue
            tcfg = dataclasses.replace(
                tcfg, variant=what, resume=(run_dir / "config.json").exists()
            )
            train(tcfg)

    _say("4/4 evaluate (val selection, then test) and report")
    rep = out / "report"
    write_report(
        ReportConfig(runs=[out / "runs"], out=rep, device=cfg.device, progress=cfg.progress)
    )
    for md in sorted(rep.glob("table*.md")):
        print(md.read_text())
    print(f"\ncogrnav run: done in {(time.perf_counter() - t0) / 60:.1f} min; report in {rep}")
    return rep


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(
        RunConfig,
        args=sys.argv[1:] if argv is None else argv,
        prog="cogrnav run",
        description=__doc__,
    )
    run(cfg)
    return 0
