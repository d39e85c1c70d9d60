"""Object graph reasoning: COGR (Eqs. 2-5) and the commonsense-free GAL.

Both take node features ``(B, N, D)`` (see :mod:`cogrnav.perception.node_features`) and a node mask
``(B, N)`` and return graph features ``(B, N, graph_dim)``. The graph is fully connected over the
valid nodes (self-loops included); empty slots neither give nor receive attention and their output
rows are zero. A sample with no valid node at all (common: nothing detected) yields an all-zero
graph, never NaN.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cogrnav.models.init import RELU_GAIN, orthogonal_init


def masked_softmax(logits: Tensor, mask: Tensor, dim: int = -1) -> Tensor:
    """Softmax over ``dim`` restricted to ``mask``; fully masked rows come out all-zero.

    Args:
        logits: any shape.
        mask: bool, broadcastable to ``logits``; True = may receive weight.

    Masked entries get exactly 0 weight. Filling with the dtype's finite minimum (not ``-inf``)
    keeps fully masked rows finite (uniform before the final multiply, zero after), so neither the
    forward nor the backward pass produces NaN.
    """
    # bf16/fp16 logits are softmaxed in float32: besides the precision, torch's CPU softmax is
    # ~3x slower in bf16 than in float32 on these rows of ~22 (benchmarks/bench_kernels.py).
    # The mask broadcasts instead of being expanded: no logits-sized bool temporaries.
    x = logits.float() if logits.dtype in (torch.bfloat16, torch.float16) else logits
    filled = x.masked_fill(~mask, torch.finfo(x.dtype).min)
    return (torch.softmax(filled, dim=dim) * mask).to(logits.dtype)


def project_to_hyperplane(v: Tensor, w: Tensor) -> Tensor:
    """Eqs. (2)-(3): ``v - (w^T v) w``, the projection onto the hyperplane with unit normal ``w``.

    Args:
        v: ``(B, N, D)`` node features.
        w: ``(B, D)`` unit normals (one hyperplane per sample, from that sample's target).

    Returns:
        ``(B, N, D)``, orthogonal to ``w`` row by row.
    """
    coef = torch.einsum("bnd,bd->bn", v, w)  # (B, N) = w^T v_i
    return v - coef.unsqueeze(-1) * w.unsqueeze(1)


class CooccurrenceNormal(nn.Module):
    """``w(m_p)``: the unit normal of the target's hyperplane from its co-occurrence embedding.

    The paper does not say how ``w_{m_p}`` is obtained from ``m_p`` (a row of M over the ``C``
    object categories, not in the node feature space). Like TransH's relation-specific normal,
    we learn it: a linear map ``R^C -> R^D`` followed by L2 normalisation, so targets with similar
    co-occurrence rows get similar hyperplanes and a change of ``m_p`` moves the hyperplane.
    """

    def __init__(self, num_categories: int, node_dim: int) -> None:
        super().__init__()
        self.linear = orthogonal_init(nn.Linear(num_categories, node_dim))

    def forward(self, m_p: Tensor) -> Tensor:
        """``(B, C)`` co-occurrence embeddings -> ``(B, D)`` unit normals."""
        return F.normalize(self.linear(m_p), dim=-1, eps=1e-6)


class GraphAttentionLayer(nn.Module):
    """One graph attention layer, Eq. (5), with a residual connection.

    ``v_i^{(l+1)} = ReLU(sum_j alpha(i, j) W^{(l)} v_j^{(l)}) + S^{(l)} v_i^{(l)}``, where ``S`` is
    the identity when the widths match and a linear projection otherwise (the first layer maps
    the ``D``-wide node features to ``graph_dim``), as in ResNet's projection shortcut. The paper
    states that residual connections are added but not where; we add them after the ReLU so the
    aggregation stays exactly Eq. (5).
    """

    def __init__(self, in_dim: int, out_dim: int, dropout: float = 0.0) -> None:
        super().__init__()
        # W^{(l)}, followed by the ReLU of Eq. (5).
        self.weight = orthogonal_init(nn.Linear(in_dim, out_dim, bias=False), RELU_GAIN)
        self.shortcut: nn.Module = (
            nn.Identity()
            if in_dim == out_dim
            else orthogonal_init(nn.Linear(in_dim, out_dim, bias=False))
        )
        self.dropout = nn.Dropout(dropout)

    def forward(self, h: Tensor, adjacency: Tensor, node_mask: Tensor) -> Tensor:
        """``h (B, N, in)``, ``adjacency (B, N, N)`` rows = receivers, ``node_mask (B, N)`` bool
        -> ``(B, N, out)`` with empty nodes zeroed."""
        messages = torch.bmm(adjacency, self.weight(h))  # (B, N, out) = sum_j alpha_ij W v_j
        out = F.relu(messages) + self.shortcut(h)
        return self.dropout(out) * node_mask.unsqueeze(-1).to(out.dtype)


class GraphReasoner(nn.Module):
    """Graph attention over the detected objects; base of :class:`GAL` and :class:`COGR`.

    The adjacency (Eq. 4) is computed once from the input node features (after the projection
    for COGR) and shared by all layers, as in the paper where ``alpha_{m_p}(i, j)`` carries no
    layer index. The first layer aggregates those same (projected) features.
    """

    commonsense: bool = False

    def __init__(
        self,
        node_dim: int,
        graph_dim: int = 64,
        num_layers: int = 2,
        dropout: float = 0.0,
        learned_qk: bool = True,
    ) -> None:
        super().__init__()
        self.node_dim = node_dim
        self.graph_dim = graph_dim
        self.query: nn.Module | None = None
        self.key: nn.Module | None = None
        if learned_qk:
            self.query = orthogonal_init(nn.Linear(node_dim, graph_dim, bias=False))
            self.key = orthogonal_init(nn.Linear(node_dim, graph_dim, bias=False))
        dims = [node_dim] + [graph_dim] * num_layers
        self.layers = nn.ModuleList(
            GraphAttentionLayer(i, o, dropout) for i, o in zip(dims[:-1], dims[1:], strict=True)
        )

    def relation_features(self, nodes: Tensor, m_p: Tensor | None) -> Tensor:
        """Features the relations are computed on: the nodes themselves for GAL."""
        return nodes

    def adjacency(self, feats: Tensor, node_mask: Tensor) -> Tensor:
        """Eq. (4): ``softmax(q_i . k_j^T / sqrt(d))`` over valid nodes.

        With ``learned_qk`` (default) ``q = W_q v``, ``k = W_k v`` and ``d = graph_dim``; without,
        ``q = k = v`` and ``d = d_v`` (Eq. 4 verbatim).

        Args:
            feats: ``(B, N, D)`` relation features (projected for COGR).
            node_mask: ``(B, N)`` bool.

        Returns:
            ``(B, N, N)``: each valid row sums to 1 over the valid columns; rows and columns of
            empty nodes are zero.
        """
        if self.query is not None and self.key is not None:
            q, k = self.query(feats), self.key(feats)
        else:
            q = k = feats
        logits = torch.bmm(q, k.transpose(1, 2)) / math.sqrt(q.shape[-1])  # (B, N, N)
        pair = node_mask.unsqueeze(2) & node_mask.unsqueeze(1)  # receiver i valid and giver j valid
        return masked_softmax(logits, pair, dim=-1)

    def forward(
        self, nodes: Tensor, node_mask: Tensor, m_p: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Graph features.

        Args:
            nodes: ``(B, N, D)`` node features (zero rows for empty slots).
            node_mask: ``(B, N)`` bool or {0, 1}.
            m_p: ``(B, C)`` co-occurrence embedding of each sample's target (ignored by GAL).

        Returns:
            ``graph (B, N, graph_dim)`` (zero rows for empty slots) and the adjacency ``(B, N, N)``.
        """
        mask = node_mask.to(torch.bool)
        h = self.relation_features(nodes, m_p)  # (B, N, D)
        adj = self.adjacency(h, mask)
        for layer in self.layers:
            h = layer(h, adj, mask)
        return h, adj


class GAL(GraphReasoner):
    """Commonsense-free graph attention layers (Table II row 1, the PR teacher).

    Same layers as COGR with the attention on the unprojected node features.
    """

    commonsense = False


class COGR(GraphReasoner):
    """Commonsense-guided object graph reasoning, Eqs. (2)-(5).

    The node features are projected onto the hyperplane whose normal ``w(m_p)`` comes from the
    target's co-occurrence embedding (Eqs. 2-3); the adjacency is the scaled dot-product attention
    of the projected features (Eq. 4); graph attention layers aggregate them (Eq. 5).
    """

    commonsense = True

    def __init__(
        self,
        node_dim: int,
        num_categories: int,
        graph_dim: int = 64,
        num_layers: int = 2,
        dropout: float = 0.0,
        learned_qk: bool = True,
    ) -> None:
        super().__init__(node_dim, graph_dim, num_layers, dropout, learned_qk)
        self.normal = CooccurrenceNormal(num_categories, node_dim)

    def relation_features(self, nodes: Tensor, m_p: Tensor | None) -> Tensor:
        """Eqs. (2)-(3): ``v_{i;m_p} = v_i - (w_{m_p}^T v_i) w_{m_p}``; empty rows stay zero."""
        if m_p is None:
            raise ValueError("COGR needs m_p (B, C), the prior rows of the batch's targets")
        return project_to_hyperplane(nodes, self.normal(m_p))
