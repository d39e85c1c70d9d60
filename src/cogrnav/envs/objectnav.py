"""``ObjectNavEnv``: one ObjectNav episode at a time on the offline dataset (Gymnasium API).

Rules (DESIGN §3): actions 0 MoveAhead, 1 RotateLeft, 2 RotateRight, 3 LookUp, 4 LookDown, 5 Done;
a move that is not a graph edge fails and the agent stays (it still counts as a step); Done ends
the episode and succeeds iff an instance of the target type is visible; reward −0.01 per step and
+5 for the successful Done; truncation after ``max_steps`` actions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cogrnav.envs.core import (
    NO_ACTION,
    EnvConfig,
    SceneArrays,
    empty_obs,
    episode_record,
    fill_features,
    observation_space,
    step_rewards,
)
from cogrnav.envs.episodes import sample_task
from cogrnav.offline.actions import DONE, NUM_ACTIONS
from cogrnav.offline.reader import OfflineDataset


def as_dataset(dataset: OfflineDataset | str | Path) -> OfflineDataset:
    return dataset if isinstance(dataset, OfflineDataset) else OfflineDataset(dataset)


class ObjectNavEnv(gym.Env[dict[str, np.ndarray], np.int64]):
    """Single ObjectNav env. Observation: docs/contracts.md "Env" (no batch dimension).

    ``reset(options={"scene": name, "target": type name or index, "start": viewpoint key})`` pins
    what is given; the rest is sampled (cogrnav.envs.episodes: uniform scene of the split, target
    uniform among types visible in the scene, start uniform among views where the target is
    reachable and not visible). The final step's ``info`` is the per-episode record.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dataset: OfflineDataset | str | Path,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; use one of "
                f"{self.metadata['render_modes']} (the view's RGB from images.hdf5) or None"
            )
        self.render_mode = render_mode
        self.dataset = as_dataset(dataset)
        self.config = config or EnvConfig()
        self.family = self.dataset.family
        self.scene_names = list(self.config.scenes) or self.dataset.split(self.config.split)
        if not self.scene_names:
            raise ValueError(f"split {self.config.split!r} of {self.dataset.root} has no scenes")
        self.observation_space = observation_space(self.family)  # type: ignore[assignment]
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._arrays: dict[str, SceneArrays] = {}
        self._cur: SceneArrays | None = None
        self._view = 0
        self._target = 0
        self._start = 0
        self._actions: list[int] = []
        self._return = 0.0
        self._max_steps = self.config.max_steps
        self._done = True

    def arrays(self, scene: str) -> SceneArrays:
        """Per-scene lookup arrays (kept for the env's lifetime)."""
        if scene not in self._arrays:
            self._arrays[scene] = SceneArrays(
                self.dataset.scene(scene),
                self.config.obs_features,
                self.config.detection_min_score,
                self.config.float32_cache,
            )
        return self._arrays[scene]

    # -- gym API -----------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        opts = options or {}
        rng = self.np_random
        scene = opts.get("scene") or self.scene_names[int(rng.integers(len(self.scene_names)))]
        arrs = self.arrays(str(scene))
        target = opts.get("target")
        if isinstance(target, str):
            target = self.family.target_index(target)
        start = opts.get("start")
        if start is None:
            t, v = sample_task(rng, arrs.scene, self.config.start_horizons, target)
        else:
            if start not in arrs.index:
                raise ValueError(f"start {start!r} is not a viewpoint of {scene}")
            v = arrs.index[start]
            t = (
                int(target)
                if target is not None
                else int(rng.choice(arrs.scene.targets_present() or [0]))
            )
        self._cur, self._view, self._start, self._target = arrs, v, v, int(t)
        self._actions, self._return, self._done = [], 0.0, False
        self._max_steps = self.config.max_steps_for(arrs.room_type)
        return self._obs(NO_ACTION), self._task_info()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._done or self._cur is None:
            raise RuntimeError("step() after the episode ended: call reset()")
        a = int(action)
        if not 0 <= a < NUM_ACTIONS:
            raise ValueError(f"action {action!r} outside 0..{NUM_ACTIONS - 1}")
        arrs = self._cur
        reward, term, success = step_rewards(
            arrs.visible[[self._view], self._target], np.array([a]),
            self.config.step_penalty, self.config.success_reward,
        )  # fmt: skip
        if a != DONE:
            self._view = int(arrs.transitions[self._view, a])
        self._actions.append(a)
        self._return += float(reward[0])
        terminated = bool(term[0])
        truncated = not terminated and len(self._actions) >= self._max_steps
        info: dict[str, Any] = {}
        if terminated or truncated:
            self._done = True
            info = self._record(bool(success[0]))
        return self._obs(a), float(reward[0]), terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """``render_mode="rgb_array"``: the current view's (H, W, 3) uint8 RGB from the scene's
        images.hdf5 (a :class:`~cogrnav.offline.DatasetError` names it when it is missing);
        ``None`` without a render mode."""
        if self.render_mode is None:
            return None
        arrs = self.current
        return arrs.scene.image(arrs.keys[self._view])

    # -- helpers -----------------------------------------------------------------------------
    @property
    def optimal_length(self) -> int:
        """Shortest path from the start in actions, + 1 for Done (−1+1 = 0 if unreachable)."""
        assert self._cur is not None
        d = int(self._cur.distance[self._start, self._target])
        return d + 1 if d >= 0 else 0

    @property
    def view(self) -> int:
        """Index of the current viewpoint in the current scene."""
        return self._view

    @property
    def current(self) -> SceneArrays:
        assert self._cur is not None, "call reset() first"
        return self._cur

    @property
    def target(self) -> int:
        return self._target

    def _task_info(self) -> dict[str, Any]:
        arrs = self.current
        return {
            "scene": arrs.name,
            "room_type": arrs.room_type,
            "target": self.family.targets[self._target],
            "start": arrs.keys[self._start],
            "optimal_length": self.optimal_length,
        }

    def _record(self, success: bool) -> dict[str, Any]:
        arrs = self.current
        return episode_record(
            scene=arrs.name, room_type=arrs.room_type, target=self.family.targets[self._target],
            start=arrs.keys[self._start], actions=self._actions, success=success,
            optimal_length=self.optimal_length, ret=self._return,
        )  # fmt: skip

    def _obs(self, prev_action: int) -> dict[str, np.ndarray]:
        arrs = self.current
        obs = empty_obs(self.family, 1)
        fill_features(obs, np.array([0]), arrs, np.array([self._view]))
        obs["target"][0] = self._target
        obs["target_category"][0] = self.family.category_index(self.family.targets[self._target])
        obs["prev_action"][0] = prev_action
        out: dict[str, Any] = {k: v[0] for k, v in obs.items()}
        # Discrete entries as np.int64 scalars (shape (), dtype int64, as the contract says).
        for k in ("target", "target_category", "prev_action"):
            out[k] = np.int64(out[k])
        return out


def make_env(
    data: OfflineDataset | str | Path,
    config: EnvConfig | None = None,
    render_mode: str | None = None,
    **config_fields: Any,
) -> ObjectNavEnv:
    """The ``gymnasium.make("cogrnav/ObjectNav-v0", data=ROOT, ...)`` entry point: ``config``, or
    an :class:`EnvConfig` built from the remaining keywords (``split="val"``, ``max_steps=...``)."""
    if config is not None and config_fields:
        raise TypeError(
            f"pass either config= or EnvConfig fields, not both ({sorted(config_fields)})"
        )
    return ObjectNavEnv(data, config or EnvConfig(**config_fields), render_mode=render_mode)
