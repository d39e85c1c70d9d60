"""State representations: visual + graph features -> one state vector for the LSTM.

* :class:`DetectionSlots` + :class:`DetectionConcatFusion` -- Table I row 1, the ``baseline``
  "following [11] (DOA), [17]": the lineage's per-slot detection features through a fully
  connected layer (no graph attention), laid out as ``N`` extra 7 x 7 channels beside the image
  embedding, as in the public VTNet / DOA code (docs/paper-mapping.md, interpretation 11).
* :class:`ConcatFusion` -- ``gal_concat`` and Table I row 2 (``cogr``): graph-attention features
  flattened and concatenated with the flattened visual features.
* :class:`TVDFusion` -- Table I rows 3-4: the TVD output (Eq. 6), flattened as in VTNet.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cogrnav.models.init import RELU_GAIN, orthogonal_init, pointwise
from cogrnav.models.tvd import TransformerVisualDecoder


class ConcatFusion(nn.Module):
    """Baseline fusion: ``ReLU(Linear([flatten(ReLU(conv1x1(I))) | flatten(G)]))``.

    The visual branch is the lineage's pointwise convolution 512 -> ``visual_dim`` on the
    ResNet-18 map, flattened (7*7*64 = 3136). The graph features are flattened over the slots
    (``N * graph_dim``): in the 22cls layout slot ``c`` is always category ``c``, so position in
    the flattened vector identifies the object and empty slots contribute zeros, which a mean-pool
    would lose.
    """

    def __init__(
        self,
        num_slots: int,
        graph_dim: int,
        state_dim: int,
        visual_channels: int = 512,
        visual_dim: int = 64,
        grid: tuple[int, int] = (7, 7),
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.pointwise = orthogonal_init(
            nn.Conv2d(visual_channels, visual_dim, kernel_size=1), RELU_GAIN
        )
        in_dim = visual_dim * grid[0] * grid[1] + num_slots * graph_dim
        self.linear = orthogonal_init(nn.Linear(in_dim, state_dim), RELU_GAIN)
        self.dropout = nn.Dropout(dropout)

    def forward(self, visual: Tensor, graph: Tensor, graph_mask: Tensor) -> Tensor:
        """``visual (B, 512, 7, 7)``, ``graph (B, N, G)`` (zero rows when empty), ``graph_mask``
        (unused: empty rows are already zero) -> ``(B, state_dim)``."""
        # Channel-major flatten (c * 49 + p), the layout the linear layer's weights were made for.
        vis = F.relu(pointwise(self.pointwise, visual)).transpose(1, 2).flatten(1)  # (B, 3136)
        x = torch.cat([vis, graph.flatten(1)], dim=-1)  # (B, 3136 + N*G)
        return self.dropout(F.relu(self.linear(x)))


class TVDFusion(nn.Module):
    """TVD (Eq. 6) then ``ReLU(Linear(flatten(TVD(I, G))))``.

    The paper does not say how the ``49 x 64`` TVD output becomes the LSTM input; we flatten it
    and apply a linear layer, as VTNet does with its decoder output (keeps the spatial layout).
    """

    def __init__(
        self,
        graph_dim: int,
        state_dim: int,
        visual_channels: int = 512,
        visual_dim: int = 64,
        heads: int = 4,
        grid: tuple[int, int] = (7, 7),
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.tvd = TransformerVisualDecoder(
            visual_channels, visual_dim, graph_dim, heads, dropout, grid
        )
        self.linear = orthogonal_init(
            nn.Linear(visual_dim * grid[0] * grid[1], state_dim), RELU_GAIN
        )
        self.dropout = nn.Dropout(dropout)

    def forward(self, visual: Tensor, graph: Tensor, graph_mask: Tensor) -> Tensor:
        """``visual (B, 512, 7, 7)``, ``graph (B, N, G)``, ``graph_mask (B, N)`` -> ``(B, state_dim)``."""
        decoded = self.tvd(visual, graph, graph_mask)  # (B, 49, visual_dim)
        return self.dropout(F.relu(self.linear(decoded.flatten(1))))


LINEAGE_SLOT_DIM = 263
"""Per-slot input of the lineage's baseline with DETR detections: decoder feature (256) | box (4)
| score (1) | label (1) | target indicator (1) -- the node features without the GloVe column."""


class DetectionSlots(nn.Module):
    """The lineage baseline's object features: ``ReLU(Linear(263 -> 49))`` per detection slot.

    No attention, no message passing: each slot is mapped on its own (empty slots give zeros).
    It takes the agent's node features (``feature | box | score | label | GloVe | target``) and
    drops the GloVe columns, so its input is the lineage's 263 numbers per slot. Returns
    ``(slots (B, N, 49), adjacency)`` like a graph reasoner; the adjacency is all zero (no edges).
    """

    commonsense: bool = False

    def __init__(self, node_dim: int, glove_dim: int, slot_dim: int = 49) -> None:
        super().__init__()
        self.glove_dim = glove_dim
        self.in_dim = node_dim - glove_dim
        self.fc = orthogonal_init(nn.Linear(self.in_dim, slot_dim), RELU_GAIN)

    def forward(
        self, nodes: Tensor, mask: Tensor, m_p: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """``nodes (B, N, node_dim)``, ``mask (B, N)`` -> ``(B, N, slot_dim)``, ``(B, N, N)``."""
        g0 = nodes.shape[-1] - self.glove_dim - 1  # first GloVe column (before the target flag)
        x = torch.cat([nodes[..., :g0], nodes[..., g0 + self.glove_dim :]], dim=-1)
        keep = mask.to(dtype=x.dtype).unsqueeze(-1)  # (B, N, 1)
        slots = F.relu(self.fc(x)) * keep  # (B, N, slot_dim)
        n = nodes.shape[1]
        return slots, nodes.new_zeros(nodes.shape[0], n, n)


class DetectionConcatFusion(nn.Module):
    """Baseline state: ``ReLU(Linear(flatten(ReLU(pw([ReLU(conv1x1(I)) | slots as N x 7 x 7])))))``.

    As in the lineage (VTNet's ``BaseModel``, which DOA builds on): the image embedding
    ``ReLU(conv1x1 512 -> 64)`` and the ``N`` per-slot 49-d detection features reshaped to
    ``N`` channels of 7 x 7 are concatenated along the channels, a pointwise convolution
    ``64 + N -> 64`` + ReLU mixes them, and the result is flattened (3136). The lineage also tiles
    a 10-d action embedding into the pointwise input and feeds the 3136 numbers straight into the
    LSTM; here, as for every variant, the previous action enters the LSTM through the agent's
    action embedding and a ``Linear(3136, state_dim)`` + ReLU gives the common state width.
    """

    def __init__(
        self,
        num_slots: int,
        state_dim: int,
        visual_channels: int = 512,
        visual_dim: int = 64,
        grid: tuple[int, int] = (7, 7),
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.grid = grid
        self.conv = orthogonal_init(
            nn.Conv2d(visual_channels, visual_dim, kernel_size=1), RELU_GAIN
        )
        self.pointwise = orthogonal_init(
            nn.Conv2d(visual_dim + num_slots, visual_dim, kernel_size=1), RELU_GAIN
        )
        self.linear = orthogonal_init(
            nn.Linear(visual_dim * grid[0] * grid[1], state_dim), RELU_GAIN
        )
        self.dropout = nn.Dropout(dropout)

    def forward(self, visual: Tensor, slots: Tensor, graph_mask: Tensor) -> Tensor:
        """``visual (B, 512, 7, 7)``, ``slots (B, N, 49)`` (zero rows when empty), ``graph_mask``
        (unused) -> ``(B, state_dim)``."""
        # Channels-last throughout (pixels x channels), so both 1x1 convolutions are single
        # GEMMs (cogrnav.models.init.pointwise); the same arithmetic as the NCHW convolutions.
        image = self.dropout(F.relu(pointwise(self.conv, visual)))  # (B, 49, 64)
        objects = slots.transpose(1, 2).to(image.dtype)  # (B, 49, N): slot n's 7x7 grid
        mix = self.pointwise.weight.view(self.pointwise.out_channels, -1)  # (64, 64 + N)
        x = F.relu(F.linear(torch.cat([image, objects], dim=-1), mix, self.pointwise.bias))
        # Channel-major flatten (c * 49 + p), the layout of the NCHW model the lineage flattens.
        return self.dropout(F.relu(self.linear(self.dropout(x).transpose(1, 2).flatten(1))))
