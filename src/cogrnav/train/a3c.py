"""Faithful A3C, as in the lineage (SAVN -> ORG -> ... -> AKGVP): Hogwild workers.

The main process owns a shared model (``share_memory()``) and a :class:`SharedAdam` whose moment
estimates also live in shared memory. Each worker process has its own single environment
(``ObjectNavEnv``) and a local model copy; per episode it

1. copies the shared weights into its local model,
2. rolls out one whole episode (up to the training cap) with sampled actions,
3. computes the Eq. (10) loss on the episode (returns bootstrap 0: the episode ended),
4. backpropagates locally, points the shared parameters' ``.grad`` at its local gradients and
   steps the shared Adam - without locks (Hogwild), as the lineage does.

The main process only counts, logs, checkpoints and tells the workers to stop; they finish the
episode in hand, exit with code 0, and are joined. A3C is inherently asynchronous: ``--resume``
restores model, optimizer and counters but is not bit-exact (use the batched trainer for that).
"""

from __future__ import annotations

import math
import os
import queue as queue_mod
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.multiprocessing as mp
from torch import Tensor, nn

from cogrnav.models import Agent
from cogrnav.train import envs as envs_mod
from cogrnav.train import losses
from cogrnav.train.builder import (
    agent_from_build,
    build_for_family,
    load_family_prior,
    model_config_for,
)
from cogrnav.train.checkpoint import (
    capture_rng,
    checkpoint_path,
    latest_checkpoint,
    load_checkpoint,
    prune_checkpoints,
    save_checkpoint,
)
from cogrnav.train.common import EpisodeWindow, TrainingDiverged, budget, check_finite, finished
from cogrnav.train.config import TrainConfig
from cogrnav.train.policy import load_agent, obs_to_torch
from cogrnav.train.run import Progress, RunDir


class SharedAdam(torch.optim.Adam):
    """Adam whose state (step, exp_avg, exp_avg_sq) is allocated eagerly in shared memory.

    ``torch.optim.Adam`` creates its state lazily on the first step, which would put it in one
    worker's private memory; allocating it up front and calling ``share_memory_()`` makes every
    worker update the same moments (as the lineage's SharedAdam does).
    """

    def __init__(self, params: Any, lr: float = 1e-4, **kw: Any) -> None:
        super().__init__(params, lr=lr, foreach=False, **kw)
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.zeros((), dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                if group.get("amsgrad"):
                    state["max_exp_avg_sq"] = torch.zeros_like(p)

    def share_memory(self) -> SharedAdam:
        for st in self.state.values():
            for v in st.values():
                if isinstance(v, Tensor):
                    v.share_memory_()
        return self

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Load *into* the shared tensors (the base class would replace them with private ones)."""
        saved = state_dict["state"]
        params = [p for g in self.param_groups for p in g["params"]]
        for i, p in enumerate(params):
            if i in saved:
                for k, v in saved[i].items():
                    if isinstance(v, Tensor) and k in self.state[p]:
                        self.state[p][k].copy_(v)
        for g, sg in zip(self.param_groups, state_dict["param_groups"], strict=True):
            for k, v in sg.items():
                if k != "params":
                    g[k] = v


def parent_died(parent: int) -> bool:
    """Whether the process that started this worker (pid ``parent``) is gone: the worker is then
    re-parented (to init or a subreaper), so its parent pid changes."""
    return os.getppid() != parent


def ensure_shared_grads(local: nn.Module, shared: nn.Module) -> None:
    """Point the shared parameters' gradients at the local ones (no copy; Hogwild)."""
    for lp, sp in zip(local.parameters(), shared.parameters(), strict=True):
        sp._grad = lp.grad


def worker_main(
    rank: int,
    cfg: TrainConfig,
    model_build: dict[str, Any],
    shared_model: Agent,
    optimizer: SharedAdam,
    frames: Any,
    episodes: Any,
    stop: Any,
    out: Any,
    teacher_path: str | None,
) -> None:
    """One A3C worker: whole-episode rollouts until ``stop`` is set, the budget is spent, or the
    trainer process died (checked before every episode, so a ``kill -9`` of the trainer does not
    leave its workers training and holding memory forever)."""
    parent = os.getppid()
    try:
        torch.set_num_threads(1)
        seed = cfg.seed + 1 + rank
        torch.manual_seed(seed)
        np.random.seed(seed)
        dataset = envs_mod.open_dataset(cfg.data)
        env = envs_mod.make_single_env(dataset, cfg)
        local = agent_from_build(model_build)
        local.train()
        teacher = load_agent(teacher_path)[0] if teacher_path else None
        weights = losses.LossWeights(
            cfg.actor_coef, cfg.value_coef, cfg.distill_coef, cfg.entropy_coef
        )
        device = torch.device("cpu")
        raw, _ = env.reset(seed=seed)
        out.put(("ready", rank, time.time()))
        while not stop.is_set():
            if parent_died(parent):
                out.cancel_join_thread()  # nobody reads the queue: do not block on exit
                return
            local.load_state_dict(shared_model.state_dict())
            hidden = local.initial_state(1)
            t_hidden = teacher.initial_state(1) if teacher is not None else None
            logits_t: list[Tensor] = []
            values_t: list[Tensor] = []
            actions_t: list[Tensor] = []
            rewards: list[float] = []
            teacher_t: list[Tensor] = []
            info: dict[str, Any] = {}
            for _ in range(cfg.max_episode_steps or 30):  # resolved in __init__
                obs = obs_to_torch(envs_mod.batch1(raw), device)  # (1, ...)
                logits, value, hidden = local(obs, hidden)
                with torch.no_grad():
                    action = torch.distributions.Categorical(logits=logits).sample()
                    if teacher is not None and t_hidden is not None:
                        tl, _, t_hidden = teacher(obs, t_hidden)
                        teacher_t.append(tl)
                raw, reward, term, trunc, info = env.step(int(action.item()))
                logits_t.append(logits)
                values_t.append(value)
                actions_t.append(action)
                rewards.append(float(reward))
                if term or trunc:
                    break
            else:
                # The env's own cap should have ended the episode; end it here regardless.
                info = {**info, "truncated_by_worker": True}
            n = len(rewards)
            dones = torch.zeros(n, 1)
            dones[-1] = 1.0
            terms = losses.total_loss(
                torch.stack(logits_t),  # (T, 1, 6)
                torch.stack(actions_t),  # (T, 1)
                torch.stack(values_t),  # (T, 1)
                torch.tensor(rewards).unsqueeze(1),
                dones,
                torch.zeros(1),  # whole episode: nothing to bootstrap
                weights,
                gamma=cfg.gamma,
                gae_lambda=cfg.gae_lambda,
                teacher_logits=torch.stack(teacher_t) if teacher_t else None,
                reduction="sum",  # the lineage sums the A3C loss over the episode
            )
            local.zero_grad(set_to_none=True)
            terms.total.backward()
            max_norm = cfg.grad_clip if cfg.grad_clip > 0 else math.inf
            gnorm = float(nn.utils.clip_grad_norm_(local.parameters(), max_norm))
            stats = terms.as_floats()
            try:
                check_finite(-1, int(frames.value), None, grad_norm=gnorm, **stats)
            except TrainingDiverged as e:
                out.put(("diverged", rank, str(e)))
                return
            ensure_shared_grads(local, shared_model)
            optimizer.step()
            with frames.get_lock():
                frames.value += n
            with episodes.get_lock():
                episodes.value += 1
            rec = envs_mod.episode_record(info, raw)
            rec["reward"] = float(sum(rewards))
            out.put(
                (
                    "episode",
                    rank,
                    {"frames": n, "record": rec, "stats": {**stats, "grad_norm": gnorm}},
                )
            )
            if finished(cfg, int(frames.value), int(episodes.value)):
                break
            raw, _ = env.reset()  # single gymnasium env: no autoreset
        envs_mod.close_env(env)
    except Exception:  # report to the main process, which fails the run with the traceback
        out.put(("error", rank, traceback.format_exc()))
        raise


class A3CTrainer:
    """Hogwild A3C over ``cfg.workers`` processes (CPU)."""

    def __init__(self, cfg: TrainConfig, run: RunDir) -> None:
        self.cfg = cfg
        self.run = run
        torch.manual_seed(cfg.seed)
        self.dataset = envs_mod.open_dataset(cfg.data)
        family = self.dataset.family
        # The workers' episode loop needs the resolved training cap (None = the family's).
        self.cfg = cfg = cfg.resolved_for(family.name)
        mcfg = model_config_for(cfg)
        prior, self.prior_provenance = load_family_prior(cfg.prior, family, mcfg.uses_commonsense)
        self.agent, self.model_build = build_for_family(mcfg, family, prior)
        self.teacher_path: str | None = None
        if cfg.teacher is not None:
            self.teacher_path = load_agent(cfg.teacher)[1]["path"]
        self.optimizer = SharedAdam(self.agent.parameters(), lr=cfg.lr)
        self.frames = 0
        self.episodes = 0
        self.updates = 0
        self.last_ckpt: str | None = None
        ckpt = latest_checkpoint(run.path) if cfg.resume else None
        if ckpt is not None:
            state = load_checkpoint(ckpt)
            self.agent.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
            c = state["counters"]
            self.frames, self.episodes, self.updates = (
                int(c["frames"]),
                int(c["episodes"]),
                int(c["updates"]),
            )
            self.last_ckpt = str(ckpt)
            run.resume_at(self.frames)
            run.log.info(
                f"resumed A3C from {ckpt} at {self.frames} frames (not bit-exact: Hogwild)"
            )
        self.agent.share_memory()
        self.optimizer.share_memory()

    def save(self) -> Path:
        path = checkpoint_path(self.run.path, self.frames)
        # Clone: workers keep writing the shared tensors while torch.save serialises them.
        model = {k: v.detach().clone() for k, v in self.agent.state_dict().items()}
        opt = self.optimizer.state_dict()
        opt["state"] = {
            i: {k: (v.clone() if isinstance(v, Tensor) else v) for k, v in s.items()}
            for i, s in opt["state"].items()
        }
        save_checkpoint(
            path,
            {
                "model": model,
                "optimizer": opt,
                "counters": {
                    "frames": self.frames,
                    "episodes": self.episodes,
                    "updates": self.updates,
                },
                "rng": capture_rng(),
                "trainer": {"kind": "a3c", "workers": self.cfg.workers},
                "config": self.cfg.to_dict(),
                "model_build": self.model_build,
                "teacher": self.teacher_path,
            },
        )
        prune_checkpoints(self.run.path, self.cfg.keep_checkpoints)
        self.last_ckpt = str(path)
        return path

    def train(self) -> dict[str, Any]:
        cfg = self.cfg
        ctx = mp.get_context("spawn")  # fresh interpreters: no forked torch thread pools / EGL
        frames = ctx.Value("q", self.frames)
        episodes = ctx.Value("q", self.episodes)
        stop = ctx.Event()
        out: Any = ctx.Queue()
        procs = [
            ctx.Process(
                target=worker_main,
                args=(
                    r,
                    cfg,
                    self.model_build,
                    self.agent,
                    self.optimizer,
                    frames,
                    episodes,
                    stop,
                    out,
                    self.teacher_path,
                ),
                name=f"a3c-worker-{r}",
                daemon=True,
            )
            for r in range(cfg.workers)
        ]
        t_start = time.time()
        for p in procs:
            p.start()
        total, unit = budget(cfg)
        bar = Progress(total, self.episodes if unit == "episodes" else self.frames, cfg.progress)
        window = EpisodeWindow()
        loss_sums: dict[str, float] = {}
        loss_n = 0
        next_log = (self.frames // cfg.log_every + 1) * cfg.log_every
        next_ckpt = (self.frames // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        t0, f0 = time.perf_counter(), self.frames
        t_log, f_log = t0, self.frames
        last_sr = last_spl = 0.0
        error: str | None = None
        diverged: str | None = None

        first: list[tuple[float, int]] = []  # (time, frames) of the first finished episode

        def count(payload: dict[str, Any]) -> None:
            if not first:
                first.append((time.perf_counter(), self.frames))
            self.frames += int(payload["frames"])
            self.episodes += 1
            self.updates += 1

        try:
            while True:
                try:
                    kind, rank, payload = out.get(timeout=0.2)
                except queue_mod.Empty:
                    if not any(p.is_alive() for p in procs):
                        break
                    continue
                if kind == "ready":
                    self.run.log.info(f"A3C worker {rank} ready after {payload - t_start:.1f} s")
                    continue
                if kind == "error":
                    error = f"A3C worker {rank} failed:\n{payload}"
                    break
                if kind == "diverged":
                    diverged = f"A3C worker {rank}: {payload}"
                    break
                count(payload)
                window.add(payload["record"])
                for k, v in payload["stats"].items():
                    loss_sums[k] = loss_sums.get(k, 0.0) + v
                loss_n += 1
                if self.frames >= next_log:
                    now = time.perf_counter()
                    row: dict[str, Any] = {
                        "frames": self.frames,
                        "episodes": self.episodes,
                        "updates": self.updates,
                        **window.summary(),
                        "window_episodes": window.episodes,
                        "fps": (self.frames - f_log) / max(now - t_log, 1e-9),
                        "time": time.time(),
                        **{k: v / max(loss_n, 1) for k, v in loss_sums.items()},
                    }
                    if self.run.metrics is not None:
                        self.run.metrics.write(row)
                    last_sr = row["sr"] if row["sr"] is not None else last_sr
                    last_spl = row["spl"] if row["spl"] is not None else last_spl
                    window, loss_sums, loss_n = EpisodeWindow(), {}, 0
                    t_log, f_log = now, self.frames
                    while next_log <= self.frames:
                        next_log += cfg.log_every
                if self.frames >= next_ckpt:
                    self.save()
                    while next_ckpt <= self.frames:
                        next_ckpt += cfg.checkpoint_every
                fps = (self.frames - f0) / max(time.perf_counter() - t0, 1e-9)
                bar.update(
                    self.episodes if unit == "episodes" else self.frames,
                    fps=fps,
                    episodes=self.episodes,
                    sr=last_sr,
                    spl=last_spl,
                )
                if finished(cfg, self.frames, self.episodes):
                    break
        finally:
            stop.set()
            bar.close()
            # Drain so no worker blocks on a full queue pipe while we join it.
            # Their last updates (already applied to the shared model) are still counted.
            deadline = time.time() + 60
            while time.time() < deadline:
                alive = any(p.is_alive() for p in procs)
                try:
                    kind, rank, payload = out.get(timeout=0.1)
                except queue_mod.Empty:
                    if alive:
                        continue
                    break
                if kind == "episode":
                    count(payload)
                elif kind == "error" and error is None:
                    error = f"A3C worker {rank} failed:\n{payload}"
            for p in procs:
                p.join(timeout=5)
                if p.is_alive():  # only our own worker processes, by handle
                    p.terminate()
                    p.join()
        t_end = time.perf_counter()
        codes = {p.name: p.exitcode for p in procs}
        if error:
            raise RuntimeError(error)
        if diverged:
            raise TrainingDiverged(diverged + f" Last good checkpoint: {self.last_ckpt or 'none'}")
        bad = {n: c for n, c in codes.items() if c not in (0, None)}
        if bad:
            raise RuntimeError(f"A3C workers exited abnormally: {bad}")
        self.save()
        return {
            "frames": self.frames,
            "episodes": self.episodes,
            "updates": self.updates,
            "checkpoint": self.last_ckpt,
            "fps": (self.frames - f0) / max(time.perf_counter() - t0, 1e-9),
            # frames/s once the workers run (without their start-up: spawn + imports + env)
            "fps_steady": (
                (self.frames - first[0][1]) / max(t_end - first[0][0], 1e-9) if first else 0.0
            ),
            "worker_exit_codes": codes,
        }

    def close(self) -> None:
        pass
