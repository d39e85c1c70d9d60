"""Run a policy over a fixed episode list with the batched env; return per-episode records."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cogrnav.envs.core import EnvConfig
from cogrnav.envs.episodes import Episode, episode_path, load_episode_list, make_episode_list
from cogrnav.envs.objectnav import as_dataset
from cogrnav.envs.vector import BatchedObjectNav
from cogrnav.evaluate.agents import Policy
from cogrnav.offline.reader import OfflineDataset


def evaluate(
    dataset: OfflineDataset | str | Path,
    split: str,
    agent: Policy,
    episodes: Sequence[Episode] | None = None,
    max_steps: int | None = None,
    num_envs: int = 32,
    progress: bool = True,
    config: EnvConfig | None = None,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Evaluate ``agent`` on ``split``; returns one record per episode, sorted by episode id.

    ``episodes`` defaults to ``ROOT/episodes/{split}.jsonl`` if it exists, else the list made by
    ``make_episode_list(dataset, split, seed=seed)`` (same content as the file would have).
    ``max_steps`` overrides every episode cap; by default the evaluation caps apply (100, 200 for
    LivingRoom, 500 for apartments; ``EnvConfig.for_eval``). ``config`` replaces the whole env
    config (e.g. ``obs_features=False`` for datasets without features).
    """
    if num_envs < 1:  # min(0, n) envs would never finish an episode
        raise ValueError(f"evaluate: num_envs must be >= 1, got {num_envs}")
    ds = as_dataset(dataset)
    if episodes is None:
        if episode_path(ds.root, split).exists():
            episodes = load_episode_list(ds.root, split)
        else:
            episodes = make_episode_list(ds, split, seed=seed)
    episodes = list(episodes)
    if not episodes:
        return []
    cfg = config or EnvConfig.for_eval(split)
    if max_steps is not None:
        cfg = dataclasses.replace(cfg, max_steps=int(max_steps), max_steps_per_room={})
    if config is None and getattr(agent, "observations", "full") == "indices":
        # The agent gathers resident features itself (or needs none): no per-step copies.
        cfg = dataclasses.replace(cfg, observations="indices")
    env = BatchedObjectNav(ds, min(num_envs, len(episodes)), cfg, episodes=episodes)
    bind = getattr(agent, "bind", None)
    if callable(bind):
        bind(env)
    obs, info = env.reset()
    first = info["first"]
    records: list[dict[str, Any]] = []
    bar = _progress(len(episodes), progress)
    try:
        while not env.done:
            actions = np.asarray(agent.act(obs, first), dtype=np.int64)
            obs, _, _, _, info = env.step(actions)
            first = info["first"]
            if info["episodes"]:
                records += info["episodes"]
                if bar is not None:
                    bar.update(len(info["episodes"]))
    finally:
        if bar is not None:
            bar.close()
        env.close()
    return sorted(records, key=lambda r: r["id"])


def _progress(total: int, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="episodes", unit="ep", leave=False)
