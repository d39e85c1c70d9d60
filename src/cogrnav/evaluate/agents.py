"""Reference agents and the policy protocol the evaluation runner drives.

A policy maps a batch of observations (docs/contracts.md "Env", leading dim B) to actions:
``act(obs, done_mask) -> (B,) int64`` where ``done_mask[b]`` is True when ``obs[b]`` is the first
observation of a new episode (a recurrent policy resets slot ``b``'s state there). The trained
checkpoint policy (``cogrnav.train.policy.load_policy``) follows the same protocol. Agents that
need the simulator state (the oracle) also implement ``bind(env)``; the runner calls it first.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from cogrnav.envs.vector import BatchedObjectNav
from cogrnav.offline.actions import DONE, NUM_ACTIONS, NUM_MOVES


@runtime_checkable
class Policy(Protocol):
    """``act(obs_batch, done_mask) -> actions (B,)``; see the module docstring."""

    def act(self, obs: dict[str, np.ndarray], done_mask: np.ndarray) -> np.ndarray: ...


class RandomAgent:
    """Uniform over the 6 actions (including Done), seeded: the paper's "Random" row."""

    observations = "indices"  # reads no feature: the evaluator need not gather any

    def __init__(self, seed: int = 0, num_actions: int = NUM_ACTIONS) -> None:
        self.rng = np.random.default_rng(seed)
        self.num_actions = num_actions

    def act(self, obs: dict[str, np.ndarray], done_mask: np.ndarray) -> np.ndarray:
        return self.rng.integers(0, self.num_actions, size=len(done_mask), dtype=np.int64)


class OracleAgent:
    """Follows a shortest path on the BFS distance table and calls Done when the target is
    visible: SR 100 % and SPL 1.0 on every episode whose target is reachable.

    Needs the env's state, so the runner calls :meth:`bind` with the batched env. Ties between
    equally short moves break toward the lowest action index (deterministic).
    """

    observations = "indices"  # reads the simulator state, no feature

    def __init__(self) -> None:
        self.env: BatchedObjectNav | None = None

    def bind(self, env: BatchedObjectNav) -> None:
        self.env = env

    def act(self, obs: dict[str, np.ndarray], done_mask: np.ndarray) -> np.ndarray:
        env = self.env
        if env is None:
            raise RuntimeError(
                "OracleAgent.act before bind(env): the oracle reads the simulator state"
            )
        g = env.global_view()  # (B,)
        t = env.target  # (B,)
        d_now = env.distance[g, t]  # (B,)
        nxt = env.offsets[env.sid][:, None] + env.transitions[g]  # (B, 5) global next views
        d_next = env.distance[nxt, t[:, None]]  # (B, 5)
        good = (d_next == (d_now - 1)[:, None]) & (d_next >= 0)
        move = np.argmax(good, axis=1)  # first shortest-path move
        # Visible -> Done; unreachable (no good move) -> Done too, nothing better exists.
        return np.where((d_now == 0) | ~good.any(axis=1), DONE, move).astype(np.int64)


__all__ = ["NUM_MOVES", "OracleAgent", "Policy", "RandomAgent"]
