"""ObjectNav on the offline dataset: task rules, episode lists, single and batched envs."""

from cogrnav.envs.core import EVAL_MAX_STEPS, EnvConfig
from cogrnav.envs.episodes import (
    Episode,
    load_episode_list,
    make_episode_list,
    write_episode_lists,
)
from cogrnav.envs.objectnav import ObjectNavEnv, make_env
from cogrnav.envs.registration import OBJECTNAV_ID, register_envs
from cogrnav.envs.vector import BatchedObjectNav

register_envs()  # gymnasium.make("cogrnav/ObjectNav-v0", data=ROOT)

__all__ = [
    "EVAL_MAX_STEPS",
    "OBJECTNAV_ID",
    "BatchedObjectNav",
    "EnvConfig",
    "Episode",
    "ObjectNavEnv",
    "load_episode_list",
    "make_env",
    "make_episode_list",
    "write_episode_lists",
]
