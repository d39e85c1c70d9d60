"""``BatchedObjectNav``: B ObjectNav episodes stepped together in numpy.

The rules are the single env's (``cogrnav.envs.core``). Per step, everything is vectorised over
the batch: the next view comes from a transitions table concatenated over scenes (global view
index = scene offset + local view), success/visibility from a concatenated (N, T) table, and the
observation by one fancy-indexed gather per scene present in the batch (a loop over distinct
scenes, not over envs or features).

Autoreset is *same-step* (gymnasium ``AutoresetMode.SAME_STEP``): when an episode ends, the
returned reward/terminated/truncated belong to the finished episode, but the returned observation
is the first observation of the slot's next episode, and ``infos["episodes"]`` lists the finished
episodes' records (also in gymnasium's vector form: ``infos["final_info"][field]`` (B,) with the
masks ``infos["_final_info"]`` and ``infos["final_info"]["_" + field]``; not with
``fast_episodes``). ``infos["first"]`` (B,) marks slots whose observation starts an episode
(reset a recurrent policy's state there); ``infos["active"]`` (B,) is False for slots with nothing
left to run in fixed-episode mode.

Fixed-episode mode (evaluation): with ``episodes=[...]``, slot ``i`` starts episode ``i`` and
every finishing slot takes the next unstarted episode until the list is exhausted; then it is
inactive (its actions are ignored, reward 0, never terminated). ``done`` is True when every
episode of the list has finished.

Observations: ``EnvConfig.observations="full"`` returns the feature arrays every step (the
contract); ``"indices"`` returns the global view index ``view`` instead and the features stay
resident in a :class:`cogrnav.envs.features.FeatureStore` (``FeatureStore.for_env(env)``) that
the model's input stage gathers from -- the trainers' and the evaluator's path.

Memory (``full``): each scene's features are read on first use and then kept for the env's
lifetime (~50 KB per viewpoint for the float16 ResNet map + ~12 KB for the 22 detection slots;
twice the map with ``EnvConfig.float32_cache``). Restrict ``EnvConfig.scenes`` to bound it. In
``indices`` mode the env itself reads no feature file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from cogrnav.envs.core import (
    NO_ACTION,
    EnvConfig,
    SceneArrays,
    empty_obs,
    episode_record,
    fill_features,
    index_observation_space,
    observation_space,
    step_rewards,
)
from cogrnav.envs.episodes import Episode, sample_task, start_mask, valid_targets
from cogrnav.envs.objectnav import as_dataset
from cogrnav.offline.actions import DONE, NUM_ACTIONS
from cogrnav.offline.reader import OfflineDataset


class BatchedObjectNav(VectorEnv):  # type: ignore[type-arg]
    """B ObjectNav envs in one numpy state (see the module docstring).

    A subclass of ``gymnasium.vector.VectorEnv`` (same-step autoreset); spaces are the single
    env's batched by ``batch_space``.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        dataset: OfflineDataset | str | Path,
        num_envs: int,
        config: EnvConfig | None = None,
        episodes: Sequence[Episode] | None = None,
    ) -> None:
        self.dataset = as_dataset(dataset)
        self.config = config or EnvConfig()
        self.family = self.dataset.family
        self.num_envs = int(num_envs)
        self.episodes = list(episodes) if episodes is not None else None
        if self.episodes is not None:
            names = list(dict.fromkeys(e.scene for e in self.episodes))
        else:
            names = list(self.config.scenes) or self.dataset.split(self.config.split)
        if not names:
            raise ValueError("BatchedObjectNav: no scenes (empty split or empty episode list)")
        self.scene_names = names
        self.sid_of = {n: i for i, n in enumerate(names)}
        self.arrays = [
            SceneArrays(
                self.dataset.scene(n),
                self.config.obs_features,
                self.config.detection_min_score,
                self.config.float32_cache,
            )
            for n in names
        ]
        sizes = np.array([len(a.keys) for a in self.arrays])
        self.offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)  # (S,)
        # Small tables concatenated over scenes (global view g = offsets[s] + local view).
        self.transitions = np.concatenate([a.transitions for a in self.arrays]).astype(
            np.int64
        )  # (N, 5) local
        self.visible = np.concatenate([a.visible for a in self.arrays])  # (N, T) bool
        self.distance = np.concatenate([a.distance for a in self.arrays])  # (N, T) int32
        self.max_steps_of = np.array([self.config.max_steps_for(a.room_type) for a in self.arrays])
        self.target_category = np.array(
            [self.family.category_index(t) for t in self.family.targets], dtype=np.int64
        )  # (T,)

        self.indices = self.config.observations == "indices"
        if self.config.observations not in ("full", "indices"):
            raise ValueError(
                f"EnvConfig.observations={self.config.observations!r}: use 'full' or 'indices'"
            )
        self.single_observation_space = (
            index_observation_space(self.family, int(sizes.sum()))
            if self.indices
            else observation_space(self.family)
        )
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self.closed = False

        B = self.num_envs
        cap = int(self.max_steps_of.max())
        self.sid = np.zeros(B, np.int64)  # scene index per slot
        self.view = np.zeros(B, np.int64)  # local view per slot
        self.start = np.zeros(B, np.int64)
        self.target = np.zeros(B, np.int64)
        self.prev_action = np.full(B, NO_ACTION, np.int64)
        self.length = np.zeros(B, np.int64)
        self.ret = np.zeros(B, np.float64)
        self.episode_id = np.full(B, -1, np.int64)
        self.active = np.zeros(B, bool)
        self.actions = np.zeros((B, cap), np.int8)  # action history per slot
        self._next_episode = 0
        self._finished = 0
        self._rng = np.random.default_rng()
        self.fast = bool(self.config.fast_episodes) and self.episodes is None
        if self.fast:
            self._build_sampler_tables()

    def _build_sampler_tables(self) -> None:
        """Flat tables for :meth:`_begin_many`: each scene's valid targets and, per (scene,
        candidate), the slice of valid start views (the sequential sampler's rule, as arrays)."""
        hz = self.config.start_horizons
        cands = [valid_targets(a.scene, hz) for a in self.arrays]
        empty = [a.name for a, c in zip(self.arrays, cands, strict=True) if not c]
        if empty:
            raise ValueError(f"BatchedObjectNav: no target with a valid start in {empty}")
        S, J = len(cands), max(len(c) for c in cands)
        self._n_cand = np.array([len(c) for c in cands], np.int64)  # (S,)
        self._cand = np.zeros((S, J), np.int64)  # (S, J) target index of candidate j
        self._start_off = np.zeros((S, J), np.int64)
        self._start_cnt = np.ones((S, J), np.int64)
        flat: list[np.ndarray] = []
        off = 0
        for s, (arrs, c) in enumerate(zip(self.arrays, cands, strict=True)):
            for j, t in enumerate(c):
                start_mask(arrs.scene, t, hz)
                starts = arrs.scene.task_cache[("starts", t, tuple(hz))]
                self._cand[s, j] = t
                self._start_off[s, j], self._start_cnt[s, j] = off, starts.size
                flat.append(starts.astype(np.int64))
                off += starts.size
        self._starts = np.concatenate(flat)  # (sum of starts,) local view indices

    def _begin_many(self, slots: np.ndarray) -> None:
        """Start sampled episodes in ``slots`` with one vectorised draw (``fast_episodes``)."""
        k = slots.size
        rng = self._rng
        s = rng.integers(len(self.arrays), size=k)
        j = np.minimum((rng.random(k) * self._n_cand[s]).astype(np.int64), self._n_cand[s] - 1)
        i = (rng.random(k) * self._start_cnt[s, j]).astype(np.int64)
        v = self._starts[self._start_off[s, j] + np.minimum(i, self._start_cnt[s, j] - 1)]
        self.sid[slots], self.view[slots], self.start[slots] = s, v, v
        self.target[slots] = self._cand[s, j]
        self.episode_id[slots] = self._next_episode + np.arange(k)
        self._next_episode += k
        self.prev_action[slots] = NO_ACTION
        self.length[slots] = 0
        self.ret[slots] = 0.0
        self.active[slots] = True

    def _stats(self, slots: np.ndarray, success: np.ndarray) -> dict[str, np.ndarray]:
        """Finished episodes in ``slots`` as arrays (the record fields the trainers aggregate)."""
        d = self.distance[self.offsets[self.sid[slots]] + self.start[slots], self.target[slots]]
        opt = np.where(d >= 0, d + 1, 0)
        n = self.length[slots]
        spl = np.where(success & (opt > 0), opt / np.maximum(np.maximum(opt, n), 1), 0.0)
        return {
            "success": success.astype(bool),
            "length": n.copy(),
            "optimal_length": opt.astype(np.int64),
            "spl": spl.astype(np.float64),
            "return": self.ret[slots].copy(),
            "scene": self.sid[slots].copy(),
        }

    # -- episode bookkeeping -----------------------------------------------------------------
    def _begin(self, b: int) -> None:
        """Start the next episode in slot ``b`` (sampled, or the next of the fixed list)."""
        if self.episodes is not None:
            if self._next_episode >= len(self.episodes):
                self.active[b] = False
                return
            ep = self.episodes[self._next_episode]
            self._next_episode += 1
            s = self.sid_of[ep.scene]
            arrs = self.arrays[s]
            if ep.start not in arrs.index:
                raise ValueError(
                    f"episode {ep.id}: start {ep.start!r} is not a viewpoint of {ep.scene}"
                )
            t, v, eid = self.family.target_index(ep.target), arrs.index[ep.start], ep.id
        else:
            s = int(self._rng.integers(len(self.arrays)))
            t, v = sample_task(self._rng, self.arrays[s].scene, self.config.start_horizons)
            eid = self._next_episode
            self._next_episode += 1
        self.sid[b], self.view[b], self.start[b], self.target[b] = s, v, v, t
        self.episode_id[b] = eid
        self.prev_action[b] = NO_ACTION
        self.length[b] = 0
        self.ret[b] = 0.0
        self.active[b] = True

    def _record(self, b: int, success: bool) -> dict[str, Any]:
        arrs = self.arrays[int(self.sid[b])]
        t = int(self.target[b])
        d = int(arrs.distance[self.start[b], t])
        n = int(self.length[b])
        return episode_record(
            scene=arrs.name, room_type=arrs.room_type, target=self.family.targets[t],
            start=arrs.keys[int(self.start[b])], actions=self.actions[b, :n].tolist(),
            success=success, optimal_length=d + 1 if d >= 0 else 0,
            episode_id=int(self.episode_id[b]), ret=float(self.ret[b]),
        )  # fmt: skip

    def _obs(self) -> dict[str, np.ndarray]:
        if self.indices:
            # Features stay resident (cogrnav.envs.features); inactive slots point at view 0.
            return {
                "view": np.where(self.active, self.offsets[self.sid] + self.view, 0),
                "target": self.target.copy(),
                "target_category": self.target_category[self.target],
                "prev_action": self.prev_action.copy(),
            }
        obs = empty_obs(self.family, self.num_envs)
        for s in np.unique(self.sid[self.active]):
            rows = np.flatnonzero(self.active & (self.sid == s))
            fill_features(obs, rows, self.arrays[int(s)], self.view[rows])
        obs["target"][:] = self.target
        obs["target_category"][:] = self.target_category[self.target]
        obs["prev_action"][:] = self.prev_action
        return obs

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current state (what the last ``reset`` / ``step`` returned)."""
        return self._obs()

    @property
    def done(self) -> bool:
        """Fixed-episode mode: every episode of the list has finished."""
        return self.episodes is not None and self._finished >= len(self.episodes)

    # -- gym API -----------------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start B episodes (the first B of the fixed list, or sampled from ``seed``)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._next_episode = 0
        self._finished = 0
        self.active[:] = False
        if self.fast:
            self._begin_many(np.arange(self.num_envs))
        else:
            for b in range(self.num_envs):
                self._begin(b)
        return self._obs(), {
            "first": self.active.copy(),
            "active": self.active.copy(),
            "episodes": [],
        }

    def step(
        self, actions: Any
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        act = self.active.copy()
        if ((a[act] < 0) | (a[act] >= NUM_ACTIONS)).any():
            raise ValueError(f"actions must be in 0..{NUM_ACTIONS - 1}, got {a[act]}")
        a = np.where(act, a, DONE)  # inactive slots: a harmless placeholder, masked below
        g = self.offsets[self.sid] + self.view  # (B,) global view
        reward, terminated, success = step_rewards(
            self.visible[g, self.target], a, self.config.step_penalty, self.config.success_reward
        )
        moving = act & (a != DONE)
        self.view = np.where(moving, self.transitions[g, np.minimum(a, DONE - 1)], self.view)
        rows = np.flatnonzero(act)
        self.actions[rows, self.length[rows]] = a[rows]
        self.length += act
        self.ret += np.where(act, reward, 0.0)
        self.prev_action = np.where(act, a, self.prev_action)
        terminated &= act
        truncated = act & ~terminated & (self.length >= self.max_steps_of[self.sid])
        reward = np.where(act, reward, 0.0).astype(np.float32)
        records: list[dict[str, Any]] = []
        first = np.zeros(self.num_envs, bool)
        ended = np.flatnonzero(terminated | truncated)
        infos: dict[str, Any] = {}
        if self.fast:
            infos["episode_stats"] = self._stats(ended, success[ended])
            self._finished += ended.size
            if ended.size:
                self._begin_many(ended)
            first[ended] = True
        else:
            for b in ended:
                records.append(self._record(int(b), bool(success[b])))
                # gymnasium's convention too: infos["final_info"][field][b] + "_final_info" mask.
                self._add_info(infos, {"final_info": records[-1]}, int(b))
                self._finished += 1
                self._begin(int(b))
                first[b] = self.active[b]
        infos.update(episodes=records, first=first, active=self.active.copy())
        return self._obs(), reward, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        self.arrays = []

    # -- state for oracle agents and figures -------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """Per-slot simulator state: scene index, local view, target, active (all (B,))."""
        return {
            "sid": self.sid.copy(),
            "view": self.view.copy(),
            "target": self.target.copy(),
            "active": self.active.copy(),
        }

    def global_view(self) -> np.ndarray:
        """(B,) global view index into ``transitions`` / ``visible`` / ``distance``."""
        return self.offsets[self.sid] + self.view
