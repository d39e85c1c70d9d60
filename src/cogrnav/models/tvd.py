"""Transformer-based visual decoder (TVD), paper §III-C, Eq. (6)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from cogrnav.models.init import orthogonal_init, pointwise

# Additive logit for a masked key: half float32's minimum, so adding a logit never overflows to
# -inf (an all-masked row stays finite and uniform; its values are zeroed).
_MASKED = torch.finfo(torch.float32).min / 2


def sinusoidal_2d(channels: int, height: int, width: int, temperature: float = 10000.0) -> Tensor:
    """Fixed 2-D sinusoidal position embedding ``(channels, height, width)``.

    Half of the channels encode the row, half the column (DETR-style): each half holds the
    ``sin`` then the ``cos`` of the position (normalised to ``(0, 2*pi]``) at ``channels / 4``
    geometrically spaced frequencies, as in Vaswani et al.'s 1-D embedding.
    """
    if channels % 4:
        raise ValueError(f"sinusoidal_2d: channels={channels} must be a multiple of 4")
    quarter = channels // 4
    freqs = temperature ** (-torch.arange(quarter, dtype=torch.float32) / quarter)  # (c/4,)
    ys = torch.arange(1, height + 1, dtype=torch.float32) / height * 2 * math.pi  # (H,)
    xs = torch.arange(1, width + 1, dtype=torch.float32) / width * 2 * math.pi  # (W,)
    ay = ys[:, None] * freqs[None]  # (H, c/4)
    ax = xs[:, None] * freqs[None]  # (W, c/4)
    emb_y = torch.cat([ay.sin(), ay.cos()], dim=-1)  # (H, c/2)
    emb_x = torch.cat([ax.sin(), ax.cos()], dim=-1)  # (W, c/2)
    emb = torch.cat(
        [
            emb_y[:, None, :].expand(height, width, -1),
            emb_x[None, :, :].expand(height, width, -1),
        ],
        dim=-1,
    )  # (H, W, c)
    return emb.permute(2, 0, 1).contiguous()


class MaskedMultiheadAttention(nn.Module):
    """Multi-head attention (Vaswani et al.) whose keys may be masked, all-masked rows included.

    ``torch.nn.MultiheadAttention`` returns NaN when every key of a sample is masked, which
    happens whenever nothing is detected; here such a sample attends to nothing and the
    output is the output projection's bias.
    """

    def __init__(self, dim: int, kv_dim: int, heads: int, dropout: float = 0.0) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"MaskedMultiheadAttention: heads={heads} must divide dim={dim}")
        self.heads = heads
        self.head_dim = dim // heads
        self.scale = 1.0 / math.sqrt(self.head_dim)
        self.q = orthogonal_init(nn.Linear(dim, dim))
        self.k = orthogonal_init(nn.Linear(kv_dim, dim))
        self.v = orthogonal_init(nn.Linear(kv_dim, dim))
        self.out = orthogonal_init(nn.Linear(dim, dim))
        self.dropout = nn.Dropout(dropout)

    def forward(self, query: Tensor, memory: Tensor, memory_mask: Tensor) -> Tensor:
        """``query (B, L, dim)``, ``memory (B, N, kv_dim)``, ``memory_mask (B, N)`` bool
        -> ``(B, L, dim)``."""
        b, length, _ = query.shape
        n = memory.shape[1]
        q = self.q(query).view(b, length, self.heads, self.head_dim).transpose(1, 2)  # (B,h,L,d)
        k = self.k(memory).view(b, n, self.heads, self.head_dim).transpose(1, 2)  # (B,h,N,d)
        v = self.v(memory).view(b, n, self.heads, self.head_dim).transpose(1, 2)  # (B,h,N,d)
        # The softmax of masked_softmax, fused for a key-only mask (the profile's largest
        # elementwise cost: logits are B x h x 49 x N): one add of a float32 key bias both scales
        # and masks (and leaves bf16, whose CPU softmax is ~3x slower); zeroing masked values
        # instead of masked weights makes an all-masked sample's context exactly 0, since a
        # partly masked row already gives masked keys exactly 0 weight (exp underflows).
        keep = memory_mask[:, None, :, None]  # (B, 1, N, 1)
        bias = torch.zeros(memory_mask.shape, dtype=torch.float32, device=query.device)
        bias = bias.masked_fill(~memory_mask, _MASKED)[:, None, None, :]  # (B, 1, 1, N)
        logits = q @ k.transpose(-1, -2)  # (B, h, L, N)
        attn = torch.softmax(torch.add(bias, logits, alpha=self.scale), dim=-1).to(v.dtype)
        ctx = self.dropout(attn) @ (v * keep.to(v.dtype))  # (B, h, L, d)
        return self.out(ctx.transpose(1, 2).reshape(b, length, -1))


class TransformerVisualDecoder(nn.Module):
    """Eq. (6): ``TVD(I, G) = LN(FC(c) + c)``, ``c = LN(MHA(I, G) + I)``.

    ``I`` is the ResNet-18 map through a pointwise convolution (512 -> 64) plus a 2-D sinusoidal
    position embedding, flattened to 49 queries; ``G`` are the graph features (keys and values).
    """

    pos: Tensor

    def __init__(
        self,
        visual_channels: int = 512,
        dim: int = 64,
        graph_dim: int = 64,
        heads: int = 4,
        dropout: float = 0.0,
        grid: tuple[int, int] = (7, 7),
    ) -> None:
        super().__init__()
        self.pointwise = orthogonal_init(nn.Conv2d(visual_channels, dim, kernel_size=1))
        # Not persistent: a fixed function of the shape, so checkpoints need not carry it.
        self.register_buffer("pos", sinusoidal_2d(dim, *grid), persistent=False)
        self.attn = MaskedMultiheadAttention(dim, graph_dim, heads, dropout)
        self.norm1 = nn.LayerNorm(dim)
        self.fc = orthogonal_init(nn.Linear(dim, dim))
        self.norm2 = nn.LayerNorm(dim)

    def queries(self, visual: Tensor) -> Tensor:
        """``(B, 512, H, W)`` -> ``(B, H*W, dim)``: pointwise conv, + position embedding, flatten."""
        x = pointwise(self.pointwise, visual)  # (B, H*W, dim)
        pos = self.pos
        if pos.shape[-2:] != visual.shape[-2:]:
            pos = sinusoidal_2d(x.shape[-1], visual.shape[2], visual.shape[3]).to(x.device)
        return x + pos.flatten(1).t().to(x.dtype)  # (B, H*W, dim)

    def forward(self, visual: Tensor, graph: Tensor, graph_mask: Tensor) -> Tensor:
        """``visual (B, 512, 7, 7)``, ``graph (B, N, graph_dim)``, ``graph_mask (B, N)``
        -> ``(B, 49, dim)``."""
        i_t = self.queries(visual)  # (B, 49, dim)
        c_t = self.norm1(self.attn(i_t, graph, graph_mask.to(torch.bool)) + i_t)
        return self.norm2(self.fc(c_t) + c_t)
