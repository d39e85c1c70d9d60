"""Programmatic entry points: :func:`train` (one run) and :func:`train_pr` (PR's two stages).

``cogrnav train`` (:mod:`cogrnav.train.cli`) and ``cogrnav run`` call these; tests do too.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from cogrnav.train.aids import aids_footnote, run_aids
from cogrnav.train.common import TrainingDiverged
from cogrnav.train.config import TrainConfig
from cogrnav.train.run import RunDir, git_hash, now_iso, read_run_info, system_info

# Fields a resumed run takes from the command line; everything else comes from RUN/config.json.
RESUME_OVERRIDES: tuple[str, ...] = (
    "total_frames",
    "total_episodes",
    "progress",
    "quiet",
    "device",
    "threads",
    "resume",
    "force",
)
# Stored paths a resumed run takes from the command line only when the stored one is gone (the
# dataset or prior was moved); otherwise the stored path wins.
RESUME_PATHS: tuple[str, ...] = ("data", "prior", "teacher")


def is_run_folder(out: Path) -> bool:
    """Whether ``out`` holds a cogrnav training run (a config, run record or checkpoints)."""
    out = Path(out)
    return (
        (out / "config.json").is_file()
        or (out / "run.json").is_file()
        or (out / "checkpoints").is_dir()
    )


def absolute_paths(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with its data / out / prior / teacher paths made absolute (stored in config.json,
    so that ``--resume`` and ``cogrnav select`` work from any working directory)."""
    over: dict[str, Any] = {}
    for name in ("data", "out", "prior", "teacher"):
        v = getattr(cfg, name)
        if v is not None and str(v) not in ("", "."):
            over[name] = Path(v).expanduser().absolute()
    return dataclasses.replace(cfg, **over)


def merge_for_resume(
    stored: TrainConfig, given: TrainConfig, explicit: set[str] | None
) -> tuple[TrainConfig, list[str]]:
    """The config of a resumed run: ``stored`` plus the allowed overrides from ``given``.

    ``explicit`` names the fields set on the command line (None: take every allowed field from
    ``given``). Returns the merged config and the names of given fields that were ignored.
    """
    over: dict[str, Any] = {}
    ignored: list[str] = []
    for f in dataclasses.fields(TrainConfig):
        name = f.name
        if explicit is not None and name not in explicit:
            continue
        new, old = getattr(given, name), getattr(stored, name)
        if name in RESUME_OVERRIDES:
            over[name] = new
        elif name in RESUME_PATHS and new is not None and str(new) not in ("", "."):
            if old is None or not Path(old).exists() or Path(new).absolute() == Path(old):
                over[name] = new  # the stored path is gone: the command line says where it went
            elif new != old:
                ignored.append(name)
        elif new != old and name not in ("out", "preset"):
            if name == "max_episode_steps" and new is None:
                continue  # unset = the family's cap, which the stored config holds resolved
            ignored.append(name)
    over["resume"] = True
    for name in ("progress", "quiet"):  # this invocation's console, never the stored run's
        over[name] = getattr(given, name)
    return dataclasses.replace(stored, **over), ignored


def dataset_family(data: Path) -> str:
    """The scene family of a dataset (``dataset.json`` ``family``; the lineage's real offline
    data without one is AI2-Thor)."""
    import json

    try:
        fam = json.loads((Path(data) / "dataset.json").read_text()).get("family")
    except (OSError, ValueError, AttributeError):
        fam = None
    return str(fam) if fam else "ithor"


def train_inputs(cfg: TrainConfig, teacher: Path | str | None = None) -> dict[str, Any]:
    """What a run was trained from besides its config (run.json ``inputs``): the dataset's
    identity and the sha256 of the prior file and of the PR teacher checkpoint. ``cogrnav run``
    reuses a finished run only while these and the config are unchanged."""
    from cogrnav.fingerprint import dataset_id, file_sha256

    return {
        "data": dataset_id(cfg.data),
        "prior_sha256": file_sha256(cfg.prior),
        "teacher_sha256": file_sha256(teacher),
    }


def _run_info(cfg: TrainConfig, trainer: Any) -> dict[str, Any]:
    from cogrnav.offline.reader import OfflineDataset

    try:
        family = OfflineDataset(cfg.data).family.name
    except Exception:  # the trainer already opened it; this is only provenance
        family = "?"
    return {
        "variant": cfg.variant,
        "pr": cfg.teacher is not None,
        "teacher": getattr(trainer, "teacher_path", None),
        "prior": getattr(trainer, "prior_provenance", None),
        "seed": cfg.seed,
        "family": family,
        "data": str(cfg.data),
        "trainer": cfg.trainer,
        "preset": cfg.preset,
        "tags": cfg.tags,
        "git": git_hash(),
        "system": system_info(),
        "model_build": getattr(trainer, "model_build", None),
        "inputs": train_inputs(cfg, getattr(trainer, "teacher_path", None)),
        "aids": run_aids(
            cfg, getattr(trainer, "model_build", None), getattr(trainer, "prior_provenance", None)
        ),
    }


def train(cfg: TrainConfig, explicit: set[str] | None = None, echo: bool = True) -> dict[str, Any]:
    """Train one run into ``cfg.out``; returns the final counters (frames, episodes, checkpoint).

    Raises :class:`TrainingDiverged` on NaN/inf (the last good checkpoint stays intact).
    With ``resume`` the stored ``out/config.json`` is loaded *before* validating, so
    ``cogrnav train --out R --resume`` needs no other flag; a resume without a run there is a
    :class:`~cogrnav.errors.UsageError`.
    """
    from cogrnav.errors import DataError, UsageError, check_out_dir
    from cogrnav.train.checkpoint import latest_checkpoint

    out = Path(cfg.out)
    if cfg.resume:
        if not (out / "config.json").is_file():
            raise UsageError(
                f"--resume: {out} holds no cogrnav run (no config.json); drop --resume to start "
                f"a new run there, or pass the --out of the run to continue"
            )
        try:
            stored = TrainConfig.load(out / "config.json")
        except (ValueError, TypeError, OSError) as e:
            raise DataError(f"{out / 'config.json'}: cannot be read ({e})") from None
        cfg, ignored = merge_for_resume(stored, cfg, explicit)
        cfg = dataclasses.replace(cfg, out=out)
    else:
        ignored = []
        check_out_dir(out, cfg.force, is_run_folder(out))
        if latest_checkpoint(out) is not None:
            raise FileExistsError(
                f"run folder {out} already has checkpoints; pass --resume to continue it or choose "
                f"another --out"
            )
    cfg.validate()
    cfg = absolute_paths(cfg)
    if cfg.quiet:  # warnings and errors only: no bar either
        cfg = dataclasses.replace(cfg, progress=False)
    for name in ("data", "prior", "teacher"):
        v = getattr(cfg, name)
        if v is not None and not Path(v).exists():
            flag = "--" + name
            raise DataError(
                f"{flag} {v} does not exist"
                + (
                    f" (stored in {out / 'config.json'}; if it moved, resume with {flag} NEW_PATH)"
                    if cfg.resume
                    else ""
                )
            )
    if cfg.max_episode_steps is None:  # the family's training cap, stored resolved
        cfg = cfg.resolved_for(dataset_family(cfg.data))
    out = Path(cfg.out)
    fresh = latest_checkpoint(out) is None

    if cfg.trainer == "batched":
        from cogrnav.train.builder import resolve_device
        from cogrnav.train.distributed import init_distributed, shutdown

        info = init_distributed(resolve_device(cfg.device))
    else:
        from cogrnav.train.distributed import DistInfo, launched_by_torchrun

        if launched_by_torchrun():
            raise ValueError(
                "TrainConfig.trainer='a3c' runs its own worker processes; do not launch it with torchrun"
            )
        info = DistInfo()
        shutdown = None  # type: ignore[assignment]

    run = RunDir(out, is_main=info.is_main, echo=echo)
    if fresh:
        run.resume_at(0)  # a fresh start: forget metrics rows of a dead run that never checkpointed
    try:
        if ignored:
            run.log.info(
                f"--resume: using the run's stored values for {ignored} (command line ignored)"
            )
        if info.is_main:
            cfg.save(out / "config.json")
        run.log.info(
            f"train {cfg.variant} ({cfg.trainer}) on {cfg.data} -> {out}"
            + (f" with teacher {cfg.teacher}" if cfg.teacher else "")
            + (f" [world {info.world_size}]" if info.enabled else "")
        )
        trainer: Any
        if cfg.trainer == "batched":
            from cogrnav.train.batched import BatchedTrainer

            trainer = BatchedTrainer(cfg, run, info)
        else:
            from cogrnav.train.a3c import A3CTrainer

            trainer = A3CTrainer(cfg, run)
        info_now = _run_info(cfg, trainer)
        run.log.info(aids_footnote([info_now["aids"]]))
        run.write_run_info(
            {
                **info_now,
                "status": "running",
                "error": None,
                "started": now_iso(),
                "pid": os.getpid(),
            }
        )
        try:
            result = trainer.train()
        except TrainingDiverged as e:
            run.log.info(f"STOPPED: {e}")
            run.write_run_info({"status": "diverged", "error": str(e), "ended": now_iso()})
            raise
        except KeyboardInterrupt:
            run.write_run_info({"status": "interrupted", "ended": now_iso()})
            raise
        finally:
            trainer.close()
        run.write_run_info({"status": "done", "ended": now_iso(), "result": result})
        run.log.info(
            f"done: {result['frames']} frames, {result['episodes']} episodes, "
            f"{result['fps']:.0f} frames/s; checkpoint {result['checkpoint']}"
        )
        return result
    except (TrainingDiverged, KeyboardInterrupt):
        raise  # run.json already says diverged / interrupted
    except BaseException as e:
        # Any other crash (in the trainer's constructor, a step, a checkpoint write, close()).
        run.write_run_info(
            {"status": "failed", "error": f"{type(e).__name__}: {e}", "ended": now_iso()}
        )
        raise
    finally:
        run.close()
        if shutdown is not None:
            shutdown(info)


def choose_teacher(stage1: Path, how: str, cfg: TrainConfig) -> Path:
    """The stage-1 checkpoint that becomes PR's frozen teacher (see TrainConfig.teacher_select)."""
    from cogrnav.train.checkpoint import latest_checkpoint

    if how == "last":
        ckpt = latest_checkpoint(stage1)
        if ckpt is None:
            raise FileNotFoundError(f"PR stage 1 ({stage1}) wrote no checkpoint")
        return ckpt
    from cogrnav.evaluate.select import SelectConfig, select

    if how not in ("val", "test"):
        raise ValueError(f"TrainConfig.teacher_select={how!r}: use val, test or last")

    summary = select(
        SelectConfig(
            run=stage1,
            data=cfg.data,
            episodes=cfg.eval_episodes,
            max_steps=cfg.eval_max_steps,
            select_split="val" if how == "val" else "test",
            decode=cfg.eval_decode,
            device=cfg.device,
            progress=cfg.progress,
            threads=cfg.threads,
        )
    )
    return Path(summary["best_checkpoint_path"])


def split_budget(total: int | None, fraction: float) -> tuple[int | None, int | None]:
    """PR's budget ``total`` divided: ``round(total * fraction)`` for stage 1 (at least 1), the
    rest for stage 2 (at least 1). None (no budget of that kind) stays None for both."""
    if total is None:
        return None, None
    if total < 2:
        return total, total
    s1 = min(total - 1, max(1, round(total * fraction)))
    return s1, total - s1


def pr_stage_configs(cfg: TrainConfig) -> tuple[TrainConfig, TrainConfig]:
    """The configs of PR's stage 1 (``teacher_variant`` into ``out/stage1``) and stage 2
    (``variant`` into ``out/stage2``, teacher not yet set), with the run's ``total_episodes``
    and ``total_frames`` divided between them by ``pr_stage1_fraction`` (§IV-A: "a total of 6
    million episodes" for PR, docs/paper-mapping.md item 22)."""
    out = Path(cfg.out)
    f1, f2 = split_budget(cfg.total_frames, cfg.pr_stage1_fraction)
    assert f1 is not None and f2 is not None  # total_frames is always set
    e1, e2 = split_budget(cfg.total_episodes, cfg.pr_stage1_fraction)
    if getattr(cfg, "pr_budget", "total") == "per_stage":  # every stage the whole budget
        f1 = f2 = cfg.total_frames
        e1 = e2 = cfg.total_episodes
    s1 = dataclasses.replace(
        cfg, variant=cfg.teacher_variant, teacher=None, out=out / "stage1",
        total_frames=f1, total_episodes=e1,
    )  # fmt: skip
    s2 = dataclasses.replace(cfg, out=out / "stage2", total_frames=f2, total_episodes=e2)
    return s1, s2


def train_pr(
    cfg: TrainConfig, explicit: set[str] | None = None, echo: bool = True
) -> dict[str, Any]:
    """Policy Regularization (§III-D): stage 1 trains ``teacher_variant`` (gal_tvd) into
    ``out/stage1``; stage 2 trains ``variant`` (cogr_tvd) into ``out/stage2`` with the frozen
    stage-1 policy as Q in Eq. (9); the budget is divided between them (:func:`pr_stage_configs`).
    With ``resume`` a finished stage is skipped."""
    from cogrnav.models import ModelConfig

    if ModelConfig.preset(cfg.teacher_variant).uses_commonsense:
        raise ValueError(
            f"TrainConfig.teacher_variant={cfg.teacher_variant!r}: PR's teacher must be commonsense-free "
            f"(gal_tvd or baseline)"
        )
    from cogrnav.errors import UsageError, check_out_dir

    out = Path(cfg.out)
    ours = (out / "pr.json").is_file() or (out / "stage1").is_dir() or (out / "stage2").is_dir()
    if cfg.resume and not ours:
        raise UsageError(
            f"--resume: {out} holds no PR run (no stage1/); drop --resume to start one there"
        )
    check_out_dir(out, cfg.force or cfg.resume, ours)
    if cfg.resume:
        # `cogrnav train pr --out R --resume` alone: the dataset and prior come from the stages.
        over: dict[str, Any] = {}
        for stage in ("stage2", "stage1"):
            if (out / stage / "config.json").is_file():
                st = TrainConfig.load(out / stage / "config.json")
                if str(cfg.data) in ("", ".") and "data" not in over:
                    over["data"] = st.data
                if cfg.prior is None and st.prior is not None and "prior" not in over:
                    over["prior"] = st.prior
        cfg = dataclasses.replace(cfg, **over)
    cfg.validate()
    s1, s2_base = pr_stage_configs(cfg)
    r1: dict[str, Any]
    if cfg.resume and read_run_info(s1.out).get("status") == "done":
        r1 = read_run_info(s1.out)["result"]
    else:
        r1 = train(
            dataclasses.replace(s1, resume=cfg.resume and (s1.out / "config.json").is_file()),
            explicit,
            echo,
        )
    teacher = choose_teacher(s1.out, cfg.teacher_select, cfg)
    s2 = dataclasses.replace(s2_base, teacher=teacher)
    r2 = train(
        dataclasses.replace(s2, resume=cfg.resume and (s2.out / "config.json").is_file()),
        explicit,
        echo,
    )
    from cogrnav.offline.io import write_json_atomic

    write_json_atomic(
        out / "pr.json",
        {"kind": "pr", "stage1": "stage1", "stage2": "stage2", "teacher": str(teacher),
         "teacher_select": cfg.teacher_select,
         "budget": {"total_frames": cfg.total_frames, "total_episodes": cfg.total_episodes,
                    "stage1_fraction": cfg.pr_stage1_fraction,
                    "stage1": {"total_frames": s1.total_frames,
                               "total_episodes": s1.total_episodes},
                    "stage2": {"total_frames": s2.total_frames,
                               "total_episodes": s2.total_episodes}},
         "stage1_result": r1, "stage2_result": r2},
        indent=1,
    )  # fmt: skip
    return {"stage1": r1, "stage2": r2, "teacher": str(teacher)}
