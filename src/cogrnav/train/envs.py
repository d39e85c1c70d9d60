"""The trainers' only point of contact with ``cogrnav.envs``: construction and resumable state.

Keeping it in one file means the trainers read the same whatever the env internals are.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cogrnav.envs.core import EnvConfig
from cogrnav.offline.reader import OfflineDataset
from cogrnav.train.checkpoint import from_json_state, json_state
from cogrnav.train.config import TrainConfig


def open_dataset(root: Path) -> OfflineDataset:
    root = Path(root)
    if not (root / "dataset.json").is_file() and not root.is_dir():
        raise FileNotFoundError(
            f"TrainConfig.data={root}: no such dataset folder (bake one with `cogrnav bake`)"
        )
    return OfflineDataset(root)


def env_config(cfg: TrainConfig, family: str | None = None) -> EnvConfig:
    """Training task settings: the run's split and training cap (``max_episode_steps``; None =
    the family's, ``TRAIN_MAX_STEPS``: 30 for AI2-Thor rooms as in the lineage)."""
    cap = cfg.resolved_for(family or "ithor").max_episode_steps
    return EnvConfig(split=cfg.split, max_steps=int(cap or 30))


def make_vector_env(
    dataset: OfflineDataset, cfg: TrainConfig, num_envs: int, observations: str = "indices"
) -> Any:
    """``BatchedObjectNav`` with ``num_envs`` envs (same-step autoreset; seeded by ``reset``).

    ``observations="indices"`` (the trainers' default): the env returns view indices and the
    features come from a resident :func:`feature_store`."""
    import dataclasses

    from cogrnav.envs.vector import BatchedObjectNav

    ecfg = dataclasses.replace(
        env_config(cfg, dataset.family.name),
        observations=observations,  # type: ignore[arg-type]
        fast_episodes=bool(getattr(cfg, "fast_episodes", False)),
    )
    return BatchedObjectNav(dataset, num_envs, ecfg)


def feature_store(env: Any, device: Any, dtype: str = "float16", progress: bool = False) -> Any:
    """The resident :class:`~cogrnav.envs.features.FeatureStore` of a batched env's scenes
    (reused across this process's training runs on the same split: ``training_store``)."""
    from cogrnav.envs.features import training_store

    return training_store(env, dtype=dtype, device=device, progress=progress)  # type: ignore[arg-type]


def make_single_env(dataset: OfflineDataset, cfg: TrainConfig) -> Any:
    """``ObjectNavEnv`` for an A3C worker (seeded by its first ``reset``)."""
    from cogrnav.envs.objectnav import ObjectNavEnv

    return ObjectNavEnv(dataset, env_config(cfg, dataset.family.name))


def finished_episodes(infos: Any) -> list[dict[str, Any]]:
    """Per-episode records of the episodes that ended in this vector step."""
    if isinstance(infos, dict):
        return list(infos.get("episodes", []) or [])
    return []


def finished_stats(infos: Any) -> dict[str, Any] | None:
    """The ``fast_episodes`` env's finished episodes as arrays (None for a record-dict env)."""
    if isinstance(infos, dict):
        stats: dict[str, Any] | None = infos.get("episode_stats")
        return stats
    return None


def episode_record(info: dict[str, Any], obs: Any) -> dict[str, Any]:
    """The single env's final info is the record (DESIGN §3)."""
    return dict(info)


def batch1(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Single-env observation -> batch of one (1, ...)."""
    return {k: np.asarray(v)[None] for k, v in obs.items()}


# BatchedObjectNav's per-slot arrays and counters that define where every in-flight episode is.
_SLOT_ARRAYS = (
    "sid",
    "view",
    "start",
    "target",
    "prev_action",
    "length",
    "ret",
    "episode_id",
    "active",
    "actions",
)
_COUNTERS = ("_next_episode", "_finished")


def env_state(env: Any) -> str:
    """JSON of the vector env's resumable state: sampler RNG and every in-flight episode.

    Uses ``env.state_dict()`` when the env provides one; otherwise reads BatchedObjectNav's
    per-slot arrays, episode counters and the sampler's bit-generator state.
    """
    if hasattr(env, "state_dict"):
        return json_state({"kind": "state_dict", "state": _jsonable(env.state_dict())})
    missing = [a for a in (*_SLOT_ARRAYS, *_COUNTERS, "_rng") if not hasattr(env, a)]
    if missing:
        raise TypeError(f"{type(env).__name__}: cannot snapshot for resume, missing {missing}")
    return json_state(
        {
            "kind": "slots",
            "arrays": {a: getattr(env, a).tolist() for a in _SLOT_ARRAYS},
            "dtypes": {a: str(getattr(env, a).dtype) for a in _SLOT_ARRAYS},
            "counters": {c: int(getattr(env, c)) for c in _COUNTERS},
            "rng": _jsonable(env._rng.bit_generator.state),
            "scenes": list(env.scene_names),
        }
    )


def load_env_state(env: Any, state: str) -> None:
    """Inverse of :func:`env_state` (the env must have been built with the same scenes)."""
    d = from_json_state(state)
    if d["kind"] == "state_dict":
        env.load_state_dict(d["state"])
        return
    if list(d["scenes"]) != list(env.scene_names):
        raise ValueError(
            f"resume: the checkpoint's env had scenes {d['scenes'][:5]}..., this one has "
            f"{list(env.scene_names)[:5]}...; resume with the same dataset and split"
        )
    for a in _SLOT_ARRAYS:
        setattr(env, a, np.asarray(d["arrays"][a], dtype=d["dtypes"][a]))
    for c in _COUNTERS:
        setattr(env, c, int(d["counters"][c]))
    rng = np.random.default_rng()
    rng.bit_generator.state = d["rng"]
    env._rng = rng


def close_env(env: Any) -> None:
    close = getattr(env, "close", None)
    if callable(close):
        close()


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x
