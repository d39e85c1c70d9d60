"""A dense CenterNet-style detector (``DetrTrainConfig.arch = "centernet"``): NOT a DETR.

Zhou et al., "Objects as Points" (2019): the ResNet-18 with the top-down neck and heads of
:mod:`cogrnav.perception.centers` (per-class centre heatmap, log box size and sub-cell offset on
the stride-8 grid), trained from random weights on the detector's training views, with no
transformer, no queries and no Hungarian matching. It is here because on 2 CPU cores it learns
several times faster than the DETR family (docs/perception.md, "A dense CenterNet head"); the
paper's detector is DETR (``arch = "detr"``), and RT-DETR stays the DETR-family option.

To the rest of the project it looks like the transformers detectors: a ``PreTrainedModel``
registered with ``AutoModelForObjectDetection`` (so ``save_pretrained`` / ``from_pretrained``,
:func:`cogrnav.perception.detr.load_detr`, work unchanged), whose forward returns per image one
"query" per grid cell with sigmoid class logits (no no-object class, as RT-DETR), a box and a
256-d feature. A cell that is not a 3 x 3 local maximum of a class's heatmap gets logit
``-1e4`` for that class (probability 0): CenterNet's peak extraction, so the project's decoding
(top-100 (query, class) pairs for mAP; the best query per class for the 22cls export) reads
exactly CenterNet's detections.

Shapes (B images, C classes, G = image_size / 8, Q = G * G cells, row-major):
pixel_values (B, 3, S, S) -> logits (B, Q, C), pred_boxes (B, Q, 4) cxcywh in [0, 1],
last_hidden_state (B, Q, 256) = [neck feature (128), layer2 feature (128)] at the cell.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from transformers import (
    AutoConfig,
    AutoModelForObjectDetection,
    PretrainedConfig,
    PreTrainedModel,
)
from transformers.utils import ModelOutput

from cogrnav.perception.centers import CenterHead, pretrain_centers
from cogrnav.perception.config import DetrTrainConfig
from cogrnav.perception.resnet import ResNet18

MODEL_TYPE = "cogrnav_centernet"
NOT_A_PEAK = -1e4
"""The logit of a (cell, class) that is not a local maximum: sigmoid gives exactly 0."""
OFFSET_WEIGHT = 1.0
"""CenterNet's weight of the offset L1 loss."""


class CenterNetConfig(PretrainedConfig):  # type: ignore[misc]
    """transformers config of :class:`CenterNetForObjectDetection` (``num_labels`` classes)."""

    model_type = MODEL_TYPE

    def __init__(self, neck_width: int = 128, **kwargs: Any) -> None:
        self.neck_width = neck_width
        super().__init__(**kwargs)


@dataclass
class CenterNetOutput(ModelOutput):  # type: ignore[misc]
    """What the project reads from a detector's forward (the RT-DETR fields it uses)."""

    loss: Tensor | None = None
    logits: Tensor | None = None
    pred_boxes: Tensor | None = None
    last_hidden_state: Tensor | None = None


class CenterNetForObjectDetection(PreTrainedModel):  # type: ignore[misc]
    """ResNet-18 + :class:`~cogrnav.perception.centers.CenterHead` (with the offset head)."""

    config_class = CenterNetConfig
    base_model_prefix = "centernet"
    main_input_name = "pixel_values"

    def __init__(self, config: CenterNetConfig) -> None:
        super().__init__(config)
        n = config.num_labels
        assert n is not None
        self.resnet = ResNet18(num_classes=n)
        self.head = CenterHead(n, width=config.neck_width, offset=True)
        self.post_init()

    def _init_weights(self, module: Any) -> None:
        """The modules' own initialisation (torch's defaults, CenterNet's heatmap bias)."""

    def forward(self, pixel_values: Tensor, labels: Any = None, **kwargs: Any) -> CenterNetOutput:
        """Detections of every cell (see the module docstring); training goes through
        :func:`train_centernet`, so ``labels`` are not supported here."""
        if labels is not None:
            raise ValueError(
                "CenterNetForObjectDetection computes no loss in forward; train it with "
                "cogrnav.perception.centernet.train_centernet (`cogrnav detector train --arch "
                "centernet`)"
            )
        c2 = self.resnet.layer2_features(pixel_values)
        c3 = self.resnet.layer3(c2)
        p = self.head.neck(c2, c3, self.resnet.layer4(c3))  # (B, W, G, G)
        heat = self.head.heat(p).float()
        size = self.head.size(p).float()
        assert self.head.offset is not None
        off = self.head.offset(p).float()
        B, C, G, _ = heat.shape
        peak = F.max_pool2d(heat, 3, stride=1, padding=1) == heat  # as decode_centers
        logits = torch.where(peak, heat, torch.full_like(heat, NOT_A_PEAK))
        cells = torch.arange(G, device=heat.device, dtype=torch.float32)
        cx = (cells[None, None, :] + off[:, 0]) / G  # (B, G, G)
        cy = (cells[None, :, None] + off[:, 1]) / G
        wh = size.exp() / G  # (B, 2, G, G)
        boxes = torch.stack([cx, cy, wh[:, 0], wh[:, 1]], -1)  # (B, G, G, 4)
        hidden = torch.cat([p, c2], 1)  # (B, 256, G, G)
        return CenterNetOutput(
            logits=logits.flatten(2).transpose(1, 2),
            pred_boxes=boxes.reshape(B, G * G, 4),
            last_hidden_state=hidden.flatten(2).transpose(1, 2),
        )


AutoConfig.register(MODEL_TYPE, CenterNetConfig)
AutoModelForObjectDetection.register(CenterNetConfig, CenterNetForObjectDetection)


def build_centernet(categories: list[str]) -> CenterNetForObjectDetection:
    """A randomly initialised detector for ``categories``."""
    return CenterNetForObjectDetection(
        CenterNetConfig(
            num_labels=len(categories),
            id2label=dict(enumerate(categories)),
            label2id={c: i for i, c in enumerate(categories)},
        )
    )


def train_centernet(
    scene_dirs: list[Path],
    categories: list[str],
    min_pixels: int,
    cfg: DetrTrainConfig,
    device: torch.device,
    seed: int,
    log: Any = None,
    curve_dirs: list[Path] | None = None,
) -> tuple[CenterNetForObjectDetection, dict[str, Any]]:
    """Train the detector from random weights on every view of ``scene_dirs``: the centre
    pretraining's recipe (:func:`~cogrnav.perception.centers.pretrain_centers`: focal heatmap
    loss + 0.1 x L1 log size + 1 x L1 offset, AdamW at ``cfg.lr``, ``cfg.warmup_steps`` then
    cosine, flips, bf16 where ``cfg.train_bf16`` and supported) for ``cfg.steps`` steps of
    ``cfg.batch_size``. Returns (model in eval mode, provenance with train_detr's fields);
    ``cfg.curve_every`` scores ``cfg.curve_views`` fixed views of ``curve_dirs`` as RT-DETR's
    curve does."""
    from cogrnav.perception.detr import _cfg_dict, _curve_items, _curve_map
    from cogrnav.perception.resnet import bf16_supported

    bad = {
        "inputs": cfg.inputs != "pixels",
        "init_from": cfg.init_from is not None,
        "centers_steps": cfg.centers_steps > 0,
        "frozen_stages": cfg.frozen_stages > 0,
        "zoom": cfg.zoom > 0,
        "dense_aux": cfg.dense_aux > 0,
    }
    if any(bad.values()):
        names = ", ".join(f"DetrTrainConfig.{k}" for k, v in bad.items() if v)
        raise ValueError(
            f"arch='centernet' trains its own ResNet-18 on pixels from random weights: {names} "
            "do not apply to it (use inputs='pixels', init_from=None and 0 for the others)"
        )
    t0 = time.perf_counter()
    amp = bool(cfg.train_bf16 and bf16_supported(device))
    curve_items = _curve_items(curve_dirs or [], cfg.curve_views) if cfg.curve_every else []
    map_curve: list[dict[str, float]] = []
    model = build_centernet(categories).to(device)

    def on_checkpoint(step: int, resnet: ResNet18, head: CenterHead) -> None:
        model.resnet, model.head = resnet, head  # the trained modules, not copies
        if curve_items and cfg.curve_every and step % cfg.curve_every == 0:
            m = _curve_map(model, curve_items, categories, min_pixels, cfg, device, amp)
            map_curve.append(
                {"step": step, "seconds": round(time.perf_counter() - t0, 1), "mAP@0.5": m}
            )
            if log is not None:
                log(f"centernet step {step}: val mAP@0.5 {m:.4f} on {len(curve_items)} views")

    _, pre = pretrain_centers(
        scene_dirs, categories, min_pixels, cfg.steps, cfg.batch_size, cfg.lr, cfg.image_size,
        seed, device, log=log if cfg.log_every else None, bf16=amp,
        warmup_steps=cfg.warmup_steps, offset_weight=OFFSET_WEIGHT,
        checkpoint_every=cfg.curve_every, on_checkpoint=on_checkpoint,
    )  # fmt: skip
    model.eval()
    losses = pre["loss_curve"]
    n_avg = max(1, min(20, len(losses) // 5))
    every = max(1, len(losses) // 100)
    prov = {
        "source": "trained",
        "implementation": "cogrnav CenterNet (ResNet-18, stride-8 heatmap + size + offset)",
        "arch": "centernet",
        "train_bf16": amp,
        "map_curve": map_curve,
        "inputs": "pixels",
        "scenes": [d.name for d in scene_dirs],
        "views": pre["views"],
        "categories": list(categories),
        "min_pixels": min_pixels,
        "config": _cfg_dict(cfg),
        "seed": seed,
        "device": str(device),
        "backbone_init": "random (trained with the detector)",
        "loss_first": float(np.mean(losses[:n_avg])),
        "loss_last": float(np.mean(losses[-n_avg:])),
        "loss_curve": [{"loss": round(v, 5)} for v in losses[::every]],
        "seconds": round(time.perf_counter() - t0, 2),
        "torch_threads": torch.get_num_threads(),
    }
    return model, prov
