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

``arch = "centernet_detr"`` (:class:`CenterNetDetrForObjectDetection`) is the DETR-family
variant: the same dense stage, whose top peaks become the object queries of a small DETR
decoder (:class:`ProposalDecoder`) trained with DETR's one-to-one set loss, as Efficient DETR
(Yao et al. 2021) does; its forward returns the decoder's K set predictions instead of the cells.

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
from torch import Tensor, nn
from transformers import (
    AutoConfig,
    AutoModelForObjectDetection,
    PretrainedConfig,
    PreTrainedModel,
)
from transformers.utils import ModelOutput

from cogrnav.perception.centers import CenterHead, pretrain_centers, score_centers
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
    layer4: Tensor | None = None
    """The trunk's layer4 map (B, 512, S/32, S/32): at S = 224 the agent's (512, 7, 7)
    ResNet-18 feature of the same pass (``PerceptionConfig.features = "detector"``)."""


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
        p, c2, c4, (heat, size, off) = self.trunk_maps(pixel_values)
        logits, boxes = cell_detections(heat.float(), size.float(), off.float())
        hidden = torch.cat([p, c2], 1)  # (B, 256, G, G)
        return CenterNetOutput(
            logits=logits,
            pred_boxes=boxes,
            last_hidden_state=hidden.flatten(2).transpose(1, 2),
            layer4=c4,
        )

    def maps(self, pixel_values: Tensor) -> tuple[Tensor, Tensor, tuple[Tensor, Tensor, Tensor]]:
        """(neck map p (B, W, G, G), layer2 map c2 (B, 128, G, G), (heat, log size, offset))."""
        p, c2, _, heads = self.trunk_maps(pixel_values)
        return p, c2, heads

    def trunk_maps(
        self, pixel_values: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, tuple[Tensor, Tensor, Tensor]]:
        """:meth:`maps` plus the layer4 map c4 (B, 512, S/32, S/32), third."""
        c2 = self.resnet.layer2_features(pixel_values)
        c3 = self.resnet.layer3(c2)
        c4 = self.resnet.layer4(c3)
        p = self.head.neck(c2, c3, c4)
        heat, size, off = self.head.heads(p)
        assert off is not None
        return p, c2, c4, (heat, size, off)


def cell_detections(heat: Tensor, size: Tensor, off: Tensor) -> tuple[Tensor, Tensor]:
    """Every cell as a detection: (logits (B, Q, C) with non-peaks at ``NOT_A_PEAK``, boxes
    (B, Q, 4) cxcywh in [0, 1]) from the head's float maps (B, C|2, G, G); Q = G * G row-major."""
    B, C, G, _ = heat.shape
    peak = F.max_pool2d(heat, 3, stride=1, padding=1) == heat  # as decode_centers
    logits = torch.where(peak, heat, torch.full_like(heat, NOT_A_PEAK))
    cells = torch.arange(G, device=heat.device, dtype=torch.float32)
    cx = (cells[None, None, :] + off[:, 0]) / G  # (B, G, G)
    cy = (cells[None, :, None] + off[:, 1]) / G
    wh = size.exp() / G  # (B, 2, G, G)
    boxes = torch.stack([cx, cy, wh[:, 0], wh[:, 1]], -1)  # (B, G, G, 4)
    return logits.flatten(2).transpose(1, 2), boxes.reshape(B, G * G, 4)


AutoConfig.register(MODEL_TYPE, CenterNetConfig)
AutoModelForObjectDetection.register(CenterNetConfig, CenterNetForObjectDetection)


PRIOR_FLOOR = -8.0
"""``centernet_detr``: a query's prior logit for a class that does not peak at its cell
(probability 3e-4), low enough to rank below every real peak and high enough for the set loss
to raise it when the decoder finds that class there."""
DETR_MODEL_TYPE = "cogrnav_centernet_detr"
SET_LOSS_WEIGHTS = {"loss_ce": 2.0, "loss_bbox": 5.0, "loss_giou": 2.0}
"""Deformable DETR's weights of the set loss's terms, also its matching costs."""


class CenterNetDetrConfig(CenterNetConfig):
    """transformers config of :class:`CenterNetDetrForObjectDetection`."""

    model_type = DETR_MODEL_TYPE

    def __init__(
        self,
        num_queries: int = 50,
        decoder_layers: int = 2,
        decoder_attention_heads: int = 4,
        decoder_ffn_dim: int = 512,
        **kwargs: Any,
    ) -> None:
        self.num_queries = num_queries
        self.decoder_layers = decoder_layers
        self.decoder_attention_heads = decoder_attention_heads
        self.decoder_ffn_dim = decoder_ffn_dim
        super().__init__(**kwargs)


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(inplace=True), nn.Linear(h, o))


class ProposalDecoder(nn.Module):
    """The sparse, set-prediction stage of ``centernet_detr`` (Efficient DETR's design, Yao et
    al. 2021: a dense stage initialises the object queries, a DETR decoder refines them).

    Queries: the ``num_queries`` cells whose best class peaks highest on the dense heatmap (the
    top-k query selection of two-stage Deformable DETR / RT-DETR, with CenterNet's peaks as the
    scores). A query's content is the neck feature at its cell plus an embedding of the dense
    class probabilities there; its position an MLP of its dense box (as RT-DETR's
    ``query_pos_head``). The memory is the stride-8 neck map with an MLP of each cell's centre.
    Standard transformer decoder layers (self-attention among queries, cross-attention to the
    memory) then predict per query a class-logit correction and a box correction in logit space
    (RT-DETR's box refinement), both zero at initialisation, so an untrained decoder returns the
    dense stage's peaks. The dense priors and boxes are detached (reference points, as in
    Deformable DETR): the set loss trains the decoder and, through the queries' content and the
    memory, the trunk; the dense loss trains the dense heads.

    Shapes: p (B, W, G, G), c2 (B, 128, G, G), heat (B, C, G, G) -> logits (B, K, C), boxes
    (B, K, 4) cxcywh in [0, 1], hidden (B, K, W + 128), K = min(num_queries, G * G).
    """

    def __init__(self, num_classes: int, width: int, cfg: CenterNetDetrConfig) -> None:
        super().__init__()
        self.num_queries = cfg.num_queries
        self.query_pos = _mlp(4, width, width)
        self.memory_pos = _mlp(2, width, width)
        self.class_in = nn.Linear(num_classes, width)
        self.layers = nn.ModuleList(
            nn.TransformerDecoderLayer(
                width,
                cfg.decoder_attention_heads,
                cfg.decoder_ffn_dim,
                dropout=0.0,
                batch_first=True,
            )  # fmt: skip
            for _ in range(cfg.decoder_layers)
        )
        self.class_delta = nn.Linear(width, num_classes)
        self.box_delta = _mlp(width, width, 4)
        last = self.box_delta[-1]
        assert isinstance(last, nn.Linear)
        for m in (self.class_delta, last):
            nn.init.zeros_(m.weight)
            nn.init.zeros_(m.bias)

    def forward(
        self, p: Tensor, c2: Tensor, heat: Tensor, size: Tensor, off: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        B, W, G, _ = p.shape
        dense_logits, dense_boxes = cell_detections(
            heat.detach().float(), size.detach().float(), off.detach().float()
        )  # (B, Q, C), (B, Q, 4)
        k = min(self.num_queries, G * G)
        cell = dense_logits.amax(-1).topk(k, dim=1).indices  # (B, K)
        prior = dense_logits.gather(1, cell[..., None].expand(-1, -1, dense_logits.shape[-1]))
        prior = prior.clamp(min=PRIOR_FLOOR)  # non-peaks at the floor, not at NOT_A_PEAK
        ref = dense_boxes.gather(1, cell[..., None].expand(-1, -1, 4)).clamp(1e-4, 1 - 1e-4)
        tokens = p.flatten(2).transpose(1, 2)  # (B, Q, W)
        content = tokens.gather(1, cell[..., None].expand(-1, -1, W))
        dt = tokens.dtype
        h = content + self.class_in(prior.sigmoid().to(dt)) + self.query_pos(ref.to(dt))
        idx = torch.arange(G, device=p.device, dtype=torch.float32)
        centres = torch.stack(torch.meshgrid((idx + 0.5) / G, (idx + 0.5) / G, indexing="xy"), -1)
        memory = tokens + self.memory_pos(centres.reshape(1, G * G, 2).to(dt))
        for layer in self.layers:
            h = layer(h, memory)
        logits = prior + self.class_delta(h).float()
        boxes = torch.sigmoid(torch.logit(ref) + self.box_delta(h).float())
        c2_at = c2.flatten(2).transpose(1, 2)
        c2_at = c2_at.gather(1, cell[..., None].expand(-1, -1, c2_at.shape[-1]))
        return logits, boxes, torch.cat([h, c2_at.to(h.dtype)], -1)


class CenterNetDetrForObjectDetection(CenterNetForObjectDetection):
    """``arch='centernet_detr'``: the CenterNet trunk and dense heads as the first stage, and a
    :class:`ProposalDecoder` whose set predictions are the detections (a two-stage DETR with a
    dense first stage, as Efficient DETR)."""

    config_class = CenterNetDetrConfig  # type: ignore[assignment]

    def __init__(self, config: CenterNetDetrConfig) -> None:
        super().__init__(config)
        assert config.num_labels is not None
        self.decoder = ProposalDecoder(config.num_labels, config.neck_width, config)
        self.post_init()

    def forward(self, pixel_values: Tensor, labels: Any = None, **kwargs: Any) -> CenterNetOutput:
        """The decoder's K set predictions per image (no NMS, no peak masking)."""
        if labels is not None:
            raise ValueError(
                "CenterNetDetrForObjectDetection computes no loss in forward; train it with "
                "`cogrnav detector train --arch centernet_detr`"
            )
        p, c2, c4, maps = self.trunk_maps(pixel_values)
        logits, boxes, hidden = self.decoder(p, c2, *maps)
        return CenterNetOutput(
            logits=logits, pred_boxes=boxes, last_hidden_state=hidden.float(), layer4=c4
        )


AutoConfig.register(DETR_MODEL_TYPE, CenterNetDetrConfig)
AutoModelForObjectDetection.register(CenterNetDetrConfig, CenterNetDetrForObjectDetection)


def set_loss_fn(num_classes: int) -> Any:
    """DETR's one-to-one loss with Deformable DETR's sigmoid focal variant, from transformers:
    Hungarian matching (costs 2 class focal, 5 L1, 2 GIoU), then 2 x focal + 5 x L1 + 2 x GIoU
    on the matched pairs (every unmatched query's target is "no class"). Returns
    ``loss(logits (B, K, C), boxes (B, K, 4), targets) -> Tensor``."""
    from transformers.loss.loss_deformable_detr import (
        DeformableDetrHungarianMatcher,
        DeformableDetrImageLoss,
    )

    w = SET_LOSS_WEIGHTS
    matcher = DeformableDetrHungarianMatcher(
        class_cost=w["loss_ce"], bbox_cost=w["loss_bbox"], giou_cost=w["loss_giou"]
    )
    crit = DeformableDetrImageLoss(matcher, num_classes, 0.25, ["labels", "boxes"])

    def loss(logits: Tensor, boxes: Tensor, targets: list[dict[str, Tensor]]) -> Tensor:
        with torch.autocast(logits.device.type, enabled=False):  # matching and loss in fp32
            parts = crit({"logits": logits.float(), "pred_boxes": boxes.float()}, targets)
        total: Tensor = sum(w[k] * parts[k] for k in w)  # type: ignore[assignment]
        return total

    return loss


def build_centernet_detr(
    categories: list[str], cfg: DetrTrainConfig | None = None
) -> CenterNetDetrForObjectDetection:
    """A randomly initialised ``centernet_detr`` for ``categories`` (decoder size from ``cfg``:
    ``num_queries``, ``decoder_layers``, ``attention_heads``, ``ffn_dim``)."""
    kw: dict[str, Any] = {}
    if cfg is not None:
        kw = dict(
            num_queries=cfg.num_queries,
            decoder_layers=cfg.decoder_layers,
            decoder_attention_heads=cfg.attention_heads,
            decoder_ffn_dim=cfg.ffn_dim,
        )
    return CenterNetDetrForObjectDetection(
        CenterNetDetrConfig(
            num_labels=len(categories),
            id2label=dict(enumerate(categories)),
            label2id={c: i for i, c in enumerate(categories)},
            **kw,
        )
    )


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
    """Train the detector (``cfg.arch`` ``centernet`` or ``centernet_detr``) from random
    weights on every view of ``scene_dirs``: the centre pretraining's recipe
    (:func:`~cogrnav.perception.centers.pretrain_centers`: focal heatmap loss + 0.1 x L1 log
    size + 1 x L1 offset, AdamW at ``cfg.lr``, ``cfg.warmup_steps`` then cosine, flips, bf16
    where ``cfg.train_bf16`` and supported) for ``cfg.steps`` steps of ``cfg.batch_size``.
    ``centernet_detr`` adds its decoder's set loss (:func:`set_loss_fn`) to every step, the
    decoder at ``cfg.lr`` and the trunk and dense heads at ``cfg.lr_backbone``. Returns (model
    in eval mode, provenance with train_detr's fields); ``cfg.curve_every`` scores
    ``cfg.curve_views`` fixed views of ``curve_dirs`` as RT-DETR's curve does (and, for
    ``centernet_detr``, the dense first stage alone beside it)."""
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
            f"arch={cfg.arch!r} trains its own ResNet-18 on pixels from random weights: {names} "
            "do not apply to it (use inputs='pixels', init_from=None and 0 for the others)"
        )
    t0 = time.perf_counter()
    amp = bool(cfg.train_bf16 and bf16_supported(device))
    curve_items = _curve_items(curve_dirs or [], cfg.curve_views) if cfg.curve_every else []
    map_curve: list[dict[str, float]] = []
    two_stage = cfg.arch == "centernet_detr"
    model: CenterNetForObjectDetection
    decoder: ProposalDecoder | None = None
    extra_loss: Any = None
    if two_stage:
        two = build_centernet_detr(categories, cfg).to(device)
        model, decoder = two, two.decoder
        set_loss = set_loss_fn(len(categories))

        def extra_loss(p: Tensor, c2: Tensor, maps: Any, targets: list[dict]) -> Tensor:
            assert decoder is not None
            logits, boxes, _ = decoder(p, c2, *maps)
            return set_loss(logits, boxes, targets)  # type: ignore[no-any-return]
    else:
        model = build_centernet(categories).to(device)

    def on_checkpoint(step: int, resnet: ResNet18, head: CenterHead) -> None:
        model.resnet, model.head = resnet, head  # the trained modules, not copies
        if curve_items and cfg.curve_every and step % cfg.curve_every == 0:
            m = _curve_map(model, curve_items, categories, min_pixels, cfg, device, amp)
            row: dict[str, float] = {
                "step": step, "seconds": round(time.perf_counter() - t0, 1), "mAP@0.5": m
            }  # fmt: skip
            more = ""
            if two_stage:  # what the decoder adds over its own first stage
                row["dense_mAP@0.5"], _ = score_centers(
                    resnet, head, curve_items, categories, min_pixels, cfg.image_size, device,
                    amp,
                )  # fmt: skip
                more = f" (dense first stage {row['dense_mAP@0.5']:.4f})"
            map_curve.append(row)
            if log is not None:
                log(
                    f"{cfg.arch} step {step}: val mAP@0.5 {m:.4f}{more} on {len(curve_items)} views"
                )

    # The trunk and dense heads train at the CenterNet's lr (lr_backbone for the two-stage
    # model, whose lr is the decoder's, as for the DETR family).
    _, pre = pretrain_centers(
        scene_dirs, categories, min_pixels, cfg.steps, cfg.batch_size,
        cfg.lr_backbone if two_stage else cfg.lr, cfg.image_size,
        seed, device, log=log if cfg.log_every else None, bf16=amp,
        warmup_steps=cfg.warmup_steps, offset_weight=OFFSET_WEIGHT,
        checkpoint_every=cfg.curve_every, on_checkpoint=on_checkpoint,
        extra=decoder, extra_lr=cfg.lr, extra_loss=extra_loss,
        channels_last=cfg.channels_last,
    )  # fmt: skip
    model.eval()
    losses = pre["loss_curve"]
    n_avg = max(1, min(20, len(losses) // 5))
    every = max(1, len(losses) // 100)
    prov = {
        "source": "trained",
        "implementation": (
            "cogrnav CenterNet (ResNet-18, stride-8 heatmap + size + offset)"
            + (
                f" + a {cfg.decoder_layers}-layer DETR decoder on its top-{cfg.num_queries} "
                "peaks, set loss (Efficient-DETR-style two-stage)"
                if two_stage
                else ""
            )
        ),
        "arch": cfg.arch,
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
        **({"set_loss_curve": pre["extra_loss_curve"]} if two_stage else {}),
        "seconds": round(time.perf_counter() - t0, 2),
        "torch_threads": torch.get_num_threads(),
    }
    return model, prov
