"""The batched synchronous trainer (the fast default; CPU or CUDA; torchrun for many GPUs).

One process steps ``num_envs`` environments with the batched vector env, runs one batched forward
per step over all of them, and after ``rollout`` steps does one backward and one Adam step on the
Eq. (10) loss (:mod:`cogrnav.train.losses`). Rollouts cut mid-episode bootstrap with the critic
(n-step A2C); the LSTM state is carried across rollouts (truncated BPTT) and zeroed at episode
ends. Under torchrun each rank does this with its own envs and DistributedDataParallel averages
the gradients.

Input path (issue "features resident"): the env runs in ``observations="indices"`` mode and hands
back only global view indices; the split's features live once in a
:class:`~cogrnav.envs.features.FeatureStore` on the training device (bf16 under bf16 autocast),
and each step gathers them with one indexed read per field. ``TrainConfig.amp`` runs the model
under bf16 autocast where the hardware has bf16 units; losses, parameters and Adam stay float32.
Every phase of the loop is timed and logged (``time/*`` columns of metrics.jsonl).

Exact resume: a checkpoint stores, besides model / optimizer / RNGs, the vector env's state
(sampler RNG and in-flight episodes), the current observation and the LSTM states, so a run
killed after a checkpoint and resumed reproduces the uninterrupted run bit for bit (same device,
same seed, single process).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from cogrnav.models import Agent, Hidden, reset_hidden
from cogrnav.precision import autocast, resolve_amp, store_dtype
from cogrnav.train import envs as envs_mod
from cogrnav.train import losses
from cogrnav.train.builder import (
    build_for_family,
    load_family_prior,
    model_config_for,
    resolve_device,
)
from cogrnav.train.checkpoint import (
    capture_rng,
    checkpoint_path,
    latest_checkpoint,
    load_checkpoint,
    prune_checkpoints,
    restore_rng,
    save_checkpoint,
)
from cogrnav.train.common import EpisodeWindow, budget, check_finite, finished
from cogrnav.train.config import TrainConfig
from cogrnav.train.distributed import DistInfo, all_reduce_sum, barrier, rank_device
from cogrnav.train.policy import load_agent
from cogrnav.train.run import Progress, RunDir


def seed_everything(seed: int) -> None:
    import random

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _detach(h: Hidden) -> Hidden:
    return h[0].detach(), h[1].detach()


def _adam(params: Any, lr: float) -> torch.optim.Optimizer:
    """Adam with the fused kernel where torch has one for the device (CPU and CUDA in torch
    >= 2.4): one pass over all parameters instead of a few per tensor group. On the dev VM
    (``benchmarks/bench_kernels.py``), 3.9M-parameter paper-size model: 3.2 ms a step against
    11.4 ms (foreach)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


class PhaseTimer:
    """Wall time per phase of the loop (env, gather, forward, backward, ...), summed until read.

    On CUDA the clock is read after a synchronize only when ``sync`` is set (off by default: a
    sync per phase would itself cost throughput); the CPU numbers are exact."""

    PHASES = ("env", "gather", "forward", "teacher", "expert", "backward", "optimizer", "other")

    def __init__(self, sync_cuda: bool = False) -> None:
        self.sums = dict.fromkeys(self.PHASES, 0.0)
        self.sync_cuda = sync_cuda and torch.cuda.is_available()
        self._t = time.perf_counter()

    def lap(self, phase: str) -> None:
        """Charge the time since the previous lap to ``phase``."""
        if self.sync_cuda:
            torch.cuda.synchronize()
        now = time.perf_counter()
        self.sums[phase] += now - self._t
        self._t = now

    def pop(self) -> dict[str, float]:
        """Seconds per phase since the last pop (``time/<phase>`` keys), then reset."""
        out = {f"time/{k}": v for k, v in self.sums.items()}
        self.sums = dict.fromkeys(self.PHASES, 0.0)
        return out


class BatchedTrainer:
    """Build everything for ``cfg`` (fresh or resumed) and :meth:`train` until the budget is spent."""

    def __init__(self, cfg: TrainConfig, run: RunDir, info: DistInfo | None = None) -> None:
        self.cfg = cfg
        self.run = run
        self.info = info or DistInfo()
        self.device = rank_device(resolve_device(cfg.device), self.info)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        seed_everything(cfg.seed + 1000 * self.info.rank)

        self.dataset = envs_mod.open_dataset(cfg.data)
        family = self.dataset.family
        mcfg = model_config_for(cfg)
        prior, self.prior_provenance = load_family_prior(cfg.prior, family, mcfg.uses_commonsense)
        agent, self.model_build = build_for_family(mcfg, family, prior)
        self.agent: Agent = agent.to(self.device)
        self.model: nn.Module = self.agent
        if cfg.compile and not self.info.enabled:
            # Only the learner's step is compiled; state dicts, the teacher and the bootstrap
            # pass use the plain module (same parameters).
            self.model = torch.compile(self.agent)  # type: ignore[assignment]
        if self.info.enabled:
            from torch.nn.parallel import DistributedDataParallel as DDP

            # Buffers (prior, GloVe) are constants: synced once at init, not every forward.
            self.model = DDP(
                self.agent,
                device_ids=[self.device.index] if self.device.type == "cuda" else None,
                forward_sync_buffers=False,
            )
        self.optimizer = _adam(self.agent.parameters(), cfg.lr)
        self.weights = losses.LossWeights(
            actor=cfg.actor_coef,
            critic=cfg.value_coef,
            distill=cfg.distill_coef,
            entropy=cfg.entropy_coef,
            imitation=cfg.imitation_coef,
        )

        self.teacher: Agent | None = None
        self.teacher_path: str | None = None
        if cfg.teacher is not None:
            self.teacher, tinfo = load_agent(cfg.teacher, self.device)
            self.teacher_path = tinfo["path"]
            if tinfo["model_build"]["family"] != self.model_build["family"]:
                raise ValueError(
                    f"TrainConfig.teacher {cfg.teacher}: trained on family "
                    f"{tinfo['model_build']['family']!r}, this run is {self.model_build['family']!r}"
                )

        self.amp = resolve_amp(cfg.amp, self.device)
        self.env = envs_mod.make_vector_env(self.dataset, cfg, cfg.num_envs)
        # The split's features, once, on the device; the env only hands out view indices.
        self.store = envs_mod.feature_store(
            self.env, self.device, store_dtype(self.amp), progress=cfg.progress
        )
        self.obs_dtype = self.store.dtype if self.amp is not None else torch.float32
        self.timer = PhaseTimer()
        from cogrnav.evaluate.agents import OracleAgent

        self.expert = OracleAgent()  # shortest-path labels for the optional imitation term
        self.expert.bind(self.env)
        b = cfg.num_envs
        self.obs: dict[str, Tensor] = {}
        self.hidden: Hidden = self.agent.initial_state(b, self.device)
        self.t_hidden: Hidden | None = (
            self.teacher.initial_state(b, self.device) if self.teacher is not None else None
        )
        self.frames = 0
        self.episodes = 0
        self.updates = 0
        self.window = EpisodeWindow()
        self.last_ckpt: str | None = None
        self.next_log = cfg.log_every
        self.next_ckpt = cfg.checkpoint_every
        self._loss_sums: dict[str, float] = {}
        self._loss_n = 0
        self._t_log = time.perf_counter()
        self._frames_log = 0

        ckpt = latest_checkpoint(run.path) if cfg.resume else None
        if ckpt is not None:
            self._load(ckpt)
        else:
            raw, _ = self.env.reset(seed=cfg.seed + 7919 * self.info.rank)
            self.obs = self.store.observe(raw, self.obs_dtype)

    # -- checkpoints ------------------------------------------------------------------------------

    def _state(self) -> dict[str, Any]:
        return {
            "model": self.agent.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "counters": {
                "frames": self.frames,
                "episodes": self.episodes,
                "updates": self.updates,
                "next_log": self.next_log,
                "next_ckpt": self.next_ckpt,
            },
            "rng": capture_rng(),
            "trainer": {
                "kind": "batched",
                "world_size": self.info.world_size,
                "env": envs_mod.env_state(self.env),
                # The observation is a function of the env state (restored above it).
                "obs": {},
                "hidden": [t.cpu() for t in self.hidden],
                "t_hidden": [t.cpu() for t in self.t_hidden] if self.t_hidden is not None else [],
                "window": self.window.to_list(),
                "loss_sums": dict(self._loss_sums),
                "loss_n": self._loss_n,
            },
            "config": self.cfg.to_dict(),
            "model_build": self.model_build,
            "teacher": self.teacher_path,
        }

    def save(self) -> Path:
        """Checkpoint at the current frame count (rank 0 writes; other ranks keep their own
        env/RNG state in ``checkpoints/rank{r}/`` so a multi-rank resume also continues)."""
        path = checkpoint_path(self.run.path, self.frames)
        state = self._state()
        if self.info.is_main:
            save_checkpoint(path, state)
            prune_checkpoints(self.run.path, self.cfg.keep_checkpoints)
        else:
            side = path.parent / f"rank{self.info.rank}" / path.name
            save_checkpoint(side, {"rng": state["rng"], "trainer": state["trainer"]})
        self.last_ckpt = str(path)
        return path

    def _load(self, path: Path) -> None:
        ckpt = load_checkpoint(path, map_location="cpu")
        self.agent.load_state_dict(ckpt["model"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        c = ckpt["counters"]
        self.frames, self.episodes, self.updates = (
            int(c["frames"]),
            int(c["episodes"]),
            int(c["updates"]),
        )
        self.next_log, self.next_ckpt = int(c["next_log"]), int(c["next_ckpt"])
        tr, rng = ckpt["trainer"], ckpt["rng"]
        if self.info.rank > 0:
            side = path.parent / f"rank{self.info.rank}" / path.name
            if side.is_file():
                sc = load_checkpoint(side)
                tr, rng = sc["trainer"], sc["rng"]
            elif int(tr.get("world_size", 1)) == self.info.world_size:
                # Never continue with rank 0's env/RNG state: the ranks would replay its episodes.
                from cogrnav.errors import DataError

                raise DataError(
                    f"{side}: missing, so rank {self.info.rank} cannot resume from {path} (its "
                    f"envs and RNGs would copy rank 0's); restore the run's checkpoints/rank*/ "
                    f"folders, or start a new run with another --out"
                )
        if int(tr.get("world_size", 1)) != self.info.world_size:
            raise ValueError(
                f"{path}: written by {tr.get('world_size')} process(es), resumed with "
                f"{self.info.world_size}; resume with the same torchrun --nproc_per_node"
            )
        envs_mod.load_env_state(self.env, tr["env"])
        self.obs = self.store.observe(self.env.observe(), self.obs_dtype)
        self.hidden = (tr["hidden"][0].to(self.device), tr["hidden"][1].to(self.device))
        if self.t_hidden is not None and tr["t_hidden"]:
            self.t_hidden = (tr["t_hidden"][0].to(self.device), tr["t_hidden"][1].to(self.device))
        self.window = EpisodeWindow.from_list(list(tr["window"]))
        self._loss_sums = {k: float(v) for k, v in tr["loss_sums"].items()}
        self._loss_n = int(tr["loss_n"])
        restore_rng(rng)
        self.last_ckpt = str(path)
        self.run.resume_at(self.frames)
        if self.run.is_main:
            self.run.log.info(
                f"resumed from {path} at {self.frames} frames, {self.episodes} episodes"
            )

    # -- one update ---------------------------------------------------------------------------------

    def _budget_done(self) -> float:
        """Share of the budget spent before this update (frames, or episodes)."""
        if self.cfg.total_episodes is not None:
            return self.episodes / max(1, self.cfg.total_episodes)
        return self.frames / max(1, self.cfg.total_frames)

    def rollout_and_update(self) -> dict[str, float]:
        """Collect ``rollout`` steps from every env, then one gradient step on Eq. (10)."""
        cfg = self.cfg
        self.hidden = _detach(self.hidden)
        logits_t: list[Tensor] = []
        values_t: list[Tensor] = []
        actions_t: list[Tensor] = []
        rewards_t: list[Tensor] = []
        dones_t: list[Tensor] = []
        teacher_t: list[Tensor] = []
        finished_eps: list[dict[str, Any]] = []
        finished_stats: list[dict[str, Any]] = []  # fast_episodes envs report arrays
        imitate = cfg.imitation_coef > 0 and (
            cfg.imitation_frames <= 0 or self.frames < cfg.imitation_frames
        )
        expert_t: list[Tensor] = []
        weights = self.weights
        if imitate and cfg.imitation_decay and cfg.imitation_frames > 0:
            frac = max(0.0, 1.0 - self.frames / cfg.imitation_frames)
            weights = dataclasses.replace(weights, imitation=cfg.imitation_coef * frac)
        timer = self.timer
        timer.lap("other")
        # One autocast region for the whole rollout: the bf16 copies of the weights are made
        # once and reused by every step (a region per step re-casts them each time, which at
        # small B costs more than bf16 saves). It closes before the loss and the update.
        with autocast(self.device, self.amp):
            for _ in range(cfg.rollout):
                if imitate:
                    # The expert labels the state the learner is in (before it acts).
                    expert = self.expert.act({}, np.zeros(cfg.num_envs, dtype=bool))
                    expert_t.append(torch.from_numpy(expert).to(self.device))
                    timer.lap("expert")
                logits, value, self.hidden = self.model(self.obs, self.hidden)  # (B, 6), (B,)
                logits, value = logits.float(), value.float()
                with torch.no_grad():
                    action = torch.distributions.Categorical(logits=logits).sample()  # (B,)
                timer.lap("forward")
                if self.teacher is not None and self.t_hidden is not None:
                    with torch.no_grad():
                        t_logits, _, self.t_hidden = self.teacher(self.obs, self.t_hidden)
                    teacher_t.append(t_logits.float())
                    timer.lap("teacher")
                raw, reward, term, trunc, infos = self.env.step(action.cpu().numpy())
                done = torch.from_numpy(np.logical_or(term, trunc)).to(self.device)
                timer.lap("env")
                # Same-step autoreset: ``raw`` already starts the next episode where done.
                self.obs = self.store.observe(raw, self.obs_dtype)
                timer.lap("gather")
                self.hidden = reset_hidden(self.hidden, done)
                if self.t_hidden is not None:
                    self.t_hidden = reset_hidden(self.t_hidden, done)
                finished_eps.extend(envs_mod.finished_episodes(infos))
                ep_stats = envs_mod.finished_stats(infos)
                if ep_stats is not None:
                    finished_stats.append(ep_stats)
                logits_t.append(logits)
                values_t.append(value)
                actions_t.append(action)
                rewards_t.append(torch.as_tensor(reward, dtype=torch.float32, device=self.device))
                dones_t.append(done.float())
            with torch.no_grad():
                _, bootstrap, _ = self.agent(self.obs, self.hidden)  # V(s_T) (B,)
        bootstrap = bootstrap.float()
        timer.lap("forward")
        terms = losses.total_loss(
            torch.stack(logits_t),  # (T, B, 6)
            torch.stack(actions_t),  # (T, B)
            torch.stack(values_t),  # (T, B)
            torch.stack(rewards_t),
            torch.stack(dones_t),
            bootstrap,
            weights,
            gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda,
            teacher_logits=torch.stack(teacher_t) if teacher_t else None,
            expert_actions=torch.stack(expert_t) if expert_t else None,
        )
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        timer.lap("backward")
        max_norm = cfg.grad_clip if cfg.grad_clip > 0 else math.inf
        grad_norm = float(nn.utils.clip_grad_norm_(self.agent.parameters(), max_norm))
        stats = terms.as_floats()
        # Checked after backward so every rank reaches the same verdict (DDP averaged the grads).
        check_finite(self.updates, self.frames, self.last_ckpt, grad_norm=grad_norm, **stats)
        if cfg.lr_schedule == "linear":
            lr = cfg.lr * max(0.0, 1.0 - self._budget_done())
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            stats["lr"] = lr
        self.optimizer.step()
        timer.lap("optimizer")
        stats["grad_norm"] = grad_norm

        # Episode statistics summed over ranks, so the logged SR/SPL cover every rank's envs.
        local = EpisodeWindow()
        for rec in finished_eps:
            local.add(rec)
        for st in finished_stats:
            local.add_stats(st)
        sums = torch.tensor(local.to_list(), dtype=torch.float64, device=self.device)
        merged = EpisodeWindow.from_list(all_reduce_sum(sums, self.info).tolist())
        self.window.merge(merged)
        self.episodes += merged.episodes
        self.frames += cfg.rollout * cfg.num_envs * self.info.world_size
        self.updates += 1
        return stats

    # -- the loop -------------------------------------------------------------------------------------

    def _log_row(self) -> dict[str, Any]:
        now = time.perf_counter()
        dt = max(now - self._t_log, 1e-9)
        row: dict[str, Any] = {
            "frames": self.frames,
            "episodes": self.episodes,
            "updates": self.updates,
            **self.window.summary(),
            "window_episodes": self.window.episodes,
            "fps": (self.frames - self._frames_log) / dt,
            "time": time.time(),
        }
        if self._loss_n:
            row.update({k: v / self._loss_n for k, v in self._loss_sums.items()})
        self.timer.lap("other")
        row.update(self.timer.pop())  # seconds per phase since the previous row
        self._t_log, self._frames_log = now, self.frames
        return row

    def train(self) -> dict[str, Any]:
        """Run until the frame / episode budget; returns the final counters and checkpoint."""
        cfg = self.cfg
        total, unit = budget(cfg)
        bar = Progress(
            total,
            self.episodes if unit == "episodes" else self.frames,
            cfg.progress and self.run.is_main,
        )
        last_sr, last_spl = 0.0, 0.0
        self._t_log, self._frames_log = time.perf_counter(), self.frames
        t0, f0 = time.perf_counter(), self.frames
        try:
            while not finished(cfg, self.frames, self.episodes):
                stats = self.rollout_and_update()
                for k, v in stats.items():
                    self._loss_sums[k] = self._loss_sums.get(k, 0.0) + v
                self._loss_n += 1
                if self.frames >= self.next_log:
                    row = self._log_row()
                    while self.next_log <= self.frames:
                        self.next_log += cfg.log_every
                    if self.run.is_main and self.run.metrics is not None:
                        self.run.metrics.write(row)
                    last_sr = row["sr"] if row["sr"] is not None else last_sr
                    last_spl = row["spl"] if row["spl"] is not None else last_spl
                    self.window = EpisodeWindow()
                    self._loss_sums, self._loss_n = {}, 0
                if self.frames >= self.next_ckpt:
                    while self.next_ckpt <= self.frames:
                        self.next_ckpt += cfg.checkpoint_every
                    self.save()
                fps = (self.frames - f0) / max(time.perf_counter() - t0, 1e-9)
                bar.update(
                    self.episodes if unit == "episodes" else self.frames,
                    fps=fps,
                    episodes=self.episodes,
                    sr=last_sr,
                    spl=last_spl,
                )
            if self.last_ckpt is None or Path(self.last_ckpt) != checkpoint_path(
                self.run.path, self.frames
            ):
                self.save()
            barrier(self.info)
        finally:
            bar.close()
        return {
            "frames": self.frames,
            "episodes": self.episodes,
            "updates": self.updates,
            "checkpoint": self.last_ckpt,
            "fps": (self.frames - f0) / max(time.perf_counter() - t0, 1e-9),
        }

    def close(self) -> None:
        envs_mod.close_env(self.env)
