"""Typed training configuration and its named presets (``smoke``, ``quick``, ``paper``).

A :class:`TrainConfig` is everything a run needs; it is written resolved to ``RUN/config.json``
and stored in every checkpoint, so a run folder is self-describing (the report reads the variant,
prior and seed from it).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from cogrnav.errors import UsageError
from cogrnav.models.config import ModelConfig

Trainer = Literal["batched", "a3c"]
TeacherSelect = Literal["val", "test", "last"]

# (field, lowest allowed value, None allowed) of every count / size / interval / weight field.
_RANGES: tuple[tuple[str, float, bool], ...] = (
    ("num_envs", 1, False),
    ("workers", 1, False),
    ("rollout", 1, False),
    ("max_episode_steps", 1, True),
    ("total_frames", 1, False),
    ("total_episodes", 1, True),
    ("checkpoint_every", 1, False),
    ("log_every", 1, False),
    ("keep_checkpoints", 0, False),
    ("threads", 1, True),
    ("eval_episodes", 1, True),
    ("eval_max_steps", 1, True),
    ("hidden_dim", 1, True),
    ("state_dim", 1, True),
    ("target_embed_dim", 0, True),
    ("imitation_frames", 0, False),
    ("imitation_coef", 0, False),
    ("entropy_coef", 0, False),
    ("actor_coef", 0, False),
    ("value_coef", 0, False),
    ("distill_coef", 0, False),
)


# Training episode cap per scene family (``TrainConfig.max_episode_steps`` None). 30 is the iTHOR
# lineage's (SAVN / ORG / VTNet / HOZ / DOA); RoboThor-like apartments need longer episodes:
# measured with tools/measure_train_cap.py, see docs/paper-mapping.md item 24.
REMOVED_FIELDS: frozenset[str] = frozenset({"teacher_cache"})
"""TrainConfig fields of earlier versions that :meth:`TrainConfig.from_dict` drops."""

TRAIN_MAX_STEPS: dict[str, int] = {"ithor": 30, "robothor": 100}


def _model_variants() -> tuple[str, ...]:
    from cogrnav.models.config import VARIANTS

    return VARIANTS


@dataclass
class TrainConfig:
    """One training run (paper §III-D and §IV-A; DESIGN §5)."""

    data: Path = Path("")
    """Root of the offline dataset (the folder holding ``dataset.json``)."""

    out: Path = Path("runs/run")
    """Run folder: config, logs, metrics, tensorboard events, checkpoints, evaluations."""

    split: str = "train"
    """Dataset split whose scenes are trained on."""

    variant: str = "cogr_tvd"
    """Model variant (``cogrnav.models.ModelConfig.preset``): baseline (Table I row 1, the DOA
    lineage's detection FC + concatenation), gal_concat (GAL + concatenation), cogr, cogr_tvd,
    gal_tvd. In ``pr`` mode this is the stage-2 (commonsense-guided) student. Sets
    ``model.variant``."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """Every switch of the agent model (``cogrnav.models.ModelConfig``), e.g.
    ``--model.target-detection False --model.state-norm False --model.glove-file
    glove.6B.300d.txt --model.learned-qk False --model.gal-layers 3 --model.tvd-heads 8``.
    Recorded resolved in config.json, run.json and every checkpoint."""

    prior: Path | None = None
    """Co-occurrence prior file (``cogrnav commonsense``); required by the COGR variants. The
    commonsense-free variants (baseline, gal_tvd) ignore it."""

    teacher: Path | None = None
    """PR teacher: a checkpoint file or a run folder (its selected / latest checkpoint). When set,
    Eq. (10)'s distillation term KL(P || Q) against this frozen policy is added."""

    teacher_variant: str = "gal_tvd"
    """``pr`` mode only: the stage-1 commonsense-free model (the paper's GAL + TVD)."""

    teacher_select: TeacherSelect = "val"
    """``pr`` mode only: which stage-1 checkpoint becomes the teacher. ``val`` = best validation SR
    (our default, no test leakage); ``test`` = best test SR, as the paper states in §IV-A;
    ``last`` = the final checkpoint (no evaluation, fastest). The ``paper`` preset uses ``test``;
    the tables print the choice."""

    pr_budget: Literal["total", "per_stage"] = "total"
    """``pr`` mode only: ``total`` = the budget is PR's total, divided by ``pr_stage1_fraction``
    (the paper's reading); ``per_stage`` = each stage trains for the whole budget, like every
    other row. The quick preset uses ``per_stage``: measured with ``cogrnav run --preset quick``
    (2026-12-15, seed 0), the GAL+TVD teacher scored 0 % greedy test SR after 45k frames (half of
    90k) against 30.5 % after the full 90k, so a split budget leaves PR no teacher at that scale."""

    pr_stage1_fraction: float = 0.5
    """``pr`` mode only: the share of the budget (``total_episodes``, and ``total_frames``) that
    stage 1 (the teacher) gets; stage 2 (the student) gets the rest. The budget is PR's total,
    as in §IV-A ("a total of 6 million episodes"), not one per stage (docs/paper-mapping.md
    item 22)."""

    trainer: Trainer = "batched"
    """``batched``: one process steps ``num_envs`` envs, one batched forward/backward per update
    (fast default; torchrun for several GPUs/nodes). ``a3c``: the lineage's Hogwild A3C."""

    num_envs: int = 16
    """Batched trainer: environments stepped together (per process under torchrun)."""

    workers: int = 2
    """A3C: worker processes, each with its own environment and local model copy."""

    rollout: int = 20
    """Batched trainer: n-step rollout length; rollouts cut mid-episode bootstrap with the critic.
    (A3C always rolls out whole episodes up to ``max_episode_steps``.)"""

    max_episode_steps: int | None = None
    """Training episode cap; reaching it ends the episode as a failure. None: the scene family's
    (``TRAIN_MAX_STEPS``: 30 for AI2-Thor rooms as in the lineage, 100 for RoboThor-like
    apartments), resolved when the run starts and stored in config.json."""

    total_frames: int = 100_000
    """Stop after this many environment steps (summed over envs / workers / ranks)."""

    total_episodes: int | None = None
    """If set, stop after this many finished training episodes instead (the paper: 6M)."""

    lr: float = 1e-4
    """Adam learning rate (paper §IV-A: 1e-4)."""

    lr_schedule: Literal["constant", "linear"] = "constant"
    """``constant`` = ``lr`` throughout (the paper); ``linear`` = annealed linearly from ``lr``
    to 0 over the budget (frames, or episodes with ``total_episodes``), as PPO/A2C codebases do,
    so late updates cannot undo a working policy. Batched trainer only."""

    gamma: float = 0.99
    """Discount factor."""

    gae_lambda: float = 1.0
    """GAE lambda; 1.0 makes the advantage exactly the paper's sum gamma^t r_t - V(s_t) (Eq. 7)."""

    entropy_coef: float = 0.01
    """Entropy bonus weight (lineage 0.01)."""

    actor_coef: float = 1.0
    """lambda_a of Eq. (10)."""

    value_coef: float = 0.5
    """lambda_c of Eq. (10) (A3C value coefficient)."""

    distill_coef: float = 1.0
    """lambda_d of Eq. (10); used only with a teacher."""

    imitation_coef: float = 0.0
    """NOT in the paper (0 = off, the paper's A3C). Weight of a DAgger-style imitation term: the
    learner acts and the shortest-path expert of the offline data labels its states. Used by the
    ``quick`` preset as a warm start so that minutes of CPU give a working agent; the batched
    trainer only."""

    imitation_frames: int = 0
    """Apply the imitation term during the first this many frames only (0 with a positive
    ``imitation_coef`` = the whole run); afterwards the loss is Eq. (10) unchanged."""

    imitation_decay: bool = False
    """With ``imitation_frames`` > 0: the imitation weight falls linearly from
    ``imitation_coef`` to 0 at ``imitation_frames`` instead of stopping at once (a smooth
    hand-over from imitation to Eq. (10))."""

    grad_clip: float = 50.0
    """Clip the global gradient norm to this value (<= 0 disables)."""

    hidden_dim: int | None = None
    """Short for ``--model.hidden-dim`` (LSTM size; 512 in the paper); wins over it when set."""

    state_dim: int | None = None
    """Short for ``--model.state-dim`` (fused state width); wins over it when set."""

    target_embed_dim: int | None = None
    """Short for ``--model.target-embed-dim`` (a learned target embedding fed to the LSTM; 0 = the
    paper's input); wins over it when set."""

    seed: int = 0
    """Seed of python/numpy/torch RNGs and of the env samplers (rank / worker offsets added)."""

    device: str = "auto"
    """``cpu``, ``cuda``, ``cuda:1`` or ``auto`` (CUDA if available). A3C runs on CPU."""

    threads: int | None = None
    """torch intra-op threads of the trainer process (None: torch default). A3C workers use 1."""

    fast_episodes: bool = True
    """Batched trainer: sample new episodes for all finished envs in one vectorised draw and
    count them from arrays (``EnvConfig.fast_episodes``): the same distribution as the
    one-by-one sampler, a different random stream, no per-episode Python work. False restores
    the sequential sampler of earlier versions."""

    compile: bool = False
    """Batched trainer: ``torch.compile`` the learner (not under torchrun). Measured on the 2-core
    dev VM (``benchmarks/bench_kernels.py --compile``, quick-size COGR+TVD, 64 envs, bf16): the
    training step +15-20 % (2,433 -> 3,005 frames/s) after ~41 s of compilation on a cold inductor
    cache (3.6 s warm), so it pays for long runs, not for the quick preset's 90k frames."""

    amp: Literal["auto", "off", "bf16"] = "auto"
    """Batched trainer: run the model under bf16 autocast. ``auto`` = bf16 where the hardware has
    bf16 matrix units (Intel AMX / AVX512-BF16 CPUs, bf16-capable GPUs), else float32; ``off`` =
    float32 everywhere. Parameters, optimizer and losses stay float32 (docs/training.md)."""

    checkpoint_every: int = 50_000
    """Write a checkpoint every this many frames (and always at the end)."""

    keep_checkpoints: int = 0
    """Keep only the newest N checkpoints (0 keeps all: every one is scored on val later)."""

    log_every: int = 2_000
    """Write a metrics.jsonl / tensorboard row every this many frames."""

    eval_episodes: int | None = None
    """Episodes per split when scoring checkpoints (None: the dataset's whole fixed lists)."""

    eval_max_steps: int | None = None
    """Evaluation episode cap (None: the evaluation runner's default per family/room)."""

    eval_decode: Literal["greedy", "sample"] = "greedy"
    """How checkpoints are scored (selection, PR's teacher choice, test): ``greedy`` = argmax
    actions (VTNet's evaluation); ``sample`` = actions drawn from pi(.|s), seeded (SAVN's).
    docs/paper-mapping.md, "Decoding at evaluation"."""

    eval_also_decode: Literal["none", "greedy", "sample"] = "none"
    """Also score the selected checkpoint on test with this decoding (reported beside the
    main one; never used to choose)."""

    progress: bool = True
    """Show the progress bar on stderr (tqdm: frames, frames/s, episodes, SR, SPL, ETA);
    ``--no-progress`` hides it."""

    quiet: bool = False
    """Print only warnings and errors: no status lines and no progress bar (RUN/console.log still
    gets every line)."""

    resume: bool = False
    """Continue the run in ``out`` from its latest checkpoint (exact for the batched trainer).
    ``cogrnav train --out R --resume`` alone is enough: the rest comes from ``R/config.json``.
    An error when ``out`` holds no run."""

    force: bool = False
    """Write into an existing non-empty ``--out`` folder that is not a cogrnav run (refused
    otherwise, so that a typo cannot replace or append to the user's files)."""

    preset: str = "custom"
    """Name of the preset the config started from (recorded for the report)."""

    tags: dict[str, str] = field(default_factory=dict)
    """Free-form labels copied into run.json (e.g. table row names)."""

    def __post_init__(self) -> None:
        # model.variant follows --variant (PR's stages replace ``variant`` and rebuild the config).
        if self.model.variant != self.variant and self.variant in _model_variants():
            self.model = dataclasses.replace(self.model, variant=self.variant)  # type: ignore[arg-type]

    def validate(self) -> None:
        """Raise :class:`~cogrnav.errors.UsageError` (a ValueError) naming the field and the fix."""
        if str(self.data) in ("", "."):
            raise UsageError("TrainConfig.data: pass --data DIR, the offline dataset root")
        for name in ("variant", "teacher_variant"):
            v = getattr(self, name)
            if v not in _model_variants():  # before the run folder is made or announced
                raise UsageError(
                    f"TrainConfig.{name}={v!r} is not a model variant; pass "
                    f"--{name.replace('_', '-')} with one of {', '.join(_model_variants())}"
                )
        if self.trainer not in ("batched", "a3c"):
            raise UsageError(f"TrainConfig.trainer={self.trainer!r}: use 'batched' or 'a3c'")
        if self.trainer == "a3c" and self.lr_schedule != "constant":
            raise UsageError(
                f"TrainConfig.lr_schedule={self.lr_schedule!r} is supported by the batched "
                "trainer only; pass --lr-schedule constant with --trainer a3c"
            )
        if self.trainer == "a3c" and self.imitation_coef > 0:
            raise UsageError(
                "TrainConfig.imitation_coef > 0 is supported by the batched trainer only; "
                "pass --imitation-coef 0 with --trainer a3c"
            )
        # Every count / size is range-checked: a 0 interval would loop forever (issue 15).
        for name, low, none_ok in _RANGES:
            if not hasattr(self, name):
                continue  # a field moved elsewhere (e.g. into a nested model config)
            v = getattr(self, name)
            if v is None and none_ok:
                continue
            if v is None or isinstance(v, bool) or not v >= low:
                flag = "--" + name.replace("_", "-")
                what = "> 0" if low == 1 else f">= {low}"
                raise UsageError(
                    f"TrainConfig.{name} must be {what}"
                    + (" or unset" if none_ok else "")
                    + f", got {v!r}; pass {flag} N with N {what}"
                )
        if not 0.0 < self.gamma <= 1.0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise UsageError("TrainConfig.gamma must be in (0, 1] and gae_lambda in [0, 1]")
        if self.lr <= 0:
            raise UsageError(f"TrainConfig.lr must be > 0, got {self.lr}")
        if not 0.0 < self.pr_stage1_fraction < 1.0:
            raise UsageError(
                f"TrainConfig.pr_stage1_fraction must be in (0, 1), got "
                f"{self.pr_stage1_fraction}; pass --pr-stage1-fraction F with 0 < F < 1"
            )

    def resolved_for(self, family: str) -> TrainConfig:
        """This config with the family's training cap filled in when ``max_episode_steps`` is
        None (``TRAIN_MAX_STEPS``; an unknown family gets the lineage's 30)."""
        if self.max_episode_steps is not None:
            return self
        cap = TRAIN_MAX_STEPS.get(family, TRAIN_MAX_STEPS["ithor"])
        return dataclasses.replace(self, max_episode_steps=cap)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (paths as strings)."""
        d = dataclasses.asdict(self)
        for k, v in d.items():
            if isinstance(v, Path):
                d[k] = str(v)
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys (from a newer version) are an error."""
        known = {f.name: f for f in dataclasses.fields(cls)}
        # Removed fields that never changed what a run learns: dropped on read, so the runs
        # that stored them stay readable (teacher_cache: a speed option for PR's stage 2,
        # commits f49191d-78a15b5, removed in b7ec224 because it was slower).
        d = {k: v for k, v in d.items() if k not in REMOVED_FIELDS}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ValueError(f"TrainConfig: unknown field(s) {unknown} in stored config")
        kw = dict(d)
        if "model" in kw:
            kw["model"] = ModelConfig.from_dict(dict(kw["model"]))
        else:  # stored before issue 11: "baseline" then was GAL + concatenation
            for k in ("variant", "teacher_variant"):
                if kw.get(k) == "baseline":
                    kw[k] = "gal_concat"
        for k in ("data", "out"):
            if k in kw:
                kw[k] = Path(kw[k])
        for k in ("prior", "teacher"):
            if kw.get(k) is not None:
                kw[k] = Path(kw[k])
        return cls(**kw)

    def save(self, path: Path) -> None:
        from cogrnav.offline.io import write_json_atomic

        write_json_atomic(path, self.to_dict(), indent=1)

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        return cls.from_dict(json.loads(Path(path).read_text()))


PRESETS: dict[str, dict[str, Any]] = {
    # Seconds on one CPU core: tiny model, a few hundred frames. Used by the tests.
    "smoke": dict(
        num_envs=4,
        workers=2,
        rollout=8,
        total_frames=400,
        model=ModelConfig(hidden_dim=32, state_dim=32),
        checkpoint_every=200,
        log_every=100,
        eval_episodes=8,
        eval_max_steps=30,
        teacher_select="last",
        threads=1,
    ),
    # Minutes on 2 CPU cores: the new user's first job (`cogrnav run --preset quick`).
    "quick": dict(
        pr_budget="per_stage",  # see TrainConfig.pr_budget: half of 90k leaves no usable teacher
        # 64 envs, bf16 (amp auto): measured with benchmarks/check_quick_sr.py (GAL+TVD, 2 seeds,
        # 200 val episodes, 2026-12-15): val SR 34.5 % with the earlier 16 envs in float32,
        # 44.0 % with 16 envs in bf16, 37.0 % with 64 envs in bf16 at 2x the frames/s, and
        # 7.8 % with 128 envs (too few updates in 90k frames). docs/benchmarks.md.
        num_envs=64,
        rollout=5,
        total_frames=90_000,
        # Training aids of the model (off in `paper`): the target's own detection slot fed to the
        # LSTM and a LayerNorm on the fused state (docs/paper-mapping.md items 23 and 29).
        model=ModelConfig(hidden_dim=128, state_dim=128, target_detection=True, state_norm=True),
        # Minutes of CPU are ~1e-4 of the paper's budget: a larger step and a shortest-path
        # imitation term (off in `paper`) make such a short run learn at all. Measured (before
        # the state LayerNorm, docs/paper-mapping.md item 29): switching the term off after 60k
        # of 90k frames made GAL+TVD's training SR fall from 29 % to 6 %.
        lr=1e-3,
        imitation_coef=1.0,
        imitation_frames=0,
        checkpoint_every=30_000,
        log_every=3_000,
        eval_episodes=200,
        threads=1,
    ),
    # Paper budgets (§IV-A): 6M training episodes, lineage model sizes; GPU / many cores.
    "paper": dict(
        num_envs=64,
        workers=12,
        rollout=30,
        total_frames=10**12,
        total_episodes=6_000_000,
        checkpoint_every=2_000_000,
        log_every=50_000,
        # The paper's model as written (§III): 563-d node features (300-d GloVe: pass
        # --model.glove-file glove.6B.300d.txt), Eq. (4) on the node features themselves, no
        # target-detection input and no state LayerNorm (both aids, docs/paper-mapping.md).
        model=ModelConfig(
            glove_dim=300, learned_qk=False, target_detection=False, state_norm=False
        ),
        # PR: "a total of 6 million episodes" for both stages (pr_stage1_fraction of it for the
        # teacher), and the teacher with the highest test SR, as §IV-A says.
        teacher_select="test",
        pr_stage1_fraction=0.5,
    ),
}


def preset(name: str, **overrides: Any) -> TrainConfig:
    """A :class:`TrainConfig` from a named preset plus field overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown training preset {name!r}; choose one of {sorted(PRESETS)}")
    return TrainConfig(**{**PRESETS[name], "preset": name, **overrides})
