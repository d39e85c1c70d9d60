"""Weight initialisation shared by the model modules.

PyTorch's default ``nn.Linear`` init (uniform, std = 1 / sqrt(3 fan_in)) shrinks the signal by
about sqrt(3) per layer (and ReLU halves its power again), so after graph layers, fusion and the
LSTM, the state barely varies across inputs and the policy learns slowly. As in common RL
practice (e.g. CleanRL's ``layer_init``), we use orthogonal weights with gain sqrt(2) before a
ReLU and 1 otherwise, and zero biases, which keeps activations at unit scale layer after layer.
"""

from __future__ import annotations

import math
from typing import TypeVar

import torch.nn.functional as F
from torch import Tensor, nn

M = TypeVar("M", bound=nn.Module)

RELU_GAIN = math.sqrt(2.0)
"""Gain of a layer followed by ReLU (He et al.)."""


def orthogonal_init(layer: M, gain: float = 1.0) -> M:
    """Orthogonal weights (scaled by ``gain``) and zero bias for a ``Linear`` / ``Conv2d``;
    returns the layer, so it can wrap a constructor call."""
    weight = getattr(layer, "weight", None)
    if weight is None:
        raise TypeError(f"orthogonal_init: {type(layer).__name__} has no weight")
    nn.init.orthogonal_(weight, gain=gain)
    bias = getattr(layer, "bias", None)
    if bias is not None:
        nn.init.zeros_(bias)
    return layer


def pointwise(conv: nn.Conv2d, visual: Tensor) -> Tensor:
    """A 1x1 ``conv`` applied as one matmul over pixels: ``(B, C_in, H, W) -> (B, H*W, C_out)``.

    Same result as ``conv(visual).flatten(2).transpose(1, 2)``, but it reads the map channels-last,
    which is free when ``visual`` is a channels-last view (the resident feature store's layout,
    ``cogrnav.envs.features``) and lets a bf16 map go straight into an AMX / tensor-core GEMM
    (``benchmarks/bench_kernels.py``, one Xeon core, B = 128: 4.8 ms as ``Conv2d`` in fp32, 0.55 ms
    as this matmul in bf16; docs/benchmarks.md). The parameters
    stay those of ``nn.Conv2d``, so checkpoints are unchanged.
    """
    b, c, h, w = visual.shape
    # (B, HW, C_in); contiguous() is free for a channels-last map and makes the GEMM (and so the
    # result, bit for bit) the same whichever layout the map came in.
    x = visual.permute(0, 2, 3, 1).reshape(b, h * w, c).contiguous()
    weight = conv.weight.view(conv.out_channels, c)
    return F.linear(x, weight, conv.bias)
