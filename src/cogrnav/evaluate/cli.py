"""``cogrnav eval``: evaluate an agent on a split; write per-episode JSON lines; print SR / SPL.

cogrnav eval --agent oracle --data data/smoke --split test --episodes-out runs/oracle.jsonl
cogrnav eval --agent checkpoint --checkpoint runs/cogr/best.pt --data data/quick

Exit codes: 0 done, 1 data error (dataset, checkpoint, no episodes), 2 usage error (a bad or
conflicting flag, e.g. --checkpoint with --agent random).
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from cogrnav.device import resolve_device
from cogrnav.envs.core import EnvConfig
from cogrnav.envs.episodes import episode_path, load_episode_list, make_episode_list
from cogrnav.errors import EXIT_DATA, EXIT_USAGE, UsageError, check_range, message_of
from cogrnav.evaluate.agents import OracleAgent, Policy, RandomAgent
from cogrnav.evaluate.metrics import print_summary, summarize, write_records
from cogrnav.evaluate.runner import evaluate
from cogrnav.offline.errors import DatasetError
from cogrnav.offline.reader import OfflineDataset

log = logging.getLogger(__name__)


@dataclass
class EvalConfig:
    """Evaluate an agent on a fixed episode list: SR / SPL for ALL and L>=5, per room type."""

    data: Path
    """offline dataset root"""
    agent: Literal["random", "oracle", "checkpoint"] = "checkpoint"
    """random (uniform actions), oracle (shortest path), or a trained checkpoint"""
    split: str = "test"
    """split to evaluate (val selects checkpoints, test reports)"""
    episodes_out: Path | None = None
    """write per-episode records here (JSON lines); default runs/eval-{agent}-{split}.jsonl"""
    checkpoint: Path | None = None
    """checkpoint file for --agent checkpoint"""
    max_episodes: int | None = None
    """evaluate only N episodes of the list, balanced across room types and scenes (not the first
    N, which in a list ordered by room type would all be kitchens)"""
    seed: int = 0
    """seed of the random agent and of the episode list when ROOT/episodes/{split}.jsonl is absent"""
    num_envs: int = 32
    """episodes run in parallel"""
    max_steps: int | None = None
    """override the episode cap (default 100, 200 LivingRoom, 500 apartments)"""
    device: str = "cpu"
    """torch device of the checkpoint policy: auto (CUDA when available), cpu, cuda, cuda:N"""
    amp: Literal["off", "auto", "bf16"] = "off"
    """checkpoint policy: ``off`` = float32, the reference evaluation (records identical to the
    full-observation evaluator); ``bf16`` / ``auto`` (bf16 where the hardware has bf16 units)
    = bf16 autocast, ~1.5x faster on an AMX CPU (docs/benchmarks.md); a logit tie within bf16
    rounding can then pick another action"""
    decode: Literal["greedy", "sample"] = "greedy"
    """checkpoint policy: ``greedy`` = argmax actions (VTNet's evaluation, the reported tables);
    ``sample`` = actions drawn from pi(.|s) with --seed (SAVN's evaluation). A policy whose
    P(Done) at the goal is never its largest scores 0 greedy and can still succeed sampled"""
    progress: bool = True
    """show a progress bar (stderr); --no-progress hides it"""
    quiet: bool = False
    """print only the results table, warnings and errors: no status lines, no progress bar"""

    def validate(self) -> None:
        """Range-check counts and reject conflicting flags (:class:`~cogrnav.errors.UsageError`)."""
        check_range("--num-envs", self.num_envs, none_ok=False)
        check_range("--max-episodes", self.max_episodes)
        check_range("--max-steps", self.max_steps)
        if self.agent != "checkpoint" and self.checkpoint is not None:
            raise UsageError(
                f"--checkpoint is only used by --agent checkpoint; --agent {self.agent} would "
                f"ignore it (drop --checkpoint, or pass --agent checkpoint)"
            )
        if self.agent == "checkpoint" and self.checkpoint is None:
            raise UsageError(
                "--agent checkpoint needs --checkpoint PATH (a .pt file or run folder)"
            )
        if self.agent != "checkpoint" and self.decode != "greedy":
            raise UsageError(
                f"--decode is a checkpoint policy's option; --agent {self.agent} has no "
                f"pi(.|s) to sample (drop --decode, or pass --agent checkpoint)"
            )


def load_checkpoint_policy(path: Path, device: str) -> Policy:
    """``cogrnav.train.policy.load_policy`` imported lazily (the trainer provides it)."""
    try:
        from cogrnav.train.policy import load_policy  # type: ignore[import-not-found]
    except ImportError as e:
        raise SystemExit(
            f"cogrnav eval: --agent checkpoint needs cogrnav.train.policy.load_policy, which is not "
            f"available in this build ({e}). Use --agent random or --agent oracle."
        ) from None
    try:
        policy: Policy = load_policy(path, resolve_device(device))
    except UsageError:
        raise
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"cogrnav eval: cannot load checkpoint {path}: {e}") from None
    return policy


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(EvalConfig, args=argv, prog="cogrnav eval")
    from cogrnav.cli import apply_quiet

    apply_quiet(cfg)
    try:
        cfg.validate()
        resolve_device(cfg.device)
    except UsageError as e:
        print(f"cogrnav eval: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    try:
        ds = OfflineDataset(cfg.data)
        if episode_path(ds.root, cfg.split).exists():
            episodes = load_episode_list(ds.root, cfg.split)
        else:
            episodes = make_episode_list(ds, cfg.split, seed=cfg.seed)
    except (DatasetError, OSError) as e:
        print(f"cogrnav eval: error: {message_of(e)}", file=sys.stderr)
        return EXIT_DATA
    if cfg.max_episodes is not None:  # balanced over room types and scenes, not the first N
        from cogrnav.evaluate.select import episode_subset

        episodes = episode_subset(episodes, cfg.max_episodes)
    if not episodes:
        print(
            f"cogrnav eval: error: split {cfg.split!r} of {ds.root} has no episodes "
            f"({len(ds.split(cfg.split))} scenes); check it with `cogrnav validate {ds.root}`",
            file=sys.stderr,
        )
        return EXIT_DATA
    agent: Any
    if cfg.agent == "random":
        agent = RandomAgent(cfg.seed)
    elif cfg.agent == "oracle":
        agent = OracleAgent()
    else:
        assert cfg.checkpoint is not None  # validate()
        if not cfg.checkpoint.exists():
            print(
                f"cogrnav eval: error: checkpoint {cfg.checkpoint} does not exist", file=sys.stderr
            )
            return EXIT_DATA
        agent = load_checkpoint_policy(cfg.checkpoint, cfg.device)
        from cogrnav.precision import resolve_amp

        agent.amp = resolve_amp(cfg.amp, resolve_device(cfg.device))  # type: ignore[attr-defined]
        agent.set_decode(cfg.decode, cfg.seed)  # type: ignore[attr-defined]
    # Random and oracle ignore observations, so they run on datasets without feature files.
    needs_features = cfg.agent == "checkpoint"
    # View indices + the resident feature store: no per-step copies (the agents here all take it).
    env_cfg = EnvConfig.for_eval(cfg.split, obs_features=needs_features, observations="indices")
    try:
        records = evaluate(
            ds, cfg.split, agent, episodes=episodes, max_steps=cfg.max_steps,
            num_envs=cfg.num_envs, progress=cfg.progress, config=env_cfg,
        )  # fmt: skip
    except (DatasetError, OSError) as e:
        print(f"cogrnav eval: error: {message_of(e)}", file=sys.stderr)
        return EXIT_DATA
    out = cfg.episodes_out or Path("runs") / f"eval-{cfg.agent}-{cfg.split}.jsonl"
    write_records(out, records)
    print_summary(
        summarize(records),
        title=f"{cfg.agent} on {ds.root} / {cfg.split} ({len(records)} episodes"
        + (f", sampled actions, seed {cfg.seed})" if cfg.decode == "sample" else ")"),
    )
    log.info(f"per-episode records: {out}")
    return 0
