"""A trained agent as a policy: ``load_policy(path).act(obs_batch, done_mask)``.

Greedy (argmax) by default, as the VTNet lineage evaluates; ``decode="sample"`` draws actions
from pi(.|s) with a seeded generator instead, as SAVN's evaluation does (docs/paper-mapping.md,
"Decoding at evaluation").

Used by the evaluation runner, the checkpoint selection, PR (the frozen teacher) and the
deployment runtime. The network is rebuilt from the ``model_build`` record stored in the
checkpoint (config + buffer shapes); the prior and GloVe vectors come back from the state dict,
so no dataset or prior file is needed to load a policy.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from cogrnav.models import Agent, Hidden, reset_hidden
from cogrnav.train.builder import agent_from_build
from cogrnav.train.checkpoint import load_checkpoint, resolve_checkpoint

NO_ACTION = 6  # prev_action value of the first observation of an episode


def load_agent(
    path: Path | str, device: str | torch.device = "cpu"
) -> tuple[Agent, dict[str, Any]]:
    """The agent of a checkpoint file or run folder, in eval mode with frozen parameters.

    Returns ``(agent, info)`` where ``info`` has ``path``, ``config`` (TrainConfig dict),
    ``model_build`` and ``counters``.
    """
    ckpt_path = resolve_checkpoint(Path(path))
    ckpt = load_checkpoint(ckpt_path, map_location="cpu")
    if "model_build" not in ckpt or "model" not in ckpt:
        raise ValueError(f"checkpoint {ckpt_path} lacks 'model'/'model_build'; not a cogrnav agent")
    agent = agent_from_build(ckpt["model_build"], ckpt["model"]).to(device)
    agent.eval()
    for p in agent.parameters():
        p.requires_grad_(False)
    info = {
        "path": str(ckpt_path),
        "config": ckpt.get("config", {}),
        "model_build": ckpt["model_build"],
        "counters": ckpt.get("counters", {}),
    }
    return agent, info


def obs_to_torch(obs: Mapping[str, Any], device: torch.device) -> dict[str, Tensor]:
    """Observation batch of numpy arrays (B, ...) -> tensors on ``device`` (same dtypes)."""
    out: dict[str, Tensor] = {}
    for k, v in obs.items():
        if isinstance(v, Tensor):
            out[k] = v.to(device, non_blocking=True)
        else:
            out[k] = torch.from_numpy(np.ascontiguousarray(v)).to(device, non_blocking=True)
    return out


class Policy:
    """Actions for a batch of B envs, carrying the LSTM state across steps: greedy (argmax) by
    default, sampled from pi(.|s) after :meth:`set_decode` ``("sample", seed)``.

    ``act(obs, done_mask)``: ``obs`` is the env's observation batch (dict of (B, ...) arrays);
    ``done_mask`` (B,) bool marks envs whose previous episode just ended (so ``obs`` starts a new
    one). The state of those envs, and of any env whose ``prev_action`` is 6 ("none", episode
    start), is zeroed before the step. A change of B starts fresh.
    """

    observations = "indices"
    """The evaluator may run the env in ``observations="indices"`` mode: :meth:`bind` then builds
    (or reuses) the resident feature store and :meth:`logits` gathers from it."""

    def __init__(
        self,
        agent: Agent,
        device: str | torch.device = "cpu",
        info: dict[str, Any] | None = None,
        amp: torch.dtype | None = None,
    ):
        self.agent = agent
        self.device = torch.device(device)
        self.info = info or {}
        self.hidden: Hidden | None = None
        self.amp = amp  # autocast dtype (None: float32, the reference evaluation)
        self.store: Any = None
        self.env: Any = None
        self.decode = "greedy"
        self._gen: torch.Generator | None = None
        self.pair_cache = True
        """In ``indices`` mode with the agent in eval mode, compute the (view, target) part of a
        step (:meth:`Agent.view_target_features`) once per pair and reuse it: in an evaluation,
        episodes revisit the same views for the same target. False = the full forward each
        step. The cache is cleared by :meth:`bind`, :meth:`set_prior` and :meth:`clear_cache`
        (call the last after changing the agent's weights in place)."""
        self._pairs: _PairCache | None = None

    def set_decode(self, decode: str, seed: int = 0) -> None:
        """``greedy`` (argmax) or ``sample`` (a draw from pi(.|s), reproducible from ``seed``:
        the same checkpoint, episode list, batch size and seed give the same records)."""
        if decode not in ("greedy", "sample"):
            raise ValueError(f"Policy decode must be 'greedy' or 'sample', got {decode!r}")
        self.decode = decode
        self._gen = None
        if decode == "sample":
            self._gen = torch.Generator(device=self.device)
            self._gen.manual_seed(int(seed))

    def set_prior(self, prior: np.ndarray | Tensor, label: str = "") -> None:
        """Evaluate with another co-occurrence prior M ``(T, C)`` than the one trained with
        (e.g. one that matches shifted test rooms). Only the COGR variants read M; for the
        others this raises, since the swap would silently change nothing."""
        if not self.agent.cfg.uses_commonsense:
            raise ValueError(
                f"variant {self.agent.cfg.variant!r} reads no prior: a prior swap would change "
                "nothing"
            )
        m = torch.as_tensor(np.asarray(prior), dtype=torch.float32)
        if tuple(m.shape) != tuple(self.agent.prior.shape):
            raise ValueError(
                f"prior of shape {tuple(m.shape)} does not match the checkpoint's "
                f"{tuple(self.agent.prior.shape)} (targets x categories of its family)"
            )
        if not torch.isfinite(m).all():
            raise ValueError("prior contains NaN/inf")
        with torch.no_grad():
            self.agent.prior.copy_(m.to(self.agent.prior.device))
        self.info["prior_override"] = label or "custom"
        self.clear_cache()

    def clear_cache(self) -> None:
        """Forget the cached (view, target) features (see :attr:`pair_cache`)."""
        self._pairs = None

    def bind(self, env: Any) -> None:
        """Attach to a batched env; in ``indices`` mode gather its scenes' resident features."""
        ds = getattr(env, "dataset", None)
        check_family(self.info, getattr(env, "family", None), getattr(ds, "root", None))
        self.hidden = None
        self.store = None
        self.env = env
        self.clear_cache()
        if getattr(env, "indices", False):
            from cogrnav.envs.features import cached_store
            from cogrnav.precision import store_dtype

            self.store = cached_store(env, store_dtype(self.amp), self.device)

    @property
    def variant(self) -> str:
        return str(self.info.get("model_build", {}).get("model_config", {}).get("variant", "?"))

    def reset(self, batch_size: int | None = None) -> None:
        """Forget the recurrent state (of all envs)."""
        self.hidden = (
            None if batch_size is None else self.agent.initial_state(batch_size, self.device)
        )

    @torch.no_grad()
    def logits(
        self, obs: Mapping[str, Any], done_mask: np.ndarray | Tensor | None = None
    ) -> Tensor:
        """Action logits (B, 6) for one step (advances the recurrent state)."""
        active = getattr(self.env, "active", None) if "view" in obs else None
        if active is not None and 0 < int(active.sum()) < len(active) == len(obs["view"]):
            return self._logits_active(obs, done_mask, np.flatnonzero(active))
        return self._logits(obs, done_mask)

    def _logits(self, obs: Mapping[str, Any], done_mask: np.ndarray | Tensor | None) -> Tensor:
        if "view" in obs:
            if self.store is None:
                raise RuntimeError(
                    "Policy: an observations='indices' batch needs bind(env) first (the store)"
                )
            dtype = self.store.dtype if self.amp is not None else torch.float32
            if self.pair_cache and not self.agent.training:
                return self._logits_cached(obs, done_mask, dtype)
            t = self.store.observe(obs, dtype)
        else:
            t = obs_to_torch(obs, self.device)
        hidden = self._reset_starts(t["prev_action"], done_mask)
        from cogrnav.precision import autocast

        with autocast(self.device, self.amp):
            logits, _, self.hidden = self.agent(t, hidden)
        return logits.float()

    def _reset_starts(self, prev_action: Tensor, done_mask: np.ndarray | Tensor | None) -> Hidden:
        """The recurrent state with episode starts zeroed (a new one when B changed)."""
        b = int(prev_action.shape[0])
        hidden = self.hidden
        if hidden is None or hidden[0].shape[0] != b:
            hidden = self.agent.initial_state(b, self.device)
        start = prev_action == NO_ACTION
        if done_mask is not None:
            start = start | torch.as_tensor(np.asarray(done_mask), device=self.device).bool()
        return reset_hidden(hidden, start)

    def _logits_cached(
        self, obs: Mapping[str, Any], done_mask: np.ndarray | Tensor | None, dtype: torch.dtype
    ) -> Tensor:
        """:meth:`_logits` in indices mode with the (view, target) features cached: only pairs
        not seen before run the graph and fusion (one sub-batch); the LSTM step runs on all."""
        from cogrnav.precision import autocast

        view = _np64(obs["view"])
        target = _np64(obs["target"])
        if self._pairs is None:
            self._pairs = _PairCache(self.store.num_views, self.agent.num_targets)
        pairs = self._pairs
        keys = view * pairs.num_targets + target
        rows = pairs.table[keys]
        miss = np.flatnonzero(rows < 0)
        if len(miss):
            _, first = np.unique(keys[miss], return_index=True)
            new = miss[first]  # one row per unseen pair
            sub = {
                k: np.asarray(_as_numpy(obs[k]))[new]
                for k in ("view", "target", "target_category", "prev_action")
            }
            with autocast(self.device, self.amp):
                feats = self.agent.view_target_features(self.store.observe(sub, dtype))
            pairs.add(keys[new], feats)
            rows = pairs.table[keys]
        small = {
            "prev_action": torch.as_tensor(_np64(obs["prev_action"]), device=self.device),
            "target": torch.as_tensor(target, device=self.device),
        }
        hidden = self._reset_starts(small["prev_action"], done_mask)
        features = pairs.rows(torch.as_tensor(rows, device=self.device))
        with autocast(self.device, self.amp):
            logits, _, self.hidden = self.agent.step_from_features(features, small, hidden)
        return logits.float()

    def _logits_active(
        self, obs: Mapping[str, Any], done_mask: np.ndarray | Tensor | None, rows: np.ndarray
    ) -> Tensor:
        """:meth:`logits` for the active slots only (the tail of a fixed episode list, where
        most slots have nothing left to run): gather, forward and state update on ``rows``;
        the other slots get zero logits (their actions are ignored) and keep their state."""
        b = len(np.asarray(obs["view"]))
        sub = {
            k: np.asarray(obs[k])[rows]
            for k in ("view", "target", "target_category", "prev_action")
        }
        mask = None if done_mask is None else np.asarray(done_mask)[rows]
        if self.hidden is None or self.hidden[0].shape[0] != b:
            self.hidden = self.agent.initial_state(b, self.device)
        full = self.hidden
        idx = torch.as_tensor(rows, device=self.device)
        self.hidden = (full[0].index_select(0, idx), full[1].index_select(0, idx))
        try:
            sub_logits = self._logits(sub, mask)  # (A, 6); advances the sub-batch state
        finally:
            h, c = self.hidden
            self.hidden = (full[0].index_copy(0, idx, h), full[1].index_copy(0, idx, c))
        out = sub_logits.new_zeros(b, sub_logits.shape[-1])
        out[idx] = sub_logits
        return out

    def act(
        self, obs: Mapping[str, Any], done_mask: np.ndarray | Tensor | None = None
    ) -> np.ndarray:
        """Actions (B,) int64: argmax (VTNet's evaluation; the paper does not say), or a draw
        from pi(.|s) under ``decode="sample"`` (SAVN's evaluation)."""
        logits = self.logits(obs, done_mask)
        if self.decode == "sample":
            probs = torch.softmax(logits.float(), -1)
            a = torch.multinomial(probs, 1, generator=self._gen).squeeze(-1)
            return a.cpu().numpy().astype(np.int64)
        return logits.argmax(-1).cpu().numpy().astype(np.int64)

    __call__ = act


def _as_numpy(x: Any) -> np.ndarray:
    return x.cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)


def _np64(x: Any) -> np.ndarray:
    return _as_numpy(x).astype(np.int64, copy=False)


class _PairCache:
    """Rows of :meth:`Agent.view_target_features` by (view, target): ``table`` (V * T,) int64
    maps ``view * T + target`` to a row of ``buf`` (-1 = not computed yet); ``buf`` grows by
    doubling."""

    def __init__(self, num_views: int, num_targets: int) -> None:
        self.num_targets = int(num_targets)
        self.table = np.full(int(num_views) * self.num_targets, -1, dtype=np.int64)
        self.buf: Tensor | None = None
        self.n = 0

    def add(self, keys: np.ndarray, feats: Tensor) -> None:
        k = len(keys)
        if self.buf is None:
            self.buf = feats.new_empty((max(1024, 2 * k), feats.shape[-1]))
        elif self.n + k > len(self.buf):
            grown = self.buf.new_empty((max(2 * len(self.buf), self.n + k), self.buf.shape[-1]))
            grown[: self.n] = self.buf[: self.n]
            self.buf = grown
        self.buf[self.n : self.n + k] = feats
        self.table[keys] = np.arange(self.n, self.n + k)
        self.n += k

    def rows(self, idx: Tensor) -> Tensor:
        assert self.buf is not None
        return self.buf.index_select(0, idx)


def check_family(info: Mapping[str, Any], family: Any, data: Any = None) -> None:
    """Refuse to run a checkpoint on scenes of another family (or another target / category
    list): its target embeddings, prior rows and detection slots are indexed by position, so an
    AI2-Thor agent on RoboThor-like apartments would silently look for the wrong objects."""
    from cogrnav.errors import DataError

    build = info.get("model_build") or {}
    if family is None or "num_targets" not in build:
        return
    trained = build.get("family")
    counts = (int(build["num_targets"]), int(build.get("num_categories", -1)))
    here = (len(family.targets), len(family.categories))
    if (trained is not None and trained != family.name) or counts != here:
        where = f" ({data})" if data is not None else ""
        raise DataError(
            f"checkpoint {info.get('path', '?')} was trained on the {trained!r} family with "
            f"{counts[0]} targets / {counts[1]} categories, but this dataset{where} is "
            f"{family.name!r} with {here[0]} / {here[1]}; evaluate it on a dataset of its own "
            f"family (the --data it was trained on, or one baked with the same --family)"
        )


def load_policy(path: Path | str, device: str | torch.device = "cpu") -> Policy:
    """A greedy :class:`Policy` from a checkpoint file or a run folder (its selected checkpoint
    when ``eval/summary.json`` exists, else its latest)."""
    agent, info = load_agent(path, device)
    return Policy(agent, device, info)
