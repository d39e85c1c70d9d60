"""Build the agent of a run from its config and dataset, and rebuild it from a checkpoint.

The network needs three tensors besides its config: the prior M (T, C) aligned to the family,
the GloVe vectors of the categories (C, g) and the target -> category map (T,). They become model
buffers, so a checkpoint's state dict restores them; :func:`agent_from_build` therefore only needs
their *shapes* (stored in the checkpoint's ``model_build``) to rebuild an empty model first.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cogrnav.categories import Family
from cogrnav.models import Agent, ModelConfig, build_agent
from cogrnav.train.config import TrainConfig


def model_config_for(cfg: TrainConfig, variant: str | None = None) -> ModelConfig:
    """``ModelConfig.preset(variant)`` with the run's size overrides."""
    over: dict[str, Any] = {}
    if cfg.hidden_dim is not None:
        over["hidden_dim"] = cfg.hidden_dim
    if cfg.state_dim is not None:
        over["state_dim"] = cfg.state_dim
    if cfg.target_embed_dim is not None:
        over["target_embed_dim"] = cfg.target_embed_dim
    return ModelConfig.preset(variant or cfg.variant, **over)


def load_family_prior(
    prior: Path | None, family: Family, needed: bool
) -> tuple[np.ndarray, dict[str, Any]]:
    """The prior matrix aligned to ``family`` (T, C) and its provenance.

    A commonsense-free variant without a prior file gets zeros (the model stores but never reads
    it); a COGR variant without one is an error naming the fix.
    """
    if prior is None:
        if needed:
            raise ValueError(
                "TrainConfig.prior: the COGR variants need a prior file; build one with "
                "`cogrnav commonsense --family ... --out FILE` and pass --prior FILE"
            )
        return np.zeros((len(family.targets), len(family.categories)), np.float32), {
            "source": "none"
        }
    from cogrnav.commonsense.prior import load_prior

    p = load_prior(prior)
    prov = dict(p.provenance)
    prov.setdefault("label", p.label)
    prov["file"] = str(prior)
    return p.aligned(family), prov


def build_for_family(
    mcfg: ModelConfig, family: Family, prior_matrix: np.ndarray
) -> tuple[Agent, dict[str, Any]]:
    """The agent plus the ``model_build`` record stored in checkpoints."""
    from cogrnav.perception.glove import category_vectors

    glove = category_vectors(family.categories, mcfg.glove_dim)  # (C, g)
    t2c = np.array([family.categories.index(t) for t in family.targets], dtype=np.int64)  # (T,)
    agent = build_agent(
        mcfg, torch.from_numpy(prior_matrix), torch.from_numpy(glove), torch.from_numpy(t2c)
    )
    build = {
        "model_config": mcfg.to_dict(),
        "family": family.name,
        "num_targets": len(family.targets),
        "num_categories": len(family.categories),
        "glove_dim": int(glove.shape[1]),
    }
    return agent, build


def agent_from_build(
    build: dict[str, Any], state_dict: dict[str, torch.Tensor] | None = None
) -> Agent:
    """Rebuild an agent from a checkpoint's ``model_build`` (and load ``state_dict`` into it)."""
    mcfg = ModelConfig.from_dict(dict(build["model_config"]))
    t, c, g = int(build["num_targets"]), int(build["num_categories"]), int(build["glove_dim"])
    agent = build_agent(
        mcfg, torch.zeros(t, c), torch.zeros(c, g), torch.zeros(t, dtype=torch.long)
    )
    if state_dict is not None:
        agent.load_state_dict(state_dict)
    return agent


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when available, else CPU; other names as given (checked)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"TrainConfig.device={name!r} but CUDA is not available; use --device cpu")
    return dev


def replace(cfg: TrainConfig, **kw: Any) -> TrainConfig:
    """``dataclasses.replace`` typed for TrainConfig."""
    return dataclasses.replace(cfg, **kw)
