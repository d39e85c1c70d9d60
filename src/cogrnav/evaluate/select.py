"""Checkpoint selection as in the paper (§IV-A): score every checkpoint on val, test the best.

For a run folder, every ``checkpoints/ckpt_*.pt`` is evaluated greedily (argmax actions; with
``--decode sample`` actions drawn from pi(.|s), seeded) on the validation split's fixed episode
list; the checkpoint with the highest SR (ties: higher SPL, then the later checkpoint) is then
evaluated on the test split. Writes::

    RUN/eval/val_<ckpt>.jsonl     per-episode records of every checkpoint on val
    RUN/eval/test_<ckpt>.jsonl    per-episode records of the selected checkpoint on test
    RUN/eval/summary.json         per-checkpoint val summaries, the choice, its test summary

(``val_<ckpt>.sample.jsonl`` ... ``summary.sample.json`` under ``--decode sample``.)

A checkpoint already scored is not evaluated again unless ``--force``, so calling this after more
training only scores the new checkpoints. "Already scored" means that its jsonl exists *and* its
``{split}_<ckpt>.inputs.json`` says it was produced by exactly this checkpoint file (sha256),
dataset, split, episode list and evaluation cap; otherwise it is re-scored, with a line saying
what changed.
``summary.json`` records the same (``inputs``), so ``cogrnav report`` re-selects a run whose
checkpoints or cap changed since (:func:`stale_summary`).

    cogrnav select --run runs/cogr        (or python -m cogrnav.evaluate.select --run ...)
"""

from __future__ import annotations

import json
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
    """Show progress bars (stderr); ``--no-progress`` hides them."""
    quiet: bool = False
    """Print only the results, warnings and errors: no progress bars."""
    threads: int | None = None
    """torch intra-op threads (None: torch default; 1 is fastest for small models on busy CPUs)."""
    decode: Literal["greedy", "sample"] = "greedy"
    """How every checkpoint is scored: ``greedy`` = argmax actions (VTNet's evaluation);
    ``sample`` = actions drawn from pi(.|s) with seed ``decode_seed`` (SAVN's). Sampled records
    are kept apart (``val_<ckpt>.sample.jsonl``)."""
    decode_seed: int = 0
    """Seed of the sampled actions (``--decode sample``)."""
    also_decode: Literal["none", "greedy", "sample"] = "none"
    """Also score the selected checkpoint on test with this decoding (``summary.json``
    ``test_also``; never used to choose)."""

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


def _note(msg: str) -> None:
    import logging

    logging.getLogger(__name__).warning(f"cogrnav select: {msg}")


def _cap(max_steps: int | None) -> dict[str, Any]:
    """The evaluation cap as recorded: the override, or the runner's per-room defaults."""
    if max_steps is not None:
        return {"max_steps": int(max_steps)}
    from cogrnav.envs.core import EVAL_MAX_STEPS

    return {"max_steps": None, "default_caps": dict(EVAL_MAX_STEPS)}


def inputs_path(records: Path) -> Path:
    """The fingerprint beside a records file: ``val_X.jsonl`` -> ``val_X.inputs.json``."""
    return records.with_name(records.stem + ".inputs.json")


def _decoding(decode: str, seed: int = 0) -> dict[str, Any]:
    """The decoding as recorded: nothing for greedy (fingerprints of earlier versions stay
    valid), the mode and its seed for sampling."""
    return {} if decode == "greedy" else {"decode": decode, "decode_seed": int(seed)}


def records_file(ev: Path, split: str, ckpt: Path, decode: str = "greedy") -> Path:
    """``ev/{split}_{ckpt}.jsonl`` (greedy) or ``ev/{split}_{ckpt}.{decode}.jsonl``."""
    tail = "" if decode == "greedy" else f".{decode}"
    return ev / f"{split}_{ckpt.stem}{tail}.jsonl"


def scoring_inputs(
    ckpt: Path, data: Path, split: str, eps: list[Episode], max_steps: int | None,
    sha: str | None = None, decode: str = "greedy", decode_seed: int = 0,
) -> dict[str, Any]:  # fmt: skip
    """What produces the records of one scoring (compared before a records file is reused)."""
    from cogrnav.fingerprint import dataset_id, file_sha256, json_sha256

    return {
        "checkpoint": ckpt.name,
        "checkpoint_sha256": sha or file_sha256(ckpt),
        "data": dataset_id(data),
        "split": split,
        **_cap(max_steps),
        "episodes": len(eps),
        "episodes_sha256": json_sha256([e.to_json() for e in eps]),
        **_decoding(decode, decode_seed),
    }


def _score(
    ckpt: Path, data: Path, split: str, eps: list[Episode], cfg: SelectConfig, out: Path,
    sha: str | None = None, decode: str | None = None,
) -> list[dict[str, Any]]:  # fmt: skip
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.fingerprint import differences, read_inputs
    from cogrnav.train.builder import resolve_device
    from cogrnav.train.policy import load_policy

    decode = decode or cfg.decode
    want = scoring_inputs(ckpt, data, split, eps, cfg.max_steps, sha, decode, cfg.decode_seed)
    side = inputs_path(out)
    if out.is_file() and not cfg.force:
        have = read_inputs(side)
        # Reuse only a scoring by this very checkpoint, dataset, episode list and cap.
        if have == want:
            return read_records(out)
        why = (
            "no record of what produced it" if have is None else "; ".join(differences(have, want))
        )
        _note(f"re-scoring {out.parent.parent.name}/{out.parent.name}/{out.name} ({why})")
    side.unlink(missing_ok=True)  # a killed re-scoring must not leave the old fingerprint
    policy = load_policy(ckpt, resolve_device(cfg.device))
    policy.set_decode(decode, cfg.decode_seed)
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
    write_json_atomic(side, want, indent=1)
    return recs


def summary_inputs(
    data: Path, episodes: int | None, max_steps: int | None, shas: dict[str, str | None],
    decode: str = "greedy", decode_seed: int = 0,
) -> dict[str, Any]:  # fmt: skip
    """The ``inputs`` record of ``summary.json``: every checkpoint's sha256, the dataset, the
    requested number of episodes, the evaluation cap and (when not greedy) the decoding."""
    from cogrnav.fingerprint import dataset_id

    return {
        "checkpoints": dict(sorted(shas.items())),
        "data": dataset_id(data),
        "episodes_requested": episodes,
        **_cap(max_steps),
        **_decoding(decode, decode_seed),
    }


def stale_summary(
    run: Path, episodes: int | None, max_steps: int | None, decode: str = "greedy"
) -> list[str]:
    """Why ``run/eval/summary.json`` no longer describes the run's checkpoints as
    :func:`select` with ``episodes`` / ``max_steps`` would score them (empty: still current).

    A summary written before fingerprints existed is stale. The selection split is not compared
    (a PR teacher's summary was selected on whatever ``teacher_select`` said)."""
    from cogrnav.fingerprint import differences, file_sha256
    from cogrnav.train.checkpoint import list_checkpoints

    try:
        summary = json.loads(summary_file(run, decode).read_text())
    except (OSError, ValueError):
        return [f"no readable eval/{summary_file(run, decode).name}"]
    have = summary.get("inputs")
    if not isinstance(have, dict):
        return ["summary.json has no record of what produced it (written before fingerprints)"]
    shas = {ck.name: file_sha256(ck) for ck in list_checkpoints(Path(run))}
    seed = int(have.get("decode_seed", 0))
    want = summary_inputs(Path(summary.get("data", "")), episodes, max_steps, shas, decode, seed)
    return differences(have, want)


def summary_file(run: Path, decode: str = "greedy") -> Path:
    """``RUN/eval/summary.json`` (greedy) or ``RUN/eval/summary.{decode}.json``."""
    tail = "" if decode == "greedy" else f".{decode}"
    return Path(run) / "eval" / f"summary{tail}.json"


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
    from cogrnav.fingerprint import file_sha256

    shas = {ck.name: file_sha256(ck) for ck in ckpts}
    scored: list[dict[str, Any]] = []
    for ck in ckpts:
        recs = _score(
            ck, data, sel_split, sel_eps, cfg, records_file(ev, sel_split, ck, cfg.decode),
            shas[ck.name],
        )  # fmt: skip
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
        "decode": cfg.decode,
        "episodes": len(sel_eps),
        "checkpoints": scored,
        "best_checkpoint": best["checkpoint"],
        "best_checkpoint_path": str(best_path.resolve()),
        "best_frames": best["frames"],
        "best_" + sel_split: best["headline"],
        "inputs": summary_inputs(
            data, cfg.episodes, cfg.max_steps, shas, cfg.decode, cfg.decode_seed
        ),
    }
    # Only the selected checkpoint is scored on test (reused when test also selected it).
    test_eps = fixed_episodes(data, cfg.test_split, cfg.episodes)
    test_file = records_file(ev, cfg.test_split, best_path, cfg.decode)
    recs = _score(
        best_path, data, cfg.test_split, test_eps, cfg, test_file, shas.get(best_path.name)
    )
    result["test_split"] = cfg.test_split
    result["test_file"] = f"eval/{test_file.name}"
    result["test"] = summarize(recs)
    result["test_headline"] = headline(result["test"])
    if cfg.also_decode not in ("none", cfg.decode):
        also_file = records_file(ev, cfg.test_split, best_path, cfg.also_decode)
        also = _score(
            best_path, data, cfg.test_split, test_eps, cfg, also_file,
            shas.get(best_path.name), cfg.also_decode,
        )  # fmt: skip
        result["test_also"] = {
            "decode": cfg.also_decode,
            "file": f"eval/{also_file.name}",
            "summary": summarize(also),
            "headline": headline(summarize(also)),
        }
    write_json_atomic(summary_file(run, cfg.decode), result, indent=1)
    return result


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(SelectConfig, args=argv, prog="cogrnav select", description=__doc__)
    from cogrnav.cli import apply_quiet

    apply_quiet(cfg)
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
    how = "" if cfg.decode == "greedy" else f", {cfg.decode}d actions"
    print(
        f"best {res['best_checkpoint']} ({res['select_split']} SR {100 * h['sr']:.2f}, SPL {100 * h['spl']:.2f}{how})"
    )
    print_summary(
        res["test"], title=f"{res['run']}: {res['best_checkpoint']} on {res['test_split']}{how}"
    )
    if "test_also" in res:
        a = res["test_also"]
        print_summary(
            a["summary"],
            title=f"{res['run']}: the same checkpoint on {res['test_split']}, {a['decode']} actions",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
