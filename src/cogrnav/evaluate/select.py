"""Checkpoint selection as in the paper (§IV-A): score every checkpoint on val, test the best.

For a run folder, every ``checkpoints/ckpt_*.pt`` is evaluated greedily (argmax actions) on the
validation split's fixed episode list; the checkpoint with the highest SR (ties: higher SPL, then
the later checkpoint) is then evaluated on the test split. Writes::

    RUN/eval/val_<ckpt>.jsonl     per-episode records of every checkpoint on val
    RUN/eval/test_<ckpt>.jsonl    per-episode records of the selected checkpoint on test
    RUN/eval/summary.json         per-checkpoint val summaries, the choice, its test summary

A checkpoint already scored (its jsonl exists) is not evaluated again unless ``--force``, so
calling this after more training only scores the new checkpoints.

    cogrnav eval select --run runs/cogr        (or python -m cogrnav.evaluate.select --run ...)
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from cogrnav.envs.episodes import Episode, episode_path, load_episode_list, make_episode_list
from cogrnav.evaluate.metrics import read_records, summarize, write_records
from cogrnav.offline.io import write_json_atomic


@dataclass
class SelectConfig:
    """Score a run's checkpoints on val, pick the best SR, score it on test."""

    run: Path
    """Run folder (has checkpoints/ and config.json)."""
    data: Path | None = None
    """Dataset root; default: the run's training dataset (config.json ``data``)."""
    val_split: str = "val"
    """Split that selects the checkpoint."""
    test_split: str = "test"
    """Split the selected checkpoint is reported on."""
    select_split: Literal["val", "test"] = "val"
    """Which split's SR picks the checkpoint. ``val`` is the paper's rule for its own models;
    ``test`` reproduces §IV-A's choice of the PR teacher ("highest SR on the test scenes")."""
    episodes: int | None = None
    """Use only this many episodes per split (balanced over room types); None: the whole list."""
    max_steps: int | None = None
    """Override the evaluation episode cap (default: 100, LivingRoom 200, apartments 500)."""
    num_envs: int = 32
    """Episodes evaluated in parallel."""
    device: str = "cpu"
    """Torch device of the policies (``auto``: CUDA when available)."""
    force: bool = False
    """Re-evaluate checkpoints that already have a jsonl."""
    progress: bool = True
    """Show progress bars."""
    threads: int | None = None
    """torch intra-op threads (None: torch default; 1 is fastest for small models on busy CPUs)."""

    def validate(self) -> None:
        """Range-check the counts (:class:`~cogrnav.errors.UsageError` naming the flag)."""
        from cogrnav.errors import check_range

        check_range("--num-envs", self.num_envs, none_ok=False)
        check_range("--episodes", self.episodes)
        check_range("--max-steps", self.max_steps)
        check_range("--threads", self.threads)


def _round_robin(groups: list[list[Episode]]) -> list[Episode]:
    """Interleave lists: the first of each, then the second of each, ..."""
    out: list[Episode] = []
    for i in range(max((len(g) for g in groups), default=0)):
        out += [g[i] for g in groups if i < len(g)]
    return out


def episode_subset(episodes: list[Episode], n: int | None) -> list[Episode]:
    """``n`` episodes balanced across room types, and within a room type across its scenes.

    Round-robin over room types (in order of first appearance); each room type's episodes are
    themselves interleaved over its scenes, so a cut never takes one room type (or one scene)
    first. Every ``cogrnav`` path that evaluates "N episodes" (``--max-episodes``,
    ``eval_episodes``, ``select --episodes``, the report's Random agent) goes through here. Returns
    them in list (id) order; all of them when ``n`` is None or not smaller than the list.
    """
    if n is None or n >= len(episodes):
        return episodes
    by_room: dict[str, dict[str, list[Episode]]] = {}
    for e in episodes:
        by_room.setdefault(e.room_type, {}).setdefault(e.scene, []).append(e)
    per_room = [_round_robin(list(scenes.values())) for scenes in by_room.values()]
    return sorted(_round_robin(per_room)[: max(n, 0)], key=lambda e: e.id)


def fixed_episodes(data: Path, split: str, n: int | None) -> list[Episode]:
    """The split's fixed episode list (ROOT/episodes/{split}.jsonl, else made from seed 0)."""
    from cogrnav.offline.reader import OfflineDataset

    if episode_path(data, split).exists():
        eps = load_episode_list(data, split)
    else:
        eps = make_episode_list(OfflineDataset(data), split, seed=0)
    return episode_subset(eps, n)


def headline(summary: dict[str, Any]) -> dict[str, float]:
    """``{"sr", "spl", "sr_l5", "spl_l5"}`` of a :func:`cogrnav.evaluate.metrics.summarize`."""
    o = summary["overall"]
    return {
        "sr": o["all"]["sr"],
        "spl": o["all"]["spl"],
        "sr_l5": o["l5"]["sr"],
        "spl_l5": o["l5"]["spl"],
    }


def _score(
    ckpt: Path, data: Path, split: str, eps: list[Episode], cfg: SelectConfig, out: Path
) -> list[dict[str, Any]]:
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.train.builder import resolve_device
    from cogrnav.train.policy import load_policy

    if out.is_file() and not cfg.force:
        old = read_records(out)
        # Reuse only a scoring of exactly these episodes (a different --episodes re-scores).
        if sorted(int(r["id"]) for r in old) == sorted(e.id for e in eps):
            return old
    policy = load_policy(ckpt, resolve_device(cfg.device))
    recs = evaluate(
        data,
        split,
        policy,
        episodes=eps,
        max_steps=cfg.max_steps,
        num_envs=cfg.num_envs,
        progress=cfg.progress,
    )
    for r in recs:
        r["checkpoint"] = ckpt.name
    write_records(out, recs)
    return recs


def _key(h: dict[str, float], frames: int) -> tuple[float, float, int]:
    nan_low = [(-1.0 if v != v else v) for v in (h["sr"], h["spl"])]  # NaN (no episodes) sorts last
    return nan_low[0], nan_low[1], frames


def select(cfg: SelectConfig) -> dict[str, Any]:
    """Run the selection for ``cfg.run``; returns (and writes) ``RUN/eval/summary.json``."""
    from cogrnav.errors import DataError
    from cogrnav.train.checkpoint import checkpoint_frames, list_checkpoints
    from cogrnav.train.config import TrainConfig

    cfg.validate()
    run = Path(cfg.run)
    if not run.is_dir():
        raise DataError(f"--run {run}: no such run folder")
    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)
    ckpts = list_checkpoints(run)
    if not ckpts:
        raise FileNotFoundError(f"{run}: no checkpoints under {run / 'checkpoints'}; train first")
    data = cfg.data
    if data is None:
        if not (run / "config.json").is_file():
            raise FileNotFoundError(f"{run}: no config.json; pass --data DATASET")
        data = TrainConfig.load(run / "config.json").data
    ev = run / "eval"
    sel_split = cfg.val_split if cfg.select_split == "val" else cfg.test_split
    sel_eps = fixed_episodes(data, sel_split, cfg.episodes)
    scored: list[dict[str, Any]] = []
    for ck in ckpts:
        recs = _score(ck, data, sel_split, sel_eps, cfg, ev / f"{sel_split}_{ck.stem}.jsonl")
        summ = summarize(recs)
        scored.append(
            {
                "checkpoint": f"checkpoints/{ck.name}",
                "frames": checkpoint_frames(ck),
                sel_split: summ,
                "headline": headline(summ),
            }
        )
    best = max(scored, key=lambda s: _key(s["headline"], s["frames"]))
    best_path = run / best["checkpoint"]
    result: dict[str, Any] = {
        "run": str(run),
        "data": str(data),
        "select_split": sel_split,
        "episodes": len(sel_eps),
        "checkpoints": scored,
        "best_checkpoint": best["checkpoint"],
        "best_checkpoint_path": str(best_path.resolve()),
        "best_frames": best["frames"],
        "best_" + sel_split: best["headline"],
    }
    # Only the selected checkpoint is scored on test (reused when test also selected it).
    test_eps = fixed_episodes(data, cfg.test_split, cfg.episodes)
    test_file = ev / f"{cfg.test_split}_{best_path.stem}.jsonl"
    recs = _score(best_path, data, cfg.test_split, test_eps, cfg, test_file)
    result["test_split"] = cfg.test_split
    result["test_file"] = f"eval/{test_file.name}"
    result["test"] = summarize(recs)
    result["test_headline"] = headline(result["test"])
    write_json_atomic(ev / "summary.json", result, indent=1)
    return result


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(SelectConfig, args=argv, prog="cogrnav-select", description=__doc__)
    from cogrnav.errors import EXIT_DATA, EXIT_USAGE, DataError, UsageError, message_of
    from cogrnav.offline.errors import DatasetError

    try:
        res = select(cfg)
    except UsageError as e:
        print(f"cogrnav select: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (DatasetError, DataError, OSError, ValueError) as e:  # missing / unreadable files
        print(f"cogrnav select: error: {message_of(e)}", file=sys.stderr)
        return EXIT_DATA
    from cogrnav.evaluate.metrics import print_summary

    h = res["best_" + res["select_split"]]
    print(
        f"best {res['best_checkpoint']} ({res['select_split']} SR {100 * h['sr']:.2f}, SPL {100 * h['spl']:.2f})"
    )
    print_summary(
        res["test"], title=f"{res['run']}: {res['best_checkpoint']} on {res['test_split']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
