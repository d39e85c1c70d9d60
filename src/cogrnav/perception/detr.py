"""The DETR detector (Carion et al. 2020) trained on baked training-scene images.

The paper builds its object graph from DETR detections, "fine-tuned using the training data from
the environments" following VTNet (§III-B, §IV). We use ``transformers.DetrForObjectDetection``
(its Hungarian matcher and the usual DETR losses: CE with a down-weighted no-object class, L1 and
GIoU on boxes, auxiliary decoder losses) with a ResNet-18 backbone built from a local
``ResNetConfig`` -- nothing is ever downloaded. The backbone is initialised from the dataset's
ResNet-18 weights (a user's ImageNet file or the self-pretrained one), as DETR starts from an
ImageNet backbone; transformers keeps its batch norms frozen, as DETR does.

Ground truth = every gt box of a dataset category with >= ``visibility_min_pixels`` pixels.

Export (the lineage's ``detr_features_22cls.hdf5`` layout): for each class ``c`` the query with
the highest probability of ``c`` (softmax over C + 1 with the no-object class; RT-DETR: its
sigmoid) is kept if that probability is >= ``c``'s threshold (:func:`export_thresholds`: by
default chosen per class on val, :mod:`cogrnav.perception.slots`); its row holds the 256-d
decoder output of that query (``outputs.last_hidden_state``), the probability, ``c`` and the
query's box in pixels.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from cogrnav.offline.reader import RESNET
from cogrnav.perception.ap import ImageDetections, mean_average_precision
from cogrnav.perception.config import (
    DEFAULT_SCORE_THRESHOLD,
    DENSE_ARCHS,
    DetrTrainConfig,
    PerceptionConfig,
)
from cogrnav.perception.data import GtBoxes, SceneImages, to_tensor
from cogrnav.perception.dense import dense_loss
from cogrnav.perception.slots import (
    SlotScores,
    choose_thresholds,
    slot_report,
    stack_slots,
    threshold_vector,
    view_slots,
)

PROVENANCE_FILE = "provenance.json"


def _resnet18_config(out_features: list[str]) -> Any:
    from transformers import ResNetConfig

    # kwargs through a dict: transformers' config signatures are looser than their type stubs.
    kw: dict[str, Any] = {
        "embedding_size": 64,
        "hidden_sizes": [64, 128, 256, 512],
        "depths": [2, 2, 2, 2],
        "layer_type": "basic",
        "out_features": out_features,
    }
    return ResNetConfig(**kw)


RESNET18_WIDTHS = (64, 128, 256, 512)
"""Output channels of ResNet-18's stages 1-4."""


def rt_detr_levels(levels: tuple[int, ...] | list[int]) -> list[int]:
    """``DetrTrainConfig.levels`` checked: strictly increasing stages in 1..4, at least two, and
    ending with stage 4 (AIFI's level)."""
    out = [int(s) for s in levels]
    if len(out) < 2 or out != sorted(set(out)) or out[0] < 1 or out[-1] != 4:
        raise ValueError(
            f"DetrTrainConfig.levels={tuple(levels)}: give two or more increasing ResNet-18 "
            "stages from 1-4 that end with 4, e.g. (2, 3, 4) (RT-DETR) or (1, 2, 3, 4)"
        )
    return out


def build_detr(cfg: DetrTrainConfig, categories: list[str]) -> Any:
    """A randomly initialised detector of ``cfg.arch`` with a ResNet-18 backbone.

    ``detr``: ``DetrForObjectDetection`` on stage4 (512 ch, stride 32). ``rt_detr``:
    ``RTDetrForObjectDetection`` on ``cfg.levels`` (default stages 2-4: 128/256/512 ch, strides
    8/16/32). Built from configs only (``backbone_config`` = a local ResNetConfig); no hub
    access. ``centernet``: the dense, non-DETR detector of :mod:`cogrnav.perception.centernet`.
    """
    if cfg.arch == "centernet":
        from cogrnav.perception.centernet import build_centernet

        return build_centernet(categories)
    if cfg.arch == "centernet_detr":
        from cogrnav.perception.centernet import build_centernet_detr

        return build_centernet_detr(categories, cfg)
    labels: dict[str, Any] = dict(
        num_labels=len(categories),
        id2label=dict(enumerate(categories)),
        label2id={c: i for i, c in enumerate(categories)},
    )
    if cfg.arch == "rt_detr":
        from transformers import RTDetrConfig, RTDetrForObjectDetection

        e = cfg.encoder_hidden_dim
        levels = rt_detr_levels(cfg.levels)
        n = len(levels)
        rt_kw: dict[str, Any] = dict(
            backbone_config=_resnet18_config([f"stage{s}" for s in levels]),
            encoder_in_channels=[RESNET18_WIDTHS[s - 1] for s in levels],
            feat_strides=[2 ** (s + 1) for s in levels],
            num_feature_levels=n,
            encode_proj_layers=[n - 1],
            encoder_hidden_dim=e,
            decoder_in_channels=[e] * n,
            encoder_ffn_dim=4 * e,
            encoder_attention_heads=cfg.attention_heads,
            hidden_expansion=cfg.hidden_expansion,
            d_model=cfg.d_model,
            decoder_ffn_dim=cfg.ffn_dim,
            decoder_attention_heads=cfg.attention_heads,
            decoder_layers=cfg.decoder_layers,
            encoder_layers=cfg.encoder_layers,
            num_queries=cfg.num_queries,
            num_denoising=cfg.num_denoising,
            dropout=cfg.dropout,
            freeze_backbone_batch_norms=cfg.freeze_backbone_bn,
            **labels,
        )
        return RTDetrForObjectDetection(RTDetrConfig(**rt_kw))
    from transformers import DetrConfig, DetrForObjectDetection

    detr_kw: dict[str, Any] = dict(
        backbone_config=_resnet18_config(["stage4"]),
        num_queries=cfg.num_queries,
        d_model=cfg.d_model,
        encoder_layers=cfg.encoder_layers,
        decoder_layers=cfg.decoder_layers,
        encoder_ffn_dim=cfg.ffn_dim,
        decoder_ffn_dim=cfg.ffn_dim,
        encoder_attention_heads=cfg.attention_heads,
        decoder_attention_heads=cfg.attention_heads,
        dropout=cfg.dropout,
        auxiliary_loss=True,
        eos_coefficient=cfg.eos_coefficient,
        **labels,
    )
    return DetrForObjectDetection(DetrConfig(**detr_kw))


SIGMOID_MODELS = frozenset(
    {
        "rt_detr",
        "rt_detr_v2",
        "deformable_detr",
        "conditional_detr",
        "cogrnav_centernet",
        "cogrnav_centernet_detr",
    }
)
"""transformers detectors trained with a focal/varifocal (per-class sigmoid) loss: their logits
have C columns and no no-object class."""


def uses_sigmoid(model: Any) -> bool:
    """Whether ``model``'s logits are per-class sigmoid logits (no no-object column)."""
    return str(getattr(model.config, "model_type", "")) in SIGMOID_MODELS


def class_probs(logits: Tensor, sigmoid: bool) -> Tensor:
    """(Q, C [+1]) logits -> (Q, C) class probabilities: sigmoid per class, or the softmax over
    C + no-object with the no-object column dropped (DETR)."""
    if sigmoid:
        return logits.float().sigmoid()
    return logits.float().softmax(-1)[..., :-1]


def load_pretrained(folder: Path, categories: list[str]) -> Any:
    """A pretrained transformers detector from a local folder (e.g. a COCO DETR-R50), with its
    class head replaced by a fresh one for ``categories`` (``ignore_mismatched_sizes``)."""
    from transformers import AutoModelForObjectDetection

    folder = Path(folder)
    if not (folder / "config.json").is_file():
        raise FileNotFoundError(
            f"{folder}/config.json: missing; DetrTrainConfig.init_from needs a folder written by "
            "save_pretrained, e.g. DetrForObjectDetection.from_pretrained("
            "'facebook/detr-resnet-50').save_pretrained(FOLDER) on a machine with internet"
        )
    kw: dict[str, Any] = dict(
        num_labels=len(categories),
        id2label=dict(enumerate(categories)),
        label2id={c: i for i, c in enumerate(categories)},
        ignore_mismatched_sizes=True,
        local_files_only=True,
    )
    with _quiet_transformers():
        return AutoModelForObjectDetection.from_pretrained(folder, **kw)


def resnet_to_hf_backbone(sd: dict[str, Tensor]) -> dict[str, Tensor]:
    """Rename a torchvision ResNet-18 state dict to transformers' ResNet backbone names.

    conv1/bn1 -> embedder; layer{s}.{b}.conv1/bn1 -> stages.{s-1}.layers.{b}.layer.0,
    conv2/bn2 -> layer.1, downsample.0/1 -> shortcut. ``fc`` and BN step counters are dropped.
    """
    out: dict[str, Tensor] = {}
    bn_fields = ("weight", "bias", "running_mean", "running_var")
    for k, v in sd.items():
        parts = k.split(".")
        if parts[0] == "fc" or parts[-1] == "num_batches_tracked":
            continue
        if parts[0] == "conv1":
            out["model.embedder.embedder.convolution.weight"] = v
        elif parts[0] == "bn1" and parts[1] in bn_fields:
            out[f"model.embedder.embedder.normalization.{parts[1]}"] = v
        elif parts[0].startswith("layer"):
            s, b = int(parts[0][5:]) - 1, int(parts[1])
            base = f"model.encoder.stages.{s}.layers.{b}"
            mod, field = parts[2], parts[-1]
            target = {
                "conv1": "layer.0.convolution",
                "bn1": "layer.0.normalization",
                "conv2": "layer.1.convolution",
                "bn2": "layer.1.normalization",
            }.get(mod)
            if mod == "downsample":
                target = "shortcut.convolution" if parts[3] == "0" else "shortcut.normalization"
            if target is None:
                raise KeyError(f"unexpected ResNet-18 key {k!r}")
            out[f"{base}.{target}.{field}"] = v
        else:
            raise KeyError(f"unexpected ResNet-18 key {k!r}")
    return out


def init_backbone(model: Any, sd: dict[str, Tensor]) -> None:
    """Copy ResNet-18 weights (torchvision names) into the DETR backbone; every key must match."""
    backbone = model.model.backbone
    mapped = resnet_to_hf_backbone(sd)
    own = {k: v for k, v in backbone.state_dict().items() if not k.endswith("num_batches_tracked")}
    missing = sorted(set(own) - set(mapped))
    extra = sorted(set(mapped) - set(own))
    if missing or extra:
        raise KeyError(f"DETR backbone key mismatch: missing {missing[:5]}, unexpected {extra[:5]}")
    # strict except for trainable batch norms' step counters, which torchvision files drop too.
    result = backbone.load_state_dict(mapped, strict=False)
    bad = [k for k in result.missing_keys if not k.endswith("num_batches_tracked")]
    if bad or result.unexpected_keys:
        raise KeyError(
            f"DETR backbone key mismatch: missing {bad[:5]}, {result.unexpected_keys[:5]}"
        )


def zoom_crop(
    img: np.ndarray, gt: GtBoxes, frac: float, u: float, v: float, min_pixels: int
) -> tuple[np.ndarray, GtBoxes]:
    """A square zoom-in crop of a training view and its gt (``DetrTrainConfig.zoom``).

    img ``(H, W, 3)``; the window's side is ``round(frac * min(H, W))`` px and its top-left
    corner sits at fractions ``u``, ``v`` of the free range. Boxes (xyxy px) are clipped to the
    window and shifted into its frame; a box survives if ``pixels * kept area / area`` is still
    >= ``min_pixels`` (its pixel count is scaled the same way), so the crop keeps the dataset's
    own visibility rule. Returns the crop (a view, not a copy) and the surviving gt.
    """
    h, w = img.shape[:2]
    side = max(1, min(h, w, round(frac * min(h, w))))
    x0 = round(u * (w - side))
    y0 = round(v * (h - side))
    b = gt.boxes.astype(np.float32).reshape(-1, 4)
    c = np.stack(
        [
            np.clip(b[:, 0] - x0, 0, side),
            np.clip(b[:, 1] - y0, 0, side),
            np.clip(b[:, 2] - x0, 0, side),
            np.clip(b[:, 3] - y0, 0, side),
        ],
        1,
    )
    area = np.maximum(b[:, 2] - b[:, 0], 0) * np.maximum(b[:, 3] - b[:, 1], 0)
    kept = np.maximum(c[:, 2] - c[:, 0], 0) * np.maximum(c[:, 3] - c[:, 1], 0)
    share = np.where(area > 0, kept / np.maximum(area, 1e-9), 0.0)
    pixels = gt.pixels * share
    keep = np.nonzero((pixels >= min_pixels) & (kept > 0))[0]
    out = GtBoxes(
        labels=gt.labels[keep],
        boxes=c[keep].astype(np.float32).reshape(-1, 4),
        pixels=np.floor(pixels[keep]).astype(np.int64),
        object_ids=[gt.object_ids[i] for i in keep],
    )
    return img[y0 : y0 + side, x0 : x0 + side], out


def _targets(gt: GtBoxes, width: int, height: int, flip: bool) -> dict[str, Tensor]:
    """gt xyxy pixels -> transformers' label dict (class_labels, boxes cxcywh in [0, 1])."""
    b = gt.boxes.astype(np.float32).reshape(-1, 4).copy()
    if flip:
        b[:, [0, 2]] = width - b[:, [2, 0]]
    scale = np.array([width, height, width, height], dtype=np.float32)
    b = np.clip(b / scale, 0.0, 1.0)
    cxcywh = np.stack(
        [(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], 1
    )
    return {
        "class_labels": torch.from_numpy(gt.labels.astype(np.int64)),
        "boxes": torch.from_numpy(cxcywh.astype(np.float32)),
    }


class SceneMaps:
    """One scene's stored ResNet-18 layer4 maps, ``(512, 7, 7)`` float16 per key (a context manager)."""

    def __init__(self, scene_dir: Path) -> None:
        import h5py

        path = Path(scene_dir) / RESNET
        if not path.exists():
            raise FileNotFoundError(
                f"{path}: missing; a DETR with inputs='resnet18_maps' reads the resnet18 stage's "
                "maps (run `cogrnav bake` with perception so that stage writes them first)"
            )
        self._h5 = h5py.File(path, "r")

    def maps(self, keys: list[str]) -> np.ndarray:
        """``(len(keys), 512, 7, 7)`` float16."""
        return np.concatenate([self._h5[k][()] for k in keys], axis=0)

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> SceneMaps:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def inputs_of(provenance: dict[str, Any]) -> str:
    """``pixels`` or ``resnet18_maps``: what a saved detector reads (detectors saved before the
    field existed read pixels)."""
    return str(provenance.get("config", {}).get("inputs", "pixels"))


def forward_detr(
    model: Any, x: Tensor, inputs: str, labels: list[dict[str, Tensor]] | None = None
) -> Any:
    """One DETR forward on pixels ``(B, 3, S, S)`` or on ResNet-18 maps ``(B, 512, 7, 7)``.

    For maps, DETR's own 1x1 input projection makes the ``(B, 49, d_model)`` sequence that
    ``DetrForObjectDetection`` accepts as ``inputs_embeds`` (it then adds the sine position
    embedding of the 7 x 7 grid itself), so everything after the backbone is transformers' code.
    """
    if inputs == "resnet18_maps":
        if uses_sigmoid(model):
            raise ValueError(
                f"{model.config.model_type} reads pixels only (multi-scale features); "
                "use DetrTrainConfig.inputs='pixels'"
            )
        emb = model.model.input_projection(x.float()).flatten(2).transpose(1, 2)  # (B, 49, d)
        return model(pixel_values=None, inputs_embeds=emb, labels=labels)
    return model(pixel_values=_pixels(x), labels=labels)


FROZEN_STAGE_CHOICES = (0, 2, 3, 4)


def _backbone_net(model: Any) -> Any:
    """RT-DETR's transformers ``ResNetBackbone`` (embedder + 4 stages)."""
    return model.model.backbone.model


def trunk_prefix(model: Any, x: Tensor, frozen: int) -> list[Tensor]:
    """The frozen part of an RT-DETR backbone on pixels ``(B, 3, S, S)``.

    Runs the stem and stages 1..``frozen``; returns the output-feature levels among them
    (stage2 = stride 8, ...), the last of which is the input of stage ``frozen + 1``:
    ``frozen = 2`` -> ``[(B, 128, S/8, S/8)]``; 3 -> ``[s2, (B, 256, S/16, S/16)]``; 4 -> ``[s2, s3,
    (B, 512, S/32, S/32)]``.
    """
    if frozen not in FROZEN_STAGE_CHOICES[1:]:
        raise ValueError(f"frozen_stages={frozen}: choose one of {FROZEN_STAGE_CHOICES}")
    net = _backbone_net(model)
    h = net.embedder(x)
    levels = []
    for i in range(frozen):
        h = net.encoder.stages[i](h)
        if f"stage{i + 1}" in net.out_features:
            levels.append(h)
    return levels


class _CachedTrunk(torch.nn.Module):
    """Stands in for RT-DETR's ``RTDetrConvEncoder`` during cached-trunk training: its input is
    the frozen prefix's deepest cached level; ``levels`` (set per call) holds all cached levels.
    It runs the trainable stages and returns ``[(feature_map, mask)]`` as the real one does."""

    def __init__(self, encoder: Any, frozen: int) -> None:
        super().__init__()
        self.net = encoder.model
        self.frozen = frozen
        self.levels: list[Tensor] = []

    def forward(self, x: Tensor, pixel_mask: Tensor) -> list[tuple[Tensor, Tensor]]:
        feats = list(self.levels)
        h = feats[-1]
        for i in range(self.frozen, len(self.net.encoder.stages)):
            h = self.net.encoder.stages[i](h)
            if f"stage{i + 1}" in self.net.out_features:
                feats.append(h)
        # All views are full images (no padding), so every mask is all ones.
        return [(f, torch.ones(f.shape[0], *f.shape[-2:], dtype=torch.bool, device=f.device))
                for f in feats]  # fmt: skip


def forward_cached(
    model: Any, levels: list[Tensor], frozen: int, labels: list[dict[str, Tensor]] | None = None
) -> Any:
    """An RT-DETR forward that starts from :func:`trunk_prefix`'s ``levels`` instead of pixels.

    Equal (up to float rounding) to ``model(pixel_values=x)`` with ``levels = trunk_prefix(model,
    x, frozen)``; transformers' code does everything after the backbone.
    """
    real = model.model.backbone
    trunk = _CachedTrunk(real, frozen)
    trunk.levels = levels
    model.model.backbone = trunk
    try:
        return model(pixel_values=levels[-1], labels=labels)
    finally:
        model.model.backbone = real


def _trunk_cache(
    model: Any,
    scenes: list[Any],
    items: list[tuple[int, str]],
    cfg: DetrTrainConfig,
    device: torch.device,
    amp: bool,
    log: Any = None,
) -> list[Tensor]:
    """Every training view's frozen-prefix levels, float16 in memory: ``[(N, C_l, H_l, W_l)]``
    with N = len(items), or 2 * len(items) with ``cfg.flip`` (row ``len(items) + i`` is view
    ``i`` mirrored). Computed in eval mode: the frozen batch norms use their running statistics,
    as they do at inference."""
    net = _backbone_net(model)
    was = net.training
    net.eval()
    n = len(items)
    mirrors = (False, True) if cfg.flip else (False,)
    bank: list[Tensor] = []
    t0 = time.perf_counter()
    from tqdm import tqdm

    bar = tqdm(total=n * len(mirrors), desc="detr trunk cache", unit="view", leave=False,
               disable=log is None or not cfg.log_every)  # fmt: skip
    try:
        with torch.no_grad():
            for m, mirror in enumerate(mirrors):
                for i in range(0, n, 64):
                    bar.update(min(64, n - i))
                    imgs = [scenes[si].image(k) for si, k in items[i : i + 64]]
                    if mirror:
                        imgs = [np.ascontiguousarray(im[:, ::-1]) for im in imgs]
                    x = _pixels(to_tensor(imgs, cfg.image_size).to(device))
                    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                        levels = trunk_prefix(model, x, cfg.frozen_stages)
                    if not bank:
                        bank = [
                            torch.empty((n * len(mirrors), *f.shape[1:]), dtype=torch.float16)
                            for f in levels
                        ]
                    for b, f in zip(bank, levels, strict=True):
                        b[m * n + i : m * n + i + len(f)] = f.to("cpu", torch.float16)
    finally:
        bar.close()
        net.train(was)
    if log is not None:
        gb = sum(b.numel() * b.element_size() for b in bank) / 1e9
        log(
            f"detr trunk cache: {len(mirrors) * n} views through stages 1-{cfg.frozen_stages}, "
            f"{gb:.1f} GB, {time.perf_counter() - t0:.0f} s"
        )
    return bank


def _lr_factor(step: int, cfg: DetrTrainConfig) -> float:
    """Linear warm-up, then cosine decay to 10 % (converges better than DETR's single step drop
    in a schedule of a few hundred CPU steps)."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))


def train_detr(
    scene_dirs: list[Path],
    categories: list[str],
    min_pixels: int,
    cfg: DetrTrainConfig,
    device: torch.device,
    seed: int,
    backbone_sd: dict[str, Tensor] | None,
    log: Any = None,
    curve_dirs: list[Path] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Train DETR on every view of ``scene_dirs`` (the training scenes). Returns (model, provenance).

    ``curve_dirs`` (val scenes): where ``cfg.curve_every`` measures the mAP curve.

    Each step samples ``cfg.batch_size`` views uniformly with a seeded generator (views without
    objects are kept: DETR must also learn "no object"), optionally flips them, and minimises
    transformers' DETR loss (Hungarian matching; CE + 5 L1 + 2 GIoU, auxiliary decoder losses).
    """
    if not scene_dirs:
        raise ValueError(
            "DETR training needs at least one TRAIN-split scene (dataset.json splits.train) "
            "with images.hdf5 and gt_boxes.json; bake a training scene first"
        )
    if not 0.0 <= cfg.zoom < 1.0:
        raise ValueError(f"DetrTrainConfig.zoom={cfg.zoom}: must be in [0, 1)")
    if cfg.zoom and (cfg.inputs != "pixels" or cfg.frozen_stages):
        raise ValueError(
            f"DetrTrainConfig.zoom={cfg.zoom} crops the training images: it needs "
            "inputs='pixels' and frozen_stages=0 (or zoom=0)"
        )
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    if cfg.init_from is not None:
        if cfg.inputs != "pixels":
            raise ValueError("DetrTrainConfig.init_from fine-tunes a pretrained model on pixels")
        model = load_pretrained(cfg.init_from, categories)
    else:
        model = build_detr(cfg, categories)
        if cfg.init_backbone and backbone_sd is not None:
            init_backbone(model, backbone_sd)
    use_maps = cfg.inputs == "resnet18_maps"
    if use_maps and cfg.arch != "detr":
        raise ValueError(
            f"DetrTrainConfig.arch={cfg.arch!r} reads multi-scale pixel features: set "
            "inputs='pixels' (only arch='detr' can read the stored 7 x 7 maps)"
        )
    from cogrnav.perception.resnet import bf16_supported

    amp = bool(cfg.train_bf16 and bf16_supported(device))
    curve_items = _curve_items(curve_dirs or [], cfg.curve_views) if cfg.curve_every else []
    map_curve: list[dict[str, float]] = []
    if use_maps:
        if backbone_sd is None or not cfg.init_backbone:
            raise ValueError(
                "DetrTrainConfig.inputs='resnet18_maps' reads the dataset's ResNet-18 maps, so "
                "the detector's backbone must be those weights: keep init_backbone=True and "
                "bake the resnet18 stage first"
            )
        if cfg.image_size != 224:
            raise ValueError(
                f"DetrTrainConfig.image_size={cfg.image_size}: with inputs='resnet18_maps' it must "
                "be 224, the size the resnet18 stage's maps are computed at (so the saved model "
                "gives the same detections on pixels)"
            )
        # Frozen: the stored maps are this backbone's output, so nothing would train it anyway.
        model.model.freeze_backbone()
    if cfg.dense_aux and cfg.arch != "rt_detr":
        raise ValueError(
            f"DetrTrainConfig.dense_aux={cfg.dense_aux} supervises RT-DETR's encoder proposals: "
            "it needs arch='rt_detr' (or dense_aux=0)"
        )
    if cfg.dense_aux < 0:
        raise ValueError(f"DetrTrainConfig.dense_aux={cfg.dense_aux}: must be >= 0")
    # A separate stream, so that zoom=0 samples exactly the views and flips it always did.
    zoom_rng = np.random.default_rng([seed, 7])
    frozen = cfg.frozen_stages
    if frozen:
        if cfg.arch != "rt_detr" or use_maps:
            raise ValueError(
                f"DetrTrainConfig.frozen_stages={frozen} caches RT-DETR's multi-scale backbone "
                "levels: it needs arch='rt_detr' and inputs='pixels' (or frozen_stages=0)"
            )
        if frozen not in FROZEN_STAGE_CHOICES:
            raise ValueError(
                f"DetrTrainConfig.frozen_stages={frozen}: choose one of {FROZEN_STAGE_CHOICES}"
            )
        net = _backbone_net(model)
        for mod in [net.embedder, *net.encoder.stages[:frozen]]:
            mod.requires_grad_(False)
    model.to(device).train()
    if not use_maps:
        fast_layout(model)
    scenes = [SceneImages(d) for d in scene_dirs]
    try:
        items = [(si, k) for si, s in enumerate(scenes) for k in s.keys]
        if not items:
            raise ValueError(f"no views in training scenes {[d.name for d in scene_dirs]}")
        bank: np.ndarray | None = None
        if use_maps:
            # Every training map in memory ((V, 512, 7, 7) f16: ~50 KB a view): a step is then
            # a gather plus the transformer, with no decoding and no backbone.
            pos = 0
            for d, s in zip(scene_dirs, scenes, strict=True):
                with SceneMaps(d) as sm:
                    for i in range(0, len(s.keys), 256):
                        chunk = sm.maps(s.keys[i : i + 256])
                        if bank is None:
                            bank = np.empty((len(items), *chunk.shape[1:]), dtype=np.float16)
                        bank[pos : pos + len(chunk)] = chunk
                        pos += len(chunk)
        trunk_bank = _trunk_cache(model, scenes, items, cfg, device, amp, log) if frozen else []
        backbone_params = [
            p for n, p in model.named_parameters() if "backbone" in n and p.requires_grad
        ]
        other = [p for n, p in model.named_parameters() if "backbone" not in n and p.requires_grad]
        groups: list[dict[str, Any]] = [{"params": other, "lr": cfg.lr}]
        base_lrs = [cfg.lr]
        if backbone_params:
            groups.append({"params": backbone_params, "lr": cfg.lr_backbone})
            base_lrs.append(cfg.lr_backbone)
        opt = torch.optim.AdamW(
            groups,
            weight_decay=cfg.weight_decay,
            foreach=True,  # one fused update over all tensors: much faster on CPU
        )
        curve: list[dict[str, float]] = []
        n_boxes = 0
        for step in range(cfg.steps):
            for g, lr in zip(opt.param_groups, base_lrs, strict=True):
                g["lr"] = lr * _lr_factor(step, cfg)
            idx = rng.integers(0, len(items), size=cfg.batch_size)
            # Maps are not flipped: the maps of a mirrored image are not the mirrored maps.
            flips = rng.random(cfg.batch_size) < (0.5 if cfg.flip and not use_maps else 0.0)
            imgs, labels = [], []
            for i, flip in zip(idx, flips, strict=True):
                s, key = scenes[items[i][0]], items[i][1]
                w, h = s.image_size()
                gt = s.boxes(key, categories, min_pixels)
                if bank is None and not frozen:
                    img = s.image(key)
                    if cfg.zoom:
                        z = zoom_rng.random(4)  # always four draws: the stream stays aligned
                        if z[0] < 0.5:
                            frac = 1.0 - cfg.zoom * z[1]
                            img, gt = zoom_crop(img, gt, frac, z[2], z[3], min_pixels)
                    h, w = img.shape[:2]
                    if flip:
                        img = img[:, ::-1]
                    imgs.append(np.ascontiguousarray(img))
                n_boxes += len(gt.labels)
                labels.append({k: v.to(device) for k, v in _targets(gt, w, h, bool(flip)).items()})
            if frozen:
                rows = torch.from_numpy(idx + len(items) * flips.astype(np.int64))
                levels = [_pixels(b[rows].to(device, torch.float32)) for b in trunk_bank]
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                    out = forward_cached(model, levels, frozen, labels)
            else:
                if bank is not None:
                    x = torch.from_numpy(bank[idx]).to(device)  # (B, 512, 7, 7)
                else:
                    x = to_tensor(imgs, cfg.image_size).to(device)
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                    out = forward_detr(model, x, cfg.inputs, labels)
            loss = out.loss
            dense_parts: dict[str, float] = {}
            if cfg.dense_aux > 0:
                dense, dense_parts = dense_loss(
                    out.enc_outputs_class,
                    out.enc_outputs_coord_logits,
                    labels,
                    [tuple(t.shape[-2:]) for t in out.encoder_last_hidden_state],
                    cfg.image_size,
                )
                loss = loss + cfg.dense_aux * dense
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            rec = {"loss": float(loss.detach()), **dense_parts}
            for k in ("loss_ce", "loss_vfl", "loss_bbox", "loss_giou"):
                if out.loss_dict and k in out.loss_dict:
                    rec[k] = float(out.loss_dict[k].detach())
            curve.append(rec)
            if log is not None and cfg.log_every and (step + 1) % cfg.log_every == 0:
                recent = np.mean([r["loss"] for r in curve[-cfg.log_every :]])
                log(f"detr step {step + 1}/{cfg.steps} loss {recent:.4f}")
            if curve_items and (step + 1) % cfg.curve_every == 0:
                model.eval()
                m = _curve_map(model, curve_items, categories, min_pixels, cfg, device, amp)
                model.train()
                map_curve.append(
                    {"step": step + 1, "seconds": round(time.perf_counter() - t0, 1), "mAP@0.5": m}
                )
                if log is not None:
                    log(f"detr step {step + 1}: val mAP@0.5 {m:.4f} on {len(curve_items)} views")
    finally:
        for s in scenes:
            s.close()
    model.eval()
    every = max(1, len(curve) // 100)
    losses = [r["loss"] for r in curve]
    n_avg = max(1, min(20, len(losses) // 5))
    prov = {
        "source": "trained",
        "implementation": f"transformers.{type(model).__name__} (ResNet-18 backbone)",
        "arch": cfg.arch,
        "train_bf16": amp,
        "map_curve": map_curve,
        "inputs": cfg.inputs,
        "scenes": [d.name for d in scene_dirs],
        "views": len(items),
        "gt_boxes_seen": n_boxes,
        "categories": list(categories),
        "min_pixels": min_pixels,
        "config": _cfg_dict(cfg),
        "seed": seed,
        "device": str(device),
        "backbone_init": (
            f"pretrained detector {cfg.init_from}"
            if cfg.init_from is not None
            else "resnet18 weights"
            if (cfg.init_backbone and backbone_sd)
            else "random"
        ),
        "loss_first": float(np.mean(losses[:n_avg])),
        "loss_last": float(np.mean(losses[-n_avg:])),
        "loss_curve": [{kk: round(v, 5) for kk, v in r.items()} for r in curve[::every]],
        "seconds": round(time.perf_counter() - t0, 2),
        "torch_threads": torch.get_num_threads(),
    }
    return model, prov


def _curve_items(scene_dirs: list[Path], n: int) -> list[tuple[Path, str]]:
    """``n`` fixed, evenly spaced (scene, key) views over ``scene_dirs``."""
    allk: list[tuple[Path, str]] = []
    for d in scene_dirs:
        with SceneImages(d) as s:
            allk += [(d, k) for k in s.keys]
    if not allk:
        return []
    idx = np.linspace(0, len(allk) - 1, min(n, len(allk))).round().astype(int)
    return [allk[i] for i in np.unique(idx)]


@torch.no_grad()
def subset_outputs(
    model: Any,
    items: list[tuple[Path, str]],
    image_size: int,
    device: torch.device,
    amp: bool,
    batch_size: int = 32,
) -> Iterator[tuple[SceneImages, list[str], Any]]:
    """The detector's pixel forward over ``(scene dir, key)`` views, grouped by scene, in batches
    of ``batch_size``: yields ``(open scene, keys, output)`` (the scene is open while in use)."""
    by_dir: dict[Path, list[str]] = {}
    for d, k in items:
        by_dir.setdefault(d, []).append(k)
    for d, keys in by_dir.items():
        with SceneImages(d) as s:
            for i in range(0, len(keys), batch_size):
                ks = keys[i : i + batch_size]
                x = to_tensor([s.image(k) for k in ks], image_size).to(device)
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                    out = forward_detr(model, x, "pixels")
                yield s, ks, out


def _curve_map(
    model: Any,
    items: list[tuple[Path, str]],
    categories: list[str],
    min_pixels: int,
    cfg: DetrTrainConfig,
    device: torch.device,
    amp: bool,
) -> float:
    records: list[ImageDetections] = []
    sig = uses_sigmoid(model)
    for s, keys, out in subset_outputs(model, items, cfg.image_size, device, amp):
        w, h = s.image_size()
        for j, k in enumerate(keys):
            b, sc, lb = query_predictions(out.logits[j], out.pred_boxes[j], w, h, sig)
            gt = s.boxes(k, categories, min_pixels)
            records.append(ImageDetections(b, sc, lb, gt.boxes, gt.labels))
    m, _, _ = mean_average_precision(records, len(categories), 0.5)
    return 0.0 if math.isnan(m) else round(float(m), 4)


def _cfg_dict(cfg: DetrTrainConfig) -> dict[str, Any]:
    import dataclasses

    d = dataclasses.asdict(cfg)
    d["eval_splits"] = list(cfg.eval_splits)
    d["levels"] = list(cfg.levels)
    d["init_from"] = None if cfg.init_from is None else str(cfg.init_from)
    return d


@contextlib.contextmanager
def _quiet_transformers() -> Iterator[None]:
    """Hide transformers' shard/weight-loading progress bars (they would interleave with the
    bake's own per-scene bars); restores the previous setting."""
    from transformers.utils import logging as hf_logging

    was = hf_logging.is_progress_bar_enabled()
    hf_logging.disable_progress_bar()
    try:
        yield
    finally:
        if was:
            hf_logging.enable_progress_bar()


def fast_layout(model: Any) -> Any:
    """Channels-last convolution weights (in place; returns ``model``). With channels-last
    inputs, oneDNN's bf16 convolutions run faster on CPU: ``benchmarks/bench_detector_layout.py``
    measured the quick RT-DETR's training step 1.13x and its forward 1.35x faster
    (docs/benchmarks.md); results are unchanged up to float rounding. Saved files are written
    contiguous (:func:`save_detr`)."""
    return model.to(memory_format=torch.channels_last)


def _pixels(x: Tensor) -> Tensor:
    return x.contiguous(memory_format=torch.channels_last)


def save_detr(model: Any, out_dir: Path, provenance: dict[str, Any]) -> None:
    """Write ``config.json`` + ``model.safetensors`` (save_pretrained) and ``provenance.json``.

    The provenance is written last, so a folder with provenance.json holds a complete model.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / PROVENANCE_FILE).unlink(missing_ok=True)
    model.to(memory_format=torch.contiguous_format)  # safetensors stores contiguous tensors
    with _quiet_transformers():
        model.save_pretrained(out_dir)
    fast_layout(model)
    from cogrnav.offline.io import write_json_atomic

    write_json_atomic(out_dir / PROVENANCE_FILE, provenance, indent=1)


def load_detr(weights_dir: Path, device: torch.device) -> tuple[Any, dict[str, Any]]:
    """(model in eval mode, provenance) from a folder written by :func:`save_detr` (local only)."""
    from transformers import AutoModelForObjectDetection

    import cogrnav.perception.centernet  # noqa: F401  (registers arch="centernet" with Auto*)

    weights_dir = Path(weights_dir)
    prov_path = weights_dir / PROVENANCE_FILE
    if not prov_path.exists():
        raise FileNotFoundError(
            f"{prov_path}: missing; train the detector first (`cogrnav detector train --data ROOT`)"
        )
    with _quiet_transformers():
        model: Any = AutoModelForObjectDetection.from_pretrained(weights_dir, local_files_only=True)
    return fast_layout(model.to(device)).eval(), json.loads(prov_path.read_text())


@torch.no_grad()
def scene_outputs(
    model: Any,
    scene: SceneImages,
    inputs: str,
    image_size: int,
    device: torch.device,
    batch_size: int = 32,
    bf16: bool = False,
) -> Iterator[tuple[list[str], Any]]:
    """Run the detector over every view of one scene in batches: yields ``(keys, output)``.

    ``inputs`` is the detector's (:func:`inputs_of`): pixels decode the images, maps read the
    scene's ``resnet18_featuremap.hdf5`` (no image decoding, no backbone).
    """
    maps = SceneMaps(scene.scene_dir) if inputs == "resnet18_maps" else None
    try:
        for i in range(0, len(scene.keys), batch_size):
            keys = scene.keys[i : i + batch_size]
            if maps is not None:
                x = torch.from_numpy(maps.maps(keys)).to(device)
            else:
                x = to_tensor([scene.image(k) for k in keys], image_size).to(device)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                out = forward_detr(model, x, inputs)
            # Outputs leave in float32 so exports do not depend on where autocast ran.
            for name in ("logits", "pred_boxes", "last_hidden_state", "layer4"):
                if getattr(out, name, None) is not None:
                    out[name] = out[name].float()
            yield keys, out
    finally:
        if maps is not None:
            maps.close()


def _cxcywh_to_xyxy_pixels(b: Tensor, width: int, height: int) -> Tensor:
    cx, cy, w, h = b.unbind(-1)
    xyxy = torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], -1)
    scale = torch.tensor([width, height, width, height], dtype=xyxy.dtype, device=xyxy.device)
    return (xyxy.clamp(0.0, 1.0) * scale).float()


def export_rows(
    logits: Tensor,
    boxes: Tensor,
    hidden: Tensor,
    width: int,
    height: int,
    threshold: float | np.ndarray,
    sigmoid: bool = False,
) -> dict[str, np.ndarray]:
    """One image's 22cls rows: best query per class with probability >= ``threshold`` (one for
    every class, or (C,) per class: :func:`export_thresholds`).

    logits (Q, C+1) softmax, or (Q, C) with ``sigmoid`` (:func:`uses_sigmoid`), boxes (Q, 4) cxcywh in [0,1], hidden (Q, 256) -> features (K,256) f16,
    scores (K,) f32, labels (K,) i64, bboxes (K,4) f32 xyxy pixels; rows in class order.
    """
    probs = class_probs(logits, sigmoid)  # (Q, C)
    best_q = probs.argmax(0)  # (C,)
    best_p = probs.gather(0, best_q[None]).squeeze(0)  # (C,)
    thr = torch.as_tensor(threshold, dtype=best_p.dtype, device=best_p.device)
    keep = torch.nonzero(best_p >= thr).flatten()
    q = best_q[keep]
    return {
        "features": hidden[q].float().cpu().numpy().astype(np.float16),
        "scores": best_p[keep].cpu().numpy().astype(np.float32),
        "labels": keep.cpu().numpy().astype(np.int64),
        "bboxes": _cxcywh_to_xyxy_pixels(boxes[q], width, height).cpu().numpy().reshape(-1, 4),
    }


def query_predictions(
    logits: Tensor, boxes: Tensor, width: int, height: int, sigmoid: bool = False, top_k: int = 100
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each family's standard decoding for evaluation: (boxes xyxy px, score, label).

    DETR (softmax): one prediction per query, label = its most probable real class. Sigmoid
    models (RT-DETR, as their post-processing does): the ``top_k`` (query, class) pairs by score,
    so one query may predict two classes.
    """
    xyxy = _cxcywh_to_xyxy_pixels(boxes, width, height)
    if sigmoid:
        probs = class_probs(logits, True)  # (Q, C)
        flat = probs.flatten()
        scores, idx = flat.topk(min(top_k, flat.numel()))
        q, labels = idx // probs.shape[1], idx % probs.shape[1]
        return xyxy[q].cpu().numpy(), scores.cpu().numpy(), labels.cpu().numpy()
    probs = class_probs(logits, False)
    scores, labels = probs.max(-1)
    return xyxy.cpu().numpy(), scores.cpu().numpy(), labels.cpu().numpy()


def evaluate_with_slots(
    model: Any,
    scene_dirs: list[Path],
    categories: list[str],
    min_pixels: int,
    image_size: int,
    device: torch.device,
    batch_size: int = 32,
    inputs: str = "pixels",
    bf16: bool = False,
) -> tuple[dict[str, Any], SlotScores]:
    """mAP@0.5 (per category and mean over categories with gt) on every view of ``scene_dirs``
    and, from the same forward passes, the export's (view, class) slots before any threshold
    (:mod:`cogrnav.perception.slots`).

    ``inputs``: what the detector reads (:func:`inputs_of` of its provenance); ``bf16``: autocast
    (where supported)."""
    score = HeldOutScore(categories, min_pixels, uses_sigmoid(model))
    for d in scene_dirs:
        with SceneImages(d) as s:
            for keys, out in scene_outputs(model, s, inputs, image_size, device, batch_size, bf16):
                score.add(s, keys, out)
    return score.result()


class HeldOutScore:
    """mAP@0.5 and the export slots of held-out views, accumulated batch by batch from the
    detector's outputs (:func:`evaluate_with_slots`; the one-pass bake scores the outputs it
    also exports, :mod:`cogrnav.perception.onepass`)."""

    def __init__(self, categories: list[str], min_pixels: int, sigmoid: bool) -> None:
        self.categories, self.min_pixels, self.sigmoid = list(categories), min_pixels, sigmoid
        self.records: list[ImageDetections] = []
        self.slot_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.scenes: list[str] = []
        self.t0 = time.perf_counter()

    def add(self, scene: SceneImages, keys: list[str], out: Any) -> None:
        """Score one batch of ``scene``'s views (``keys``) from the detector's output ``out``."""
        if scene.scene_dir.name not in self.scenes:
            self.scenes.append(scene.scene_dir.name)
        w, h = scene.image_size()
        sig = self.sigmoid
        for j, k in enumerate(keys):
            b, sc, lb = query_predictions(out.logits[j], out.pred_boxes[j], w, h, sig)
            gt = scene.boxes(k, self.categories, self.min_pixels)
            self.records.append(ImageDetections(b, sc, lb, gt.boxes, gt.labels))
            best_p, best_b = _export_slots(out.logits[j], out.pred_boxes[j], w, h, sig)
            match, present = view_slots(best_p, best_b, gt.boxes, gt.labels)
            self.slot_rows.append((best_p, match, present))

    def result(self) -> tuple[dict[str, Any], SlotScores]:
        """(the evaluation record of :func:`evaluate_with_slots`, the slots)."""
        cats = self.categories
        m, ap, n_gt = mean_average_precision(self.records, len(cats), 0.5)
        res = {
            "mAP@0.5": None if math.isnan(m) else round(m, 4),
            "AP@0.5": {
                c: (None if math.isnan(a) else round(float(a), 4))
                for c, a in zip(cats, ap, strict=True)
            },
            "gt_instances": {c: int(n) for c, n in zip(cats, n_gt, strict=True)},
            "scenes": list(self.scenes),
            "views": len(self.records),
            "seconds": round(time.perf_counter() - self.t0, 2),
        }
        return res, stack_slots(self.slot_rows)


def _export_slots(
    logits: Tensor, boxes: Tensor, width: int, height: int, sigmoid: bool
) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`export_rows` decides on, before its threshold: per class the best query's
    probability (C,) and box (C, 4 xyxy px)."""
    probs = class_probs(logits, sigmoid)  # (Q, C)
    best_q = probs.argmax(0)
    best_p = probs.gather(0, best_q[None]).squeeze(0)
    xyxy = _cxcywh_to_xyxy_pixels(boxes[best_q], width, height)
    return best_p.float().cpu().numpy(), xyxy.cpu().numpy()


def export_thresholds(
    provenance: dict[str, Any], categories: list[str], override: float | None = None
) -> tuple[float | np.ndarray, str]:
    """The export's thresholds for a saved detector and how they were set: ``override`` (one
    threshold for every class: ``--score-threshold`` or a config's explicit
    ``score_threshold``), else the per-class ones chosen on val (``thresholds`` in its
    provenance, :func:`calibrate`), else the single one its training config named, else
    :data:`DEFAULT_SCORE_THRESHOLD`."""
    if override is not None:
        return float(override), f"{override:g} for every class (set)"
    rec = provenance.get("thresholds")
    if isinstance(rec, dict) and rec.get("per_class"):
        return threshold_vector(rec, categories), f"per-class, chosen on {rec.get('split', 'val')}"
    t = (provenance.get("config") or {}).get("score_threshold")
    if t is not None and "thresholds" not in provenance:
        # A detector saved before thresholds were chosen recorded the old default here.
        return float(t), f"{float(t):g} for every class (not chosen on val)"
    return DEFAULT_SCORE_THRESHOLD, f"{DEFAULT_SCORE_THRESHOLD:g} for every class (none chosen)"


def calibrate(
    val: SlotScores,
    categories: list[str],
    test: SlotScores | None = None,
    min_positives: int = 20,
) -> dict[str, Any]:
    """Choose the export thresholds on the val slots (:func:`slots.choose_thresholds`) and report
    the slots' precision / recall / F1 they give on val and, for reading only, on ``test``."""
    rec = choose_thresholds(val, categories, min_positives)
    rec["split"] = "val"
    vec = threshold_vector(rec, categories)
    rec["val"] = slot_report(val, categories, vec)
    if test is not None:
        rec["test"] = slot_report(test, categories, vec)
    return rec


DETR_WEIGHTS = "weights/detr"
"""Where a dataset keeps its trained detector, relative to ROOT."""


def _request(cfg: PerceptionConfig, train: list[str], meta: dict[str, Any]) -> dict[str, Any]:
    """What determines trained DETR weights (they are reused only if all of it matches)."""
    d = _cfg_dict(cfg.detr)
    # Export-, eval- and logging-only settings do not change the weights.
    for k in ("score_threshold", "eval_splits", "choose_thresholds", "log_every", "curve_every",
              "curve_views"):  # fmt: skip
        d.pop(k)
    if d["levels"] == [2, 3, 4]:
        d.pop("levels")  # the default, so detectors saved before the field existed are reused
    for k in ("dense_aux", "zoom"):
        if d[k] == 0.0:
            d.pop(k)  # likewise
    if not d["channels_last"]:
        d.pop("channels_last")  # likewise
    if d["rooms_per_type"] == 0:
        d.pop("rooms_per_type")  # likewise; room_views means nothing then
        d.pop("room_views")
    if d["centers_steps"] == 0:
        d.pop("centers_steps")  # likewise
        d.pop("centers_lr")
    return {"scenes": train, "categories": list(meta["categories"]), "config": d, "seed": cfg.seed}


def _centers_backbone(
    train_dirs: list[Path],
    categories: list[str],
    min_px: int,
    cfg: DetrTrainConfig,
    device: torch.device,
    seed: int,
    log: Any,
) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """``DetrTrainConfig.centers_steps``: a ResNet-18 pretrained on dense object centres in the
    detector's training views: its state dict and provenance (less the scene and category
    lists, which the detector's provenance holds)."""
    from cogrnav.perception.centers import pretrain_centers
    from cogrnav.perception.resnet import bf16_supported

    if cfg.inputs != "pixels" or cfg.init_from is not None:
        raise ValueError(
            f"DetrTrainConfig.centers_steps={cfg.centers_steps} pretrains the backbone the "
            "detector trains on pixels: it needs inputs='pixels' and no init_from (or "
            "centers_steps=0)"
        )
    if log is not None:
        log(f"detr: pretraining the backbone on object centres for {cfg.centers_steps} steps")
    resnet, prov = pretrain_centers(
        train_dirs, categories, min_px, cfg.centers_steps, cfg.batch_size, cfg.centers_lr,
        cfg.image_size, seed, device, log=log,
        bf16=bool(cfg.train_bf16 and bf16_supported(device)),
    )  # fmt: skip
    prov.pop("scenes", None)
    prov.pop("categories", None)
    return {k: v.detach().cpu() for k, v in resnet.state_dict().items()}, prov


def train_or_reuse(
    root: Path,
    meta: dict[str, Any],
    scene_names: list[str] | None,
    cfg: PerceptionConfig,
    backbone_sd: dict[str, Tensor] | None,
    log: Any = None,
    force: bool = False,
    evaluate: bool = True,
) -> dict[str, Any]:
    """Train DETR on the dataset's TRAIN scenes, evaluate it on ``cfg.detr.eval_splits``, save it
    under ``ROOT/weights/detr``; or reuse a saved detector trained with the same request.

    ``evaluate=False`` saves (or reuses) the detector without the held-out passes: the caller
    scores it and chooses its thresholds itself (:mod:`cogrnav.perception.onepass`)."""
    from cogrnav.perception.data import min_pixels_of, resolve_device, split_scenes

    root = Path(root)
    wdir = root / DETR_WEIGHTS
    train = split_scenes(meta, "train", scene_names)
    request = _request(cfg, train, meta)
    prov_path = wdir / PROVENANCE_FILE
    if not force and prov_path.exists():
        old = json.loads(prov_path.read_text())
        if old.get("request") == request:
            if log is not None:
                log(f"detr: reusing {wdir} (same training request)")
            if (
                evaluate
                and "thresholds" not in old
                and cfg.detr.picks_thresholds
                and split_scenes(meta, "val", scene_names)
            ):
                # Saved before thresholds were chosen on val: choose them once, now.
                if log is not None:
                    log("detr: the saved detector has no export thresholds; choosing them on val")
                return calibrate_saved(root, meta, scene_names, cfg.device, cfg.batch_size, log)
            return dict(old)
    device = resolve_device(cfg.device)
    categories = list(meta["categories"])
    min_px = min_pixels_of(meta)
    val = split_scenes(meta, "val", scene_names)
    train_dirs = [root / s for s in train]
    what = f"{len(train)} training scenes"
    rooms: dict[str, Any] | None = None
    renders = meta.get("generator", "synthetic") == "synthetic"
    if cfg.detr.rooms_per_type > 0 and not renders:
        # Real AI2-THOR or the lineage's release: no embedded world to render more rooms with.
        what += f" (rooms_per_type ignored: generator {meta.get('generator')!r} cannot render)"
    if cfg.detr.rooms_per_type > 0 and renders:
        from cogrnav.perception.rooms import ensure_detector_rooms

        if cfg.detr.inputs != "pixels":
            raise ValueError(
                f"DetrTrainConfig.rooms_per_type={cfg.detr.rooms_per_type} renders rooms as "
                "pixels, which have no stored ResNet-18 maps: it needs inputs='pixels' (or "
                "rooms_per_type=0)"
            )

        train_dirs, rooms = ensure_detector_rooms(
            root, meta, cfg.detr.rooms_per_type, cfg.detr.room_views, cfg.seed,
            workers=os.cpu_count() or 1, log=log,
        )  # fmt: skip
        what = (
            f"{rooms['views']:,} views of {len(train_dirs)} training rooms "
            f"({rooms['render_seconds']:.0f} s to render {rooms['rendered_now']} of them)"
        )
    centers: dict[str, Any] | None = None
    dense = cfg.detr.arch in DENSE_ARCHS
    if cfg.detr.channels_last and not dense:
        raise ValueError(
            f"DetrTrainConfig.channels_last is for the dense archs {DENSE_ARCHS}; arch "
            f"{cfg.detr.arch!r} always trains channels-last (fast_layout)"
        )
    if cfg.detr.centers_steps > 0 and not dense:  # the dense archs refuse them below
        backbone_sd, centers = _centers_backbone(
            train_dirs, categories, min_px, cfg.detr, device, cfg.seed, log
        )
    if log is not None:
        log(
            f"detr: training on {what} for {cfg.detr.steps} steps "
            f"({cfg.detr.image_size}px, batch {cfg.detr.batch_size}, {device})"
        )
    if dense:
        from cogrnav.perception.centernet import train_centernet

        # From random weights, as measured: the dataset's ResNet-18 is not used.
        model, prov = train_centernet(
            train_dirs, categories, min_px, cfg.detr, device, cfg.seed, log,
            curve_dirs=[root / s for s in val],
        )  # fmt: skip
    else:
        model, prov = train_detr(
            train_dirs, categories, min_px, cfg.detr, device, cfg.seed, backbone_sd, log,
            curve_dirs=[root / s for s in val],
        )  # fmt: skip
    if cfg.detr.rooms_per_type > 0 and not renders:
        prov["detector_rooms_ignored"] = f"generator {meta.get('generator')!r} cannot render"
    if centers is not None:
        prov["backbone_init"] = f"centre-pretrained ResNet-18 ({cfg.detr.centers_steps} steps)"
        prov["backbone_centers"] = centers
        # The goal's clock: the backbone's pretraining is part of the detector's training.
        prov["seconds_with_centers"] = round(prov["seconds"] + centers["seconds"], 2)
    if rooms is not None:
        prov["detector_rooms"] = rooms
        # The goal's clock (docs/perception.md): rendering the rooms is part of training.
        prov["seconds_with_rooms"] = round(
            prov.get("seconds_with_centers", prov["seconds"]) + rooms["render_seconds"], 2
        )
    prov["request"] = request
    prov["eval"] = {}
    slots: dict[str, SlotScores] = {}
    # Val is scored for the export thresholds even when its mAP is not asked for.
    choose = cfg.detr.picks_thresholds
    splits = list(cfg.detr.eval_splits)
    if choose and "val" not in splits:
        splits.append("val")
    for split in splits if evaluate else []:
        scenes = split_scenes(meta, split, scene_names)
        if not scenes:
            continue
        res, slots[split] = evaluate_with_slots(
            model, [root / s for s in scenes], categories, min_px, cfg.detr.image_size, device,
            cfg.batch_size, cfg.detr.inputs, bool(prov["train_bf16"]),
        )  # fmt: skip
        if split in cfg.detr.eval_splits:
            prov["eval"][split] = res
            if log is not None:
                log(f"detr: {split} mAP@0.5 = {res['mAP@0.5']} on {res['views']} views")
    if choose and evaluate:  # an explicit threshold is used as it is
        _add_thresholds(prov, slots, categories, log)
    save_detr(model, wdir, prov)
    return prov


def _add_thresholds(
    prov: dict[str, Any], slots: dict[str, SlotScores], categories: list[str], log: Any
) -> None:
    """``prov["thresholds"]`` from val slots (:func:`calibrate`); None, with a warning, when the
    detector finds nothing there, and left out without a val split (the export then uses the
    config's single threshold, and says so)."""
    if "val" not in slots:
        return
    try:
        prov["thresholds"] = calibrate(slots["val"], categories, slots.get("test"))
    except ValueError as e:
        prov["thresholds"] = None  # tried: a reused detector is not re-tried on every bake
        if log is not None:
            log(f"detr: export thresholds not chosen: {e}")
        return
    if log is not None:
        rep = prov["thresholds"]["val"]
        log(
            f"detr: export thresholds chosen on val: slot F1 {rep['micro']['f1']}, "
            f"{rep['written_per_view']} detections a view ({rep['present_per_view']} present)"
        )


def calibrate_saved(
    root: Path,
    meta: dict[str, Any],
    scene_names: list[str] | None = None,
    device: str = "cpu",
    batch_size: int = 32,
    log: Any = None,
    weights: Path | None = None,
) -> dict[str, Any]:
    """Choose the export thresholds of the detector saved in ``weights`` (default
    ``ROOT/weights/detr``) on the dataset's val views, report them on its test views, and write
    them into its provenance (atomically). Returns the updated provenance."""
    from cogrnav.offline.io import write_json_atomic
    from cogrnav.perception.data import min_pixels_of, resolve_device, split_scenes

    root = Path(root)
    wdir = Path(weights) if weights is not None else root / DETR_WEIGHTS
    dev = resolve_device(device)
    model, prov = load_detr(wdir, dev)
    categories = list(meta["categories"])
    if list(prov.get("categories", categories)) != categories:
        raise ValueError(
            f"{wdir / PROVENANCE_FILE}: the detector's categories differ from "
            f"{root / 'dataset.json'}'s; it was trained for another dataset"
        )
    slots: dict[str, SlotScores] = {}
    for split in ("val", "test"):
        scenes = split_scenes(meta, split, scene_names)
        if not scenes:
            continue
        _, slots[split] = evaluate_with_slots(
            model, [root / s for s in scenes], categories, min_pixels_of(meta),
            int(prov["config"]["image_size"]), dev, batch_size, inputs_of(prov),
            bool(prov.get("train_bf16", False)),
        )  # fmt: skip
    if "val" not in slots:
        raise ValueError(f"{root / 'dataset.json'}: no val split to choose the thresholds on")
    prov.pop("thresholds", None)
    _add_thresholds(prov, slots, categories, log)  # None when the detector finds nothing
    write_json_atomic(wdir / PROVENANCE_FILE, prov, indent=1)
    return prov
