"""The navigation agent (paper Fig. 2): graph reasoning -> fusion -> LSTM -> actor / critic.

Per step the agent consumes the env's observation batch (see ``docs/contracts.md``)::

    visual          (B, 512, 7, 7) f32   ResNet-18 map
    det_features    (B, C, 256)    f32   slot c = best detection of category c
    det_boxes       (B, C, 4)      f32   xyxy / image size
    det_scores      (B, C)         f32
    det_mask        (B, C)         f32   1 = slot holds a detection
    target          (B,)           i64   index into family.targets (row of the prior M)
    target_category (B,)           i64   index into family.categories
    prev_action     (B,)           i64   0-5, 6 = none (episode start)

and returns ``logits (B, 6)``, ``value (B,)`` and the new LSTM state ``(h, c)``, each ``(B, H)``.

Recurrent state and episode boundaries: the agent never resets its state by itself. After a step
whose episode ended (``done``), the caller must zero that environment's state before the next
step, ``hidden = reset_hidden(hidden, done)`` (i.e. multiply by ``1 - done``); the env's
``prev_action == 6`` on the first observation of an episode then tells the LSTM it is a start.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor, nn

from cogrnav.models.config import ModelConfig
from cogrnav.models.fusion import (
    ConcatFusion,
    DetectionConcatFusion,
    DetectionSlots,
    TVDFusion,
)
from cogrnav.models.graph import COGR, GAL, GraphReasoner
from cogrnav.models.init import orthogonal_init
from cogrnav.perception.node_features import build_node_features, node_feature_dim

Hidden = tuple[Tensor, Tensor]
"""LSTM state ``(h, c)``, each ``(B, hidden_dim)``."""

OBS_KEYS: tuple[str, ...] = (
    "visual",
    "det_features",
    "det_boxes",
    "det_scores",
    "det_mask",
    "target",
    "target_category",
    "prev_action",
)


TARGET_DETECTION_DIM = 6  # valid flag, box (4), score of the target category's detection slot


def reset_hidden(hidden: Hidden, done: Tensor) -> Hidden:
    """Zero the recurrent state of the environments whose episode just ended.

    Args:
        hidden: ``(h, c)``, each ``(B, H)``.
        done: ``(B,)`` bool or {0, 1}: 1 where the previous step ended an episode, so the next
            observation starts a new one.

    Returns:
        ``(h * (1 - done), c * (1 - done))`` (out of place, so autograd through earlier steps of
        a rollout stays valid).
    """
    h, c = hidden
    keep = 1.0 - done.to(device=h.device, dtype=h.dtype).unsqueeze(-1)  # (B, 1)
    return h * keep, c * keep


class Agent(nn.Module):
    """LSTM actor-critic over a graph (GAL or COGR) and a fusion (concatenation or TVD).

    Build it with :func:`build_agent`. Buffers saved in checkpoints: ``prior (T, C)`` (the
    co-occurrence matrix M, Eq. 1), ``glove (C, g)`` and ``target_to_category (T,)``.
    """

    prior: Tensor
    glove: Tensor
    target_to_category: Tensor

    def __init__(
        self, cfg: ModelConfig, prior: Tensor, glove: Tensor, target_to_category: Tensor
    ) -> None:
        super().__init__()
        self.cfg = cfg
        num_targets, num_categories = prior.shape
        self.num_targets = int(num_targets)
        self.num_categories = int(num_categories)
        self.register_buffer("prior", prior.detach().to(torch.float32).clone())
        self.register_buffer("glove", glove.detach().to(torch.float32).clone())
        self.register_buffer(
            "target_to_category", target_to_category.detach().to(torch.long).clone()
        )

        self.node_dim = node_feature_dim(cfg.glove_dim, cfg.det_feature_dim)
        self.graph: GraphReasoner | DetectionSlots
        if cfg.variant == "baseline":  # Table I row 1: per-slot FC, no graph attention
            self.graph = DetectionSlots(self.node_dim, cfg.glove_dim)
        elif cfg.uses_commonsense:
            self.graph = COGR(
                self.node_dim,
                self.num_categories,
                cfg.graph_dim,
                cfg.gal_layers,
                cfg.dropout,
                cfg.learned_qk,
            )
        else:
            self.graph = GAL(
                self.node_dim, cfg.graph_dim, cfg.gal_layers, cfg.dropout, cfg.learned_qk
            )

        self.fusion: nn.Module
        if cfg.variant == "baseline":
            self.fusion = DetectionConcatFusion(
                self.num_categories,
                cfg.state_dim,
                cfg.visual_channels,
                cfg.visual_dim,
                dropout=cfg.dropout,
            )
        elif cfg.uses_tvd:
            self.fusion = TVDFusion(
                cfg.graph_dim,
                cfg.state_dim,
                cfg.visual_channels,
                cfg.visual_dim,
                cfg.tvd_heads,
                dropout=cfg.dropout,
            )
        else:
            self.fusion = ConcatFusion(
                self.num_categories,
                cfg.graph_dim,
                cfg.state_dim,
                cfg.visual_channels,
                cfg.visual_dim,
                dropout=cfg.dropout,
            )

        # Keeps the LSTM's gates out of saturation whatever scale the graph / TVD features drift to.
        self.state_norm: nn.Module = (
            nn.LayerNorm(cfg.state_dim) if cfg.state_norm else nn.Identity()
        )
        # num_actions + 1 entries: the extra index is "no previous action" (episode start).
        self.action_embed = nn.Embedding(cfg.num_actions + 1, cfg.action_embed_dim)
        self.target_embed: nn.Embedding | None = None
        lstm_in = cfg.state_dim + cfg.action_embed_dim
        if cfg.target_embed_dim > 0:
            self.target_embed = nn.Embedding(self.num_targets, cfg.target_embed_dim)
            lstm_in += cfg.target_embed_dim
        if cfg.target_detection:
            lstm_in += TARGET_DETECTION_DIM
        self.lstm = nn.LSTMCell(lstm_in, cfg.hidden_dim)
        self.actor = nn.Linear(cfg.hidden_dim, cfg.num_actions)
        self.critic = nn.Linear(cfg.hidden_dim, 1)
        self._init_heads()

    def _init_heads(self) -> None:
        # Small actor weights give a near-uniform initial policy (maximal entropy at the start of
        # RL, as in CleanRL's / SAVN's actor init); unit-scale critic; orthogonal LSTM weights and
        # zero biases (see cogrnav.models.init for why not PyTorch's defaults).
        orthogonal_init(self.actor, gain=0.01)
        orthogonal_init(self.critic, gain=1.0)
        nn.init.orthogonal_(self.lstm.weight_ih)
        nn.init.orthogonal_(self.lstm.weight_hh)
        nn.init.zeros_(self.lstm.bias_ih)
        nn.init.zeros_(self.lstm.bias_hh)

    # -- pieces (public so that trainers, tests and figures can look inside) ---------------------

    def node_features(self, obs: Mapping[str, Tensor]) -> Tensor:
        """Node features ``(B, C, node_dim)`` of an observation batch."""
        return build_node_features(
            obs["det_features"],
            obs["det_boxes"],
            obs["det_scores"],
            obs["det_mask"],
            self.glove,
            obs["target_category"],
        )

    def target_detection(self, obs: Mapping[str, Tensor]) -> Tensor:
        """The target category's slot: ``(B, 6)`` = valid flag, normalised box (4), score."""
        idx = obs["target_category"].long()
        rows = torch.arange(idx.shape[0], device=idx.device)
        mask = obs["det_mask"][rows, idx].unsqueeze(-1)  # (B, 1)
        box = obs["det_boxes"][rows, idx] * mask  # (B, 4)
        score = obs["det_scores"][rows, idx].unsqueeze(-1) * mask  # (B, 1)
        return torch.cat([mask, box, score], dim=-1)

    def cooccurrence(self, target: Tensor) -> Tensor:
        """``m_p = M[target]``: ``(B,)`` target indices -> ``(B, C)`` prior rows."""
        return self.prior[target]

    def graph_features(self, obs: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Graph features ``(B, C, graph_dim)`` and adjacency ``(B, C, C)``."""
        m_p = self.cooccurrence(obs["target"]) if self.graph.commonsense else None
        return self.graph(self.node_features(obs), obs["det_mask"], m_p)

    def state(self, obs: Mapping[str, Tensor]) -> Tensor:
        """Fused state representation ``(B, state_dim)`` (the LSTM's input before the embeddings)."""
        graph, _ = self.graph_features(obs)
        return self.fusion(obs["visual"], graph, obs["det_mask"].to(torch.bool))

    # -- step ------------------------------------------------------------------------------------

    def initial_state(self, batch_size: int, device: torch.device | str | None = None) -> Hidden:
        """Zero LSTM state ``(h, c)``, each ``(batch_size, hidden_dim)``."""
        dev = self.prior.device if device is None else torch.device(device)
        h = torch.zeros(batch_size, self.cfg.hidden_dim, device=dev)
        return h, torch.zeros_like(h)

    def forward(self, obs: Mapping[str, Tensor], hidden: Hidden) -> tuple[Tensor, Tensor, Hidden]:
        """One step for ``B`` environments.

        Args:
            obs: the observation batch (module docstring); missing keys raise a KeyError naming
                the key.
            hidden: ``(h, c)``, each ``(B, hidden_dim)``; zero it on episode boundaries with
                :func:`reset_hidden`.

        Returns:
            ``logits (B, num_actions)``, ``value (B,)``, ``(h, c)``.
        """
        missing = [k for k in OBS_KEYS if k not in obs]
        if missing:
            raise KeyError(f"Agent.forward: observation is missing {missing}; expected {OBS_KEYS}")
        det = self.target_detection(obs) if self.cfg.target_detection else None
        return self._recurrent_step(self.state_norm(self.state(obs)), det, obs, hidden)

    def view_target_features(self, obs: Mapping[str, Tensor]) -> Tensor:
        """The part of a step that depends only on the view and the target (graph, fusion, state
        norm, target detection): ``(B, F)``, F = state_dim (+ 6 with ``target_detection``). With
        the weights fixed (evaluation, dropout off) it is a function of (view, target), so an
        evaluator may compute it once per pair (:class:`cogrnav.train.policy.Policy`)."""
        state = self.state_norm(self.state(obs))
        if not self.cfg.target_detection:
            return state
        return torch.cat([state, self.target_detection(obs)], dim=-1)

    def step_from_features(
        self, features: Tensor, obs: Mapping[str, Tensor], hidden: Hidden
    ) -> tuple[Tensor, Tensor, Hidden]:
        """:meth:`forward` from :meth:`view_target_features` ``(B, F)``; reads only
        ``obs["prev_action"]`` and ``obs["target"]``."""
        d = self.cfg.state_dim
        det = features[:, d:] if self.cfg.target_detection else None
        return self._recurrent_step(features[:, :d], det, obs, hidden)

    def _recurrent_step(
        self, state: Tensor, det: Tensor | None, obs: Mapping[str, Tensor], hidden: Hidden
    ) -> tuple[Tensor, Tensor, Hidden]:
        # The LSTM's input order [state, action, target embedding, target detection] is the
        # one every checkpoint was trained with.
        parts = [state, self.action_embed(obs["prev_action"])]
        if self.target_embed is not None:
            parts.append(self.target_embed(obs["target"]))
        if det is not None:
            parts.append(det)
        h, c = self.lstm(torch.cat(parts, dim=-1), hidden)  # (B, H) each
        return self.actor(h), self.critic(h).squeeze(-1), (h, c)


def build_agent(
    cfg: ModelConfig, prior: Tensor, glove: Tensor, target_to_category: Tensor
) -> Agent:
    """Build the agent of ``cfg.variant`` (see :class:`~cogrnav.models.config.ModelConfig`).

    Args:
        cfg: model configuration, e.g. ``ModelConfig.preset("cogr_tvd")``.
        prior: ``(T, C)`` co-occurrence matrix M (Eq. 1), rows = targets, columns = categories,
            aligned to the family's order (``Prior.aligned(family)``). Every variant stores it
            (so checkpoints are interchangeable), only COGR variants read it.
        glove: ``(C, g)`` word vectors of the categories, ``g == cfg.glove_dim``.
        target_to_category: ``(T,)`` label of each target.

    Raises:
        ValueError: when the shapes disagree, naming the argument and the fix.
    """
    prior, glove, target_to_category = (
        torch.as_tensor(prior),
        torch.as_tensor(glove),
        torch.as_tensor(target_to_category),
    )
    if prior.dim() != 2:
        raise ValueError(f"build_agent: prior must be (T, C), got shape {tuple(prior.shape)}")
    t, c = prior.shape
    if tuple(glove.shape) != (c, cfg.glove_dim):
        raise ValueError(
            f"build_agent: glove must be (C={c}, glove_dim={cfg.glove_dim}), got "
            f"{tuple(glove.shape)}; align GloVe to the family's categories or set "
            f"ModelConfig.glove_dim={glove.shape[-1] if glove.dim() == 2 else '?'}"
        )
    if tuple(target_to_category.shape) != (t,):
        raise ValueError(
            f"build_agent: target_to_category must be (T={t},), one label per prior row, got "
            f"{tuple(target_to_category.shape)}"
        )
    if target_to_category.numel() and (
        int(target_to_category.min()) < 0 or int(target_to_category.max()) >= c
    ):
        raise ValueError(
            f"build_agent: target_to_category values must be in [0, {c}), got {target_to_category.tolist()}"
        )
    if not torch.isfinite(prior).all():
        raise ValueError("build_agent: prior contains NaN/inf; rebuild it (cogrnav commonsense)")
    return Agent(cfg, prior, glove, target_to_category)
