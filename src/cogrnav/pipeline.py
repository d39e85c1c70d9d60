"""``cogrnav run``: the whole pipeline on a preset — the main job.

    cogrnav run --preset quick --out runs/quick

1. bake the preset's embedded dataset           -> OUT/data
2. build the offline prior(s) M                  -> OUT/priors/*.json (+ heatmaps)
3. train baseline, cogr, cogr_tvd and PR (stage 1 gal_tvd, stage 2 cogr_tvd)  -> OUT/runs/*
4. score every checkpoint on val, the best on test; tables I-IV, curves, trajectories -> OUT/report

Every step is resumable: re-running the same command skips what is finished and continues a
killed bake or training run, but only what was made from the same inputs: a prior is rebuilt and
a run is refused, with a message, when its config, dataset or prior file changed
(``cogrnav.fingerprint``). No download and no API key are needed: the default prior is the
offline sentence-embedding stand-in (labelled as such), not an LLM.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import tyro

if TYPE_CHECKING:
    from multiprocessing.connection import Connection

    from cogrnav.train.config import TrainConfig

log = logging.getLogger(__name__)
EXTRA_PRIORS = ("embedding", "scenes", "uniform", "shuffled")
SHUFFLE_SEED = 0  # seed of the shuffled prior's row derangement


@dataclass
class RunConfig:
    """The end-to-end job."""

    out: Path = Path("runs/quick")
    """Output folder (data/, priors/, runs/, report/)."""
    preset: Literal["smoke", "quick", "paper"] = "quick"
    """smoke = seconds (tests), quick = a new user's first job on 2 CPU cores, paper = GPU budgets."""
    family: Literal["ithor", "robothor"] | None = None
    """Scene family to run on: the preset's (AI2-Thor-like) when baking; with --data, the
    dataset's own (``dataset.json`` ``family``), and naming a different one is an error."""
    prior: Literal["embedding", "scenes", "uniform"] = "embedding"
    """Prior used by the COGR models: embedding = offline WEAK STAND-IN for the LLM (MiniLM),
    scenes = visual co-occurrence of the training scenes. For a real LLM build the prior with
    `cogrnav commonsense --source llm ...` and pass it as --prior-file."""
    prior_file: Path | None = None
    """Use this prior file instead of building one (e.g. a GPT-4o mini prior)."""
    extra_priors: list[str] = field(default_factory=list)
    """More prior sources (embedding/scenes/uniform/shuffled) to train cogr_tvd+PR with, for
    Table III. shuffled = the main prior (--prior's, or --prior-file) with its rows permuted
    across targets (seed 0; same values, wrong relations; an ablation beyond the paper), rebuilt
    whenever that file's content changes; uniform = all zeros."""
    variants: list[str] = field(default_factory=lambda: ["baseline", "cogr", "cogr_tvd", "pr"])
    """What to train: model variants and `pr` (gal_tvd teacher + cogr_tvd student)."""
    seeds: list[int] = field(default_factory=lambda: [0])
    """Training seeds (several give 95% intervals in the tables)."""
    trainer: Literal["batched", "a3c"] = "batched"
    """Batched synchronous trainer (fast) or the lineage's Hogwild A3C."""
    jobs: int = 1
    """Training runs at once, each in its own process at 1 torch thread (with the batched
    trainer). 2 on a 2-core machine: two 1-thread runs side by side train faster than one
    after the other (docs/benchmarks.md); the runs are the same as with 1. Progress bars are
    off then; each run logs its own lines."""
    total_frames: int | None = None
    """Override the training preset's frames per run."""
    imitation_frames: int | None = None
    """Override the preset's imitation window (quick: the whole run): the imitation aid applies
    during the first this many frames of each run (each PR stage), then Eq. (10) alone; 0 = no
    imitation at all (the paper's A3C)."""
    checkpoint_every: int | None = None
    """Override the preset's checkpoint interval in frames (quick: 30,000). Every checkpoint is
    scored on val to choose the tested one, so at 1M frames a longer interval saves most of the
    evaluation time."""
    eval_episodes: int | None = None
    """Test/val episodes per evaluation: None = the preset's (quick: 200), 0 = the whole fixed
    list (1,000 for AI2-Thor: 250 per room type, the lineage's protocol)."""
    eval_decode: Literal["greedy", "sample"] = "greedy"
    """How checkpoints are scored (selection, PR's teacher, test): ``greedy`` = argmax actions
    (VTNet's evaluation); ``sample`` = actions drawn from pi(.|s), seeded (SAVN's). Named in
    every table's footnote."""
    eval_also_decode: Literal["none", "greedy", "sample"] = "none"
    """Also score each selected checkpoint on test with this decoding (a report section beside
    the tables; never used to choose)."""
    device: str = "auto"
    """Torch device for training and evaluation."""
    data: Path | None = None
    """Use an already baked dataset instead of baking the preset's."""
    detector: Literal["oracle", "detr"] | None = None
    """Detections of the baked dataset: ``oracle`` (ground-truth boxes, labelled
    ``oracle-detection``; smoke's and quick's default) or ``detr`` (the preset's learned
    detector, trained on the training rooms inside the bake: RT-DETR for quick)."""
    detector_arch: Literal["detr", "rt_detr", "centernet", "centernet_detr"] | None = None
    """With ``--detector detr``: the learned detector's family instead of the preset's;
    ``centernet`` is the dense, non-DETR detector, the best on 2 CPU cores,
    ``centernet_detr`` a two-stage DETR on its peaks."""
    features: Literal["resnet18", "detector"] = "resnet18"
    """The agent's ResNet-18 maps: ``resnet18`` = the dataset's own backbone (self-pretrained);
    ``detector`` = the trunk of the learned dense detector (``--detector detr --detector-arch
    centernet|centernet_detr``), one forward pass writing both files (a shorter bake;
    docs/perception.md, "One pass")."""
    shift: str | None = None
    """Placement shift of the TEST scenes (cogrnav.scenes.SHIFTS), e.g. fig1."""
    split_scheme: Literal["contiguous", "odd_even"] = "contiguous"
    """AI2-Thor val/test scenes: contiguous 21-25 val / 26-30 test (default) or odd/even (the
    split before issue 11; pass it to continue a dataset baked then)."""
    glove_file: Path | None = None
    """GloVe file for the node features (e.g. glove.6B.300d.txt; needed by `--preset paper`,
    whose model uses the paper's 300-d vectors). None: the bundled 50-d vectors."""
    progress: bool = True
    """Progress bars (stderr); ``--no-progress`` hides them."""
    quiet: bool = False
    """Print only the tables, warnings and errors: no status lines, no progress bars."""

    def validate(self) -> None:
        """Range-check the numeric flags (:class:`~cogrnav.errors.UsageError` naming the flag)."""
        from cogrnav.errors import UsageError, check_range

        check_range("--total-frames", self.total_frames)
        check_range("--imitation-frames", self.imitation_frames, low=0)
        check_range("--eval-episodes", self.eval_episodes, low=0)
        check_range("--checkpoint-every", self.checkpoint_every)
        check_range("--jobs", self.jobs)
        if self.jobs > 1 and self.trainer == "a3c":
            raise UsageError("--jobs > 1 needs --trainer batched (A3C runs its own processes)")
        if not self.seeds:
            raise UsageError("--seeds needs at least one seed, e.g. --seeds 0 1")
        for s in self.seeds:
            check_range("--seeds", s, low=0)
        bad_priors = [p for p in self.extra_priors if p not in EXTRA_PRIORS]
        if bad_priors:
            raise UsageError(
                f"--extra-priors {' '.join(bad_priors)}: choose from {' '.join(EXTRA_PRIORS)}"
            )
        from cogrnav.models.config import VARIANTS

        known = (*VARIANTS, "pr")
        bad = [v for v in self.variants if v not in known]
        if bad or not self.variants:
            raise UsageError(
                f"--variants {' '.join(bad) if bad else '(none)'}: choose from {' '.join(known)}"
            )


def _say(msg: str) -> None:
    log.info(f"== {msg} ==")


def build_prior(
    source: str,
    family: str,
    out: Path,
    data: Path,
    quiet: bool = False,
    base: Path | None = None,
) -> Path:
    """Build (or reuse) the prior file of one source.

    ``shuffled`` permutes the rows of the prior file ``base`` (the run's main prior) across
    targets (:func:`cogrnav.commonsense.prior.shuffled_prior`, seed :data:`SHUFFLE_SEED`).

    An existing file is reused only while what built it is unchanged (``PRIOR.inputs.json``:
    source, family and, for ``scenes``, the dataset; for ``shuffled``, the sha256 of ``base``'s
    content and the seed); otherwise it is rebuilt, with a line saying why. A file from before
    these records existed is reused for ``embedding`` / ``uniform`` (its name states all they
    depend on) and rebuilt for ``scenes`` and ``shuffled``."""
    from cogrnav.commonsense.cli import main as commonsense
    from cogrnav.fingerprint import dataset_id, differences, file_sha256, read_inputs
    from cogrnav.offline.io import write_json_atomic

    path = out / f"{source}_{family}.json"
    side = prior_inputs_path(path)
    want: dict[str, object] = {
        "source": source,
        "family": family,
        "data": dataset_id(data) if source == "scenes" else None,
    }
    if source == "shuffled":
        if base is None or not Path(base).is_file():
            raise SystemExit(
                f"cogrnav run: the shuffled prior needs the main prior file to shuffle ({base})"
            )
        want.update(base_sha256=file_sha256(base), shuffle_seed=SHUFFLE_SEED)
    if path.exists():
        have = read_inputs(side)
        if have == want or (have is None and source not in ("scenes", "shuffled")):
            if have is None:
                write_json_atomic(side, want, indent=1)
            return path
        why = (
            f"no record of its {'base prior' if source == 'shuffled' else 'dataset'}"
            if have is None
            else "; ".join(differences(have, want))
        )
        log.warning(f"cogrnav run: rebuilding {path} ({why})")
        side.unlink(missing_ok=True)
    args = ["build", "--source", source, "--family", family, "--out", str(path)]
    args += ["--heatmap", str(path.with_suffix(".png"))]
    if source == "scenes":
        args += ["--data", str(data), "--scenes-allow-unseen"]
    if source == "shuffled":
        args += ["--base", str(base), "--shuffle-seed", str(SHUFFLE_SEED)]
    if quiet:
        args.append("--quiet")
    rc = commonsense(args)
    if rc:
        raise SystemExit(f"cogrnav run: building the {source} prior failed (exit {rc})")
    write_json_atomic(side, want, indent=1)
    return path


def prior_inputs_path(prior: Path) -> Path:
    """``priors/embedding_ithor.json`` -> ``priors/embedding_ithor.inputs.json``."""
    return prior.with_name(prior.stem + ".inputs.json")


# TrainConfig fields that do not change what a run learns (how it is shown or where it runs), and
# the paths, which are compared by content (run.json ``inputs``) instead.
_NOT_COMPARED = (
    "out", "data", "prior", "teacher", "progress", "quiet", "device", "threads", "resume",
    "force", "tags", "preset", "eval_episodes", "eval_max_steps", "eval_also_decode",
)  # fmt: skip


def reuse_problems(run_dir: Path, want: TrainConfig) -> list[str]:
    """Why the run in ``run_dir`` (finished or resumable) is not the run ``want`` (a
    :class:`~cogrnav.train.config.TrainConfig`) describes: config fields and, from run.json
    ``inputs``, the dataset and the prior file's sha256 (for the COGR variants). Empty when it
    is, or when there is no run yet."""
    from cogrnav.fingerprint import differences
    from cogrnav.models.config import ModelConfig
    from cogrnav.train.config import TrainConfig
    from cogrnav.train.launch import dataset_family, train_inputs
    from cogrnav.train.run import read_run_info

    if not (run_dir / "config.json").is_file():
        return []
    try:
        stored = TrainConfig.load(run_dir / "config.json")
    except (ValueError, TypeError, OSError) as e:
        return [f"config.json cannot be read ({e})"]
    want = want.resolved_for(dataset_family(want.data))
    a, b = stored.to_dict(), want.to_dict()
    for d in (a, b):
        for k in _NOT_COMPARED:
            d.pop(k, None)
        d.update({f"model.{k}": v for k, v in d.pop("model").items()})  # name the switch
    problems = differences(a, b)
    rec = read_run_info(run_dir).get("inputs")
    if isinstance(rec, dict):
        now = train_inputs(want)
        keys = ["data"] + (
            ["prior_sha256"] if ModelConfig.preset(want.variant).uses_commonsense else []
        )
        problems += differences({k: rec.get(k) for k in keys}, {k: now[k] for k in keys})
    elif not problems:
        log.warning(
            f"cogrnav run: {run_dir} predates input records; its config matches, its dataset "
            "and prior file cannot be checked"
        )
    return problems


def check_reusable(run_dir: Path, want: TrainConfig) -> None:
    """Refuse (SystemExit with a message) to reuse or resume a run made from other inputs."""
    problems = reuse_problems(run_dir, want)
    if problems:
        raise SystemExit(
            f"cogrnav run: {run_dir} was trained from other inputs than this command asks for "
            f"({'; '.join(problems)}). Delete that folder to train it again, choose another "
            "--out, or repeat the command that made it."
        )


def shared_teacher(main_pr: Path, s1: TrainConfig) -> Path | None:
    """The teacher checkpoint of the finished PR run ``main_pr`` when its stage 1 is the run
    ``s1`` describes (the same commonsense-free training; the prior does not enter it), else
    None (then a PR row trains its own stage 1)."""
    if not (main_pr / "pr.json").is_file() or reuse_problems(main_pr / "stage1", s1):
        return None
    teacher = Path(json.loads((main_pr / "pr.json").read_text()).get("teacher", ""))
    return teacher if teacher.is_file() else None


def train_student(run_dir: Path, s2: TrainConfig, teacher: Path, main_pr: Path) -> None:
    """PR's stage 2 alone into ``run_dir/stage2``, distilled from ``teacher`` (another PR
    row's stage-1 choice); ``run_dir/pr.json`` says whose stage 1 it is."""
    from cogrnav.offline.io import write_json_atomic
    from cogrnav.train.launch import train

    st2 = dataclasses.replace(
        s2, teacher=teacher, resume=(run_dir / "stage2" / "config.json").is_file()
    )
    r2 = train(st2)
    write_json_atomic(
        run_dir / "pr.json",
        {"kind": "pr", "stage1": f"../{main_pr.name}/stage1", "stage2": "stage2",
         "shared_stage1": True, "teacher": str(teacher), "stage2_result": r2},
        indent=1,
    )  # fmt: skip


@dataclass(frozen=True)
class TrainJob:
    """One training run of the pipeline, with everything a worker process needs to do it."""

    name: str
    """Run folder name under OUT/runs (``cogr_s0``, ``pr_shuffled_s1``)."""
    what: str
    """A model variant, or ``pr`` (two stages, or a student of another PR row's teacher)."""
    tcfg: TrainConfig
    """The run's training config (``out`` = the run folder)."""
    out: Path
    """The pipeline's output folder (OUT)."""
    main_pr: Path | None = None
    """For a prior-ablation PR row: the main PR row of its seed, whose stage 1 it shares.
    The scoring after training uses ``tcfg``'s device and progress setting."""

    @property
    def after(self) -> str | None:
        """The job that must finish first: a prior-ablation row waits for its seed's main PR
        row, whose teacher it distils (started together, it would train its own stage 1)."""
        return self.main_pr.name if self.main_pr is not None else None


def _train_job(
    cfg: RunConfig, data: Path, out: Path, name: str, what: str, prior: Path, seed: int
) -> TrainJob | None:
    """The job of run ``{name}_s{seed}``, or None when it is already done. Refuses (SystemExit)
    a run folder made from other inputs now, before any training starts."""
    from cogrnav.train.config import preset as train_preset
    from cogrnav.train.launch import pr_stage_configs
    from cogrnav.train.run import read_run_info

    run_dir = out / "runs" / f"{name}_s{seed}"
    over = {
        "data": data,
        "out": run_dir,
        "prior": prior,
        "seed": seed,
        "trainer": cfg.trainer,
        "device": cfg.device,
        "progress": cfg.progress,
        "quiet": cfg.quiet,
        "tags": {"pipeline": cfg.preset},
    }
    if cfg.total_frames:
        over["total_frames"] = cfg.total_frames
    if cfg.imitation_frames == 0:
        over["imitation_coef"] = 0.0
    elif cfg.imitation_frames is not None:
        over["imitation_frames"] = cfg.imitation_frames
    if cfg.eval_episodes is not None:
        over["eval_episodes"] = cfg.eval_episodes or None
    if cfg.checkpoint_every is not None:
        over["checkpoint_every"] = cfg.checkpoint_every
    over["eval_decode"] = cfg.eval_decode
    over["eval_also_decode"] = cfg.eval_also_decode
    tcfg = train_preset(cfg.preset, **over)
    if cfg.glove_file is not None:
        tcfg = dataclasses.replace(
            tcfg, model=dataclasses.replace(tcfg.model, glove_file=str(cfg.glove_file))
        )
    job = TrainJob(name=run_dir.name, what=what, tcfg=tcfg, out=out)
    if what == "pr":
        s1, s2 = pr_stage_configs(dataclasses.replace(tcfg, out=run_dir))
        check_reusable(run_dir / "stage2", s2)
        if read_run_info(run_dir / "stage2").get("status") == "done":
            return None
        if name != "pr":
            return dataclasses.replace(job, main_pr=out / "runs" / f"pr_s{seed}")
        check_reusable(run_dir / "stage1", s1)
        return job
    tcfg = dataclasses.replace(tcfg, variant=what)
    check_reusable(run_dir, tcfg)
    if read_run_info(run_dir).get("status") == "done":
        return None
    return dataclasses.replace(job, tcfg=tcfg)


def _score_runs(job: TrainJob, *runs: Path) -> None:
    # Each run is scored (val selection, then test) as soon as it is trained, not all at the
    # end: a long study killed or stopped half-way keeps usable results, and the report reuses
    # these summaries (load_run re-selects only a missing or stale one).
    from cogrnav.evaluate.report import ReportConfig, load_run

    rcfg = ReportConfig(
        runs=[], out=job.out / "report", device=job.tcfg.device, progress=job.tcfg.progress
    )
    for r in runs:
        if (r / "checkpoints").is_dir():
            load_run(r, rcfg)


def run_job(job: TrainJob) -> None:
    """Train (or resume) one run of the pipeline, then score it."""
    from cogrnav.train.launch import pr_stage_configs, train, train_pr

    run_dir = Path(job.tcfg.out)
    if job.what != "pr":
        train(dataclasses.replace(job.tcfg, resume=(run_dir / "config.json").exists()))
        _score_runs(job, run_dir)
        return
    s1, s2 = pr_stage_configs(job.tcfg)
    teacher = shared_teacher(job.main_pr, s1) if job.main_pr is not None else None
    if teacher is not None and job.main_pr is not None:
        # The prior ablation's rows share the main PR row's teacher (the same commonsense-free
        # stage 1 of this seed): only the prior differs between them.
        train_student(run_dir, s2, teacher, job.main_pr)
        _score_runs(job, run_dir / "stage2")
        return
    check_reusable(run_dir / "stage1", s1)
    train_pr(dataclasses.replace(job.tcfg, resume=(run_dir / "stage1" / "config.json").exists()))
    _score_runs(job, run_dir / "stage1", run_dir / "stage2")


def _job_process(job: TrainJob, conn: Connection, quiet: bool) -> None:
    """A worker process of :func:`run_parallel`: one job at 1 torch thread; sends back None or
    the exception that stopped it."""
    import torch

    from cogrnav.cli import setup_logging
    from cogrnav.envs.features import share_cpu_stores

    setup_logging(quiet)
    torch.set_num_threads(1)  # the scoring too; training sets its config's threads
    share_cpu_stores()  # one page-cached copy of the features for all the jobs
    try:
        run_job(job)
        conn.send(None)
    except BaseException as e:  # noqa: BLE001 - re-raised by the parent, whatever it is
        try:
            conn.send(e)
        except Exception:  # an exception that does not pickle
            conn.send(RuntimeError(f"{type(e).__name__}: {e}"))
    finally:
        conn.close()


def eta_seconds(took: list[float], pending: int, running: list[float], n: int) -> float:
    """Wall time left for ``pending`` runs not started and the runs ``running`` (their elapsed
    seconds), ``n`` at a time, if each run takes the mean of ``took``: the remaining work spread
    over ``n`` slots, and never less than the longest running run still needs.

    An estimate for the progress line only: a resumed run that had little left finishes early
    and pulls the mean down, so the first estimates of a resumed study are low."""
    if not took:
        return 0.0
    mean = sum(took) / len(took)
    rest = [max(0.0, mean - e) for e in running]
    work = pending * mean + sum(rest)
    return max(work / max(1, n), max(rest, default=0.0))


def run_parallel(jobs: list[TrainJob], n: int, quiet: bool = False) -> None:
    """Run ``jobs`` in order, ``n`` at a time, each in its own (spawned) process at 1 torch
    thread, without progress bars (their lines would interleave), with the features
    memory-mapped so that the processes share one copy (:func:`~cogrnav.envs.features.share_cpu_stores`). A job starts only after the
    job it waits for (:attr:`TrainJob.after`) finished. When one fails, the others still running
    are stopped (a stopped training resumes from its last checkpoint when the command is run
    again) and its error is raised here."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")  # never fork a process that holds torch's thread pools
    pending = [
        dataclasses.replace(j, tcfg=dataclasses.replace(j.tcfg, progress=False)) for j in jobs
    ]
    names = {j.name for j in jobs}
    running: dict[int, tuple[Any, Connection, TrainJob, float]] = {}
    finished: set[str] = set()
    took: list[float] = []  # seconds of each run finished in this invocation
    total = len(jobs)
    try:
        while pending or running:
            for j in list(pending):
                if len(running) >= n:
                    break
                if j.after in names and j.after not in finished:
                    continue
                recv, send = ctx.Pipe(duplex=False)
                p = ctx.Process(target=_job_process, args=(j, send, quiet), name=j.name)
                p.start()
                send.close()
                running[p.sentinel] = (p, recv, j, time.perf_counter())
                pending.remove(j)
                log.info(f"cogrnav run: {j.name} started ({len(running)} running, "
                         f"{len(finished)} of {total} done)")  # fmt: skip
            for sentinel in wait(list(running)):
                p, recv, j, t0 = running.pop(int(sentinel))  # type: ignore[arg-type]
                err = recv.recv() if recv.poll() else None
                p.join()
                if err is None and p.exitcode != 0:
                    err = RuntimeError(f"the process of {j.name} died (exit code {p.exitcode})")
                if err is not None:
                    log.error(f"cogrnav run: {j.name} failed; stopping the other jobs "
                              "(run the same command again to resume them)")  # fmt: skip
                    raise err
                finished.add(j.name)
                now = time.perf_counter()
                took.append(now - t0)
                left = eta_seconds(took, len(pending), [now - r[3] for r in running.values()], n)
                log.info(f"cogrnav run: {j.name} done in {(now - t0) / 60:.1f} min "
                         f"({len(finished)} of {total} done"
                         + (f"; about {left / 60:.0f} min left, an estimate from this "
                            "invocation's runs)" if pending or running else ")"))  # fmt: skip
    finally:
        for p, *_ in running.values():
            p.terminate()
        for p, *_ in running.values():
            p.join()


def run_family(cfg: RunConfig, data: Path) -> str:
    """The scene family the priors are built for: the dataset's, checked against ``--family``.

    Without this a RoboThor-like ``--data`` got the 22-target AI2-Thor prior (the flag's old
    default), so ``cogrnav study core --data <apartments>`` could not run."""
    from cogrnav.errors import UsageError
    from cogrnav.train.launch import dataset_family

    fam = dataset_family(data)
    if cfg.family is not None and cfg.family != fam:
        raise UsageError(
            f"--family {cfg.family}: {Path(data) / 'dataset.json'} says family {fam!r}; "
            f"drop --family (the dataset's is used) or pass --family {fam}"
        )
    return fam


def run(cfg: RunConfig) -> Path:
    """Run the pipeline; returns the report folder."""
    from cogrnav.evaluate.report import ReportConfig, write_report
    from cogrnav.sources.bake import BakeConfig, bake

    cfg.validate()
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
                detector=cfg.detector,
                detector_arch=cfg.detector_arch,
                features=cfg.features,
                progress=cfg.progress,
                quiet=cfg.quiet,
            )
        )
    else:
        data = cfg.data
        if not Path(data).is_dir():
            # before the prior is built: a typo in --data used to build an AI2-Thor prior first
            # and fail only at the training step
            from cogrnav.errors import DataError

            raise DataError(
                f"--data {data}: no such folder; bake the dataset there first "
                f"(`cogrnav bake --preset PRESET --out {data}`, see `cogrnav bake --help`)"
            )
    family = run_family(cfg, data)
    _say("2/4 commonsense prior")
    priors: dict[str, Path] = {}
    if cfg.prior_file is not None:
        priors[cfg.prior_file.stem] = cfg.prior_file
    else:
        priors[cfg.prior] = build_prior(cfg.prior, family, out / "priors", data, cfg.quiet)
    main_prior = next(iter(priors.values()))
    for src in cfg.extra_priors:
        # shuffled: the main prior's rows permuted across targets (Table III-like ablation)
        base = main_prior if src == "shuffled" else None
        priors[src] = build_prior(src, family, out / "priors", data, cfg.quiet, base=base)

    _say("3/4 train")
    jobs: list[TrainJob] = []
    for seed in cfg.seeds:
        specs = [(v, v, main_prior) for v in cfg.variants]
        specs += [(f"pr_{label}", "pr", p) for label, p in list(priors.items())[1:]]
        for name, what, prior in specs:
            job = _train_job(cfg, data, out, name, what, prior, seed)
            if job is not None:
                jobs.append(job)
    if cfg.jobs > 1 and len(jobs) > 1:
        run_parallel(jobs, cfg.jobs, cfg.quiet)
    else:
        for job in jobs:
            run_job(job)

    _say("4/4 evaluate (val selection, then test) and report")
    rep = out / "report"
    # One torch thread, like the jobs: this scores the runs whose selection a kill cut short,
    # and at torch's default (2 threads here) beside a busy core it ran ~1.2 s an episode.
    write_report(
        ReportConfig(
            runs=[out / "runs"], out=rep, device=cfg.device, progress=cfg.progress, threads=1
        )
    )
    for md in sorted(rep.glob("table*.md")):
        print(md.read_text())
    log.info(f"cogrnav run: done in {(time.perf_counter() - t0) / 60:.1f} min; report in {rep}")
    return rep


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(
        RunConfig,
        args=sys.argv[1:] if argv is None else argv,
        prog="cogrnav run",
        description=__doc__,
    )
    from cogrnav.cli import apply_quiet

    run(apply_quiet(cfg))
    return 0
