"""``cogrnav study <part>``: the commonsense study (does the prior help, and why?).

Parts, each a separate invocation that resumes after a kill and skips what is done:

    cogrnav study diagnose --data DATA    # world diagnostics: can this world reward commonsense?
    cogrnav study core --data DATA        # Tables I-II: baseline, COGR, COGR+TVD, PR (+ teacher)
    cogrnav study priors --data DATA      # Table III-like: PR with scenes/embedding/shuffled/zero
    cogrnav study shift --runs OUT/runs --shifted SHIFTED   # the trained agents, objects moved

``diagnose`` needs no training: scripted agents with the same perception and idealised motion
measure how much success the co-occurrence prior's choice of where to go can buy here
(:mod:`cogrnav.evaluate.diagnose`). ``core`` and ``priors`` train with one set of settings for
every row (the quick preset's model and hyper-parameters, ``--total-frames`` per run, the
imitation aid only during the first ``--imitation-until`` of each run so the final policy is
RL-trained), score every checkpoint on val and the best on the *whole* fixed test list, and write
the report with a verdict per paper claim (``cogrnav run`` underneath; ``priors`` reuses the
runs ``core`` trained in the same ``--out``). See docs/study.md.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from cogrnav.pipeline import RunConfig

PARTS: dict[str, tuple[str, str]] = {
    "diagnose": (
        "cogrnav.evaluate.diagnose:main",
        "world diagnostics: start statistics and scripted co-occurrence agents",
    ),
    "core": ("cogrnav.study:core_main", "Tables I-II with >= 3 seeds on the whole test list"),
    "priors": (
        "cogrnav.study:priors_main",
        "PR with the scenes / embedding / shuffled / zero prior",
    ),
    "shift": (
        "cogrnav.evaluate.shift:main",
        "the trained PR students and teachers on shifted test rooms (no training)",
    ),
}
PRIOR_ROWS = ("embedding", "scenes", "shuffled", "uniform")


@dataclass
class StudyConfig:
    """One training part of the study; every row gets the same settings."""

    data: Path
    """Baked dataset (e.g. ``cogrnav bake --preset paper --family ithor``: the 120 rooms)."""
    out: Path = Path("runs/study")
    """Study folder: priors/, runs/, report/ (shared by the parts: priors reuses core's runs)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """Training seeds of every row."""
    total_frames: int = 1_000_000
    """Training frames per run (each PR stage gets as many)."""
    imitation_until: float = 0.25
    """Share of each run's frames with the imitation aid; afterwards Eq. (10) alone, so the final
    policy is RL-trained. 0 = no imitation (the paper's A3C)."""
    prior: Literal["embedding", "scenes"] = "embedding"
    """The main prior of the COGR rows (see ``cogrnav run --prior``)."""
    prior_file: Path | None = None
    """A prior file (e.g. an LLM's) to use as the main prior instead."""
    checkpoint_every: int = 100_000
    """Checkpoint interval in frames. Each checkpoint is scored on the whole val list to choose
    the tested one: at 1M frames, 10 checkpoints a run instead of the quick preset's 33."""
    eval_episodes: int = 0
    """Val/test episodes per evaluation; 0 = the whole fixed list (1,000 for AI2-Thor)."""
    decode: Literal["greedy", "sample"] = "sample"
    """How checkpoints are selected (PR's teacher included) and tested: ``sample`` = actions
    drawn from pi(.|s), seeded (SAVN's evaluation); ``greedy`` = argmax actions (VTNet's). The
    study samples because its greedy policies flip between working and never calling Done from
    one checkpoint to the next (docs/study.md, "The Done collapse")."""
    also_decode: Literal["none", "greedy", "sample"] = "greedy"
    """Also test every selected checkpoint with this decoding (report section "The same
    checkpoints under the other decoding"; never used to choose)."""
    device: str = "auto"
    """Torch device for training and evaluation."""
    jobs: int = 1
    """Runs trained at once, each in its own process at 1 torch thread (``cogrnav run
    --jobs``); 2 on a 2-core machine. The runs are the same as with 1; only the wall time
    changes. Progress bars are off then."""
    progress: bool = True
    """Progress bars (stderr)."""
    quiet: bool = False
    """Print only the tables, warnings and errors."""


def run_config(cfg: StudyConfig, part: str) -> RunConfig:
    """The :class:`cogrnav.pipeline.RunConfig` of a part (``core`` or ``priors``)."""
    from cogrnav.errors import UsageError
    from cogrnav.pipeline import RunConfig

    if not 0.0 <= cfg.imitation_until <= 1.0:
        raise UsageError(f"--imitation-until must be in [0, 1], got {cfg.imitation_until}")
    main = cfg.prior_file.stem if cfg.prior_file is not None else cfg.prior
    if part == "core":
        variants, extra = ["baseline", "cogr", "cogr_tvd", "pr"], []
    else:
        variants, extra = ["pr"], [p for p in PRIOR_ROWS if p != main]
    return RunConfig(
        out=cfg.out,
        preset="quick",
        data=cfg.data,
        prior=cfg.prior,
        prior_file=cfg.prior_file,
        extra_priors=extra,
        variants=variants,
        seeds=list(cfg.seeds),
        total_frames=cfg.total_frames,
        imitation_frames=round(cfg.imitation_until * cfg.total_frames),
        eval_episodes=cfg.eval_episodes,
        checkpoint_every=cfg.checkpoint_every,
        eval_decode=cfg.decode,
        eval_also_decode=cfg.also_decode,
        device=cfg.device,
        jobs=cfg.jobs,
        progress=cfg.progress,
        quiet=cfg.quiet,
    )


def _train_part(part: str, argv: list[str]) -> int:
    import tyro

    from cogrnav.cli import apply_quiet
    from cogrnav.pipeline import run

    cfg = tyro.cli(StudyConfig, args=argv, prog=f"cogrnav study {part}", description=__doc__)
    run(apply_quiet(run_config(cfg, part)))
    return 0


def core_main(argv: list[str] | None = None) -> int:
    return _train_part("core", list(sys.argv[1:] if argv is None else argv))


def priors_main(argv: list[str] | None = None) -> int:
    return _train_part("priors", list(sys.argv[1:] if argv is None else argv))


def _usage() -> str:
    lines = ["usage: cogrnav study <part> [options]   (cogrnav study <part> --help)", ""]
    lines += [f"  {p:<10} {h}" for p, (_, h) in PARTS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import importlib

    from cogrnav.errors import UsageError

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    part, rest = argv[0], argv[1:]
    if part not in PARTS:
        raise UsageError(f"unknown part {part!r}; choose from {', '.join(PARTS)}")
    mod, func = PARTS[part][0].split(":")
    rc: int = getattr(importlib.import_module(mod), func)(rest)
    return rc


__all__ = ["PARTS", "StudyConfig", "main", "run_config"]
