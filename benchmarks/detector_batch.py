"""The synthetic batch and the timed training step shared by the detector benchmarks.

A step's cost does not depend on the pixels or the boxes, so random inputs and 3 boxes an image
stand in for a training batch of the quick preset (batch 16 at 224 px, 22 classes)."""

from __future__ import annotations

import time
from typing import Any

import torch


def synthetic_batch(
    g: torch.Generator, n: int = 16, layout: torch.memory_format = torch.channels_last
) -> tuple[torch.Tensor, list[dict[str, torch.Tensor]]]:
    """``x (n, 3, 224, 224)`` in ``layout`` and RT-DETR labels (3 boxes an image, cxcywh)."""
    x = torch.randn(n, 3, 224, 224, generator=g).contiguous(memory_format=layout)
    labels = [
        {"class_labels": torch.randint(0, 22, (3,), generator=g),
         "boxes": torch.rand(3, 4, generator=g) * 0.3 + 0.2}
        for _ in range(n)
    ]  # fmt: skip
    return x, labels


def train_step(
    m: Any, opt: torch.optim.Optimizer, x: torch.Tensor, labels: list[dict], amp: bool
) -> tuple[float, float, float]:
    """One training step; seconds of (forward with loss, backward, optimizer step)."""
    t0 = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
        out = m(pixel_values=x, labels=labels)
    t1 = time.perf_counter()
    opt.zero_grad()
    out.loss.backward()
    t2 = time.perf_counter()
    opt.step()
    return t1 - t0, t2 - t1, time.perf_counter() - t2
