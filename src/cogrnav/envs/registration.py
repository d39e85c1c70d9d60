"""Gymnasium registration of the ObjectNav env ids (done on ``import cogrnav.envs``).

``gymnasium.make("cogrnav/ObjectNav-v0", data=ROOT, split="val", render_mode="rgb_array")`` builds
:class:`cogrnav.envs.ObjectNavEnv`; ``gymnasium.make_vec("cogrnav/ObjectNav-v0", num_envs=B,
data=ROOT)`` builds the batched :class:`cogrnav.envs.BatchedObjectNav` (its own vector entry point,
same-step autoreset). Without importing cogrnav first, use gymnasium's module prefix:
``gymnasium.make("cogrnav.envs:cogrnav/ObjectNav-v0", data=ROOT)``. Keywords other than ``data``,
``config`` and ``render_mode`` (``episodes`` for the vector env) are :class:`EnvConfig` fields.
The episode limit is the env's own (``EnvConfig.max_steps``), so no ``TimeLimit`` is added.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

OBJECTNAV_ID = "cogrnav/ObjectNav-v0"
ENV_IDS = (OBJECTNAV_ID,)


def make_vector(
    num_envs: int,
    data: Any = None,
    config: Any = None,
    episodes: Any = None,
    **config_fields: Any,
) -> Any:
    """The vector entry point of ``cogrnav/ObjectNav-v0`` (``gymnasium.make_vec``)."""
    from cogrnav.envs.core import EnvConfig
    from cogrnav.envs.vector import BatchedObjectNav

    if data is None:
        raise TypeError("gymnasium.make_vec('cogrnav/ObjectNav-v0', ...) needs data=DATASET_ROOT")
    config_fields.pop("max_episode_steps", None)  # gymnasium's; the env truncates by itself
    if config is not None and config_fields:
        raise TypeError(
            f"pass either config= or EnvConfig fields, not both ({sorted(config_fields)})"
        )
    cfg = config or EnvConfig(**config_fields)
    return BatchedObjectNav(data, num_envs, cfg, episodes)


def register_envs() -> None:
    """Register :data:`ENV_IDS` with gymnasium (idempotent)."""
    if OBJECTNAV_ID in gym.registry:
        return
    gym.register(
        id=OBJECTNAV_ID,
        entry_point="cogrnav.envs.objectnav:make_env",
        vector_entry_point="cogrnav.envs.registration:make_vector",
        max_episode_steps=None,
        disable_env_checker=False,
    )


__all__ = ["ENV_IDS", "OBJECTNAV_ID", "make_vector", "register_envs"]
