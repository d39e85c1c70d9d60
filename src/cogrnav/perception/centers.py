"""Dense self-pretraining of the ResNet-18: per-class object centres at stride 8 (CenterNet-style).

The presence task (``resnet.pretrain_resnet``) teaches the backbone *which* categories are in a
view from one pooled vector, so its stride-8/16 stages, the ones RT-DETR reads, get almost no
signal about *where*. Here a light top-down neck over layer2-4 predicts, on the stride-8 grid
(28 x 28 at 224 px), a heatmap per category with a Gaussian peak at each gt box's centre and the
box's log width and height there (Zhou et al., "Objects as Points", 2019): the supervision the
renderer gives for free (gt boxes from the id buffer), dense, and with no transformer or
Hungarian matching, so a step costs about a third of a detector step. The neck and heads are
discarded afterwards: the result is a plain ResNet-18 in torchvision's layout.

With ``offset_weight > 0`` the head also predicts each centre's position inside its cell (as
CenterNet does), and :func:`decode_centers` reads the three maps as a detector: the probe that
measures how well this dense head alone detects (``tools/pretrain_resnet.py --eval-every``).

Shapes (B images, C categories, S = image_size / 8): input (B, 3, size, size) normalised;
heatmap logits (B, C, S, S); log-size (B, 2, S, S); offset (B, 2, S, S) or None.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cogrnav.perception.data import GtBoxes, SceneImages, to_tensor
from cogrnav.perception.resnet import ResNet18, pretrain_provenance

STRIDE = 8
"""Output stride of the heatmap: layer2's, RT-DETR's finest level."""

ExtraLoss = Callable[
    [Tensor, Tensor, tuple[Tensor, Tensor, Tensor | None], list[dict[str, Tensor]]], Tensor
]
"""``extra_loss(p, c2, (heat, size, offset), targets) -> loss`` of :func:`pretrain_centers`."""


class CenterHead(nn.Module):
    """Top-down neck over ResNet-18 layer2/3/4 (128/256/512 ch) and the CenterNet heads: heatmap,
    log box size and, with ``offset``, the centre's (x, y) position inside its cell."""

    def __init__(self, num_classes: int, width: int = 128, offset: bool = False) -> None:
        super().__init__()
        self.lat2 = nn.Conv2d(128, width, 1)
        self.lat3 = nn.Conv2d(256, width, 1)
        self.lat4 = nn.Conv2d(512, width, 1)
        self.smooth = nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True))
        self.heat = nn.Conv2d(width, num_classes, 1)
        self.size = nn.Conv2d(width, 2, 1)
        # CenterNet's prior: every cell starts at p = 0.1, so the focal loss is not swamped by
        # the ~99.9 % negative cells in the first steps.
        assert self.heat.bias is not None
        nn.init.constant_(self.heat.bias, -math.log((1 - 0.1) / 0.1))
        # Built last, so that without it every other weight is initialised as before.
        self.offset = nn.Conv2d(width, 2, 1) if offset else None

    def neck(self, c2: Tensor, c3: Tensor, c4: Tensor) -> Tensor:
        """The fused stride-8 feature map (B, width, G, G) that the heads read."""
        p = self.lat4(c4)
        p = self.lat3(c3) + F.interpolate(p, size=c3.shape[-2:], mode="nearest")
        p = self.lat2(c2) + F.interpolate(p, size=c2.shape[-2:], mode="nearest")
        return self.smooth(p)  # type: ignore[no-any-return]

    def heads(self, p: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
        """(heatmap logits, log size, offset or None) of the neck's map ``p``."""
        return self.heat(p), self.size(p), None if self.offset is None else self.offset(p)

    def forward(self, c2: Tensor, c3: Tensor, c4: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
        return self.heads(self.neck(c2, c3, c4))


def center_targets(
    gt: GtBoxes, num_classes: int, width: int, height: int, grid: int, flip: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Targets of one view on the ``grid`` x ``grid`` output (the image resized to a square).

    Returns ``heat`` (C, G, G) float32: per class, the max over its boxes of an axis-aligned
    Gaussian exp(-dx^2 / 2sx^2 - dy^2 / 2sy^2) around the box centre's cell, sx = max(0.5, w / 6)
    in cells (w the box width in cells; sy alike), exactly 1 at the centre cell;
    ``centers`` (K, 2) int64 (row, col) of each box's centre cell; ``log_size`` (K, 2) float32
    log(w, h) in cells; ``offset`` (K, 2) float32 the centre's (x, y) inside its cell, in [0, 1].
    ``flip`` mirrors the boxes, for a mirrored image.
    """
    heat = np.zeros((num_classes, grid, grid), dtype=np.float32)
    centers = np.zeros((len(gt.labels), 2), dtype=np.int64)
    log_size = np.zeros((len(gt.labels), 2), dtype=np.float32)
    offset = np.zeros((len(gt.labels), 2), dtype=np.float32)
    sx_scale, sy_scale = grid / width, grid / height
    ys, xs = np.arange(grid, dtype=np.float32), np.arange(grid, dtype=np.float32)
    for k, (c, (x0, y0, x1, y1)) in enumerate(zip(gt.labels, gt.boxes, strict=True)):
        if flip:
            x0, x1 = width - x1, width - x0
        w, h = (x1 - x0) * sx_scale, (y1 - y0) * sy_scale
        cx, cy = (x0 + x1) / 2 * sx_scale, (y0 + y1) / 2 * sy_scale
        j = min(grid - 1, max(0, int(cx)))
        i = min(grid - 1, max(0, int(cy)))
        sx, sy = max(0.5, w / 6), max(0.5, h / 6)
        g = np.exp(
            -((xs - j) ** 2)[None, :] / (2 * sx * sx) - ((ys - i) ** 2)[:, None] / (2 * sy * sy)
        )
        heat[int(c)] = np.maximum(heat[int(c)], g)
        centers[k] = (i, j)
        log_size[k] = (math.log(max(w, 1e-2)), math.log(max(h, 1e-2)))
        offset[k] = (min(1.0, max(0.0, cx - j)), min(1.0, max(0.0, cy - i)))
    return heat, centers, log_size, offset


def focal_heat_loss(logits: Tensor, target: Tensor) -> Tensor:
    """CenterNet's penalty-reduced focal loss (alpha 2, beta 4), summed and divided by the peaks.

    logits, target: (B, C, G, G); a cell is a peak where target == 1.
    """
    logits = logits.float()
    pos = target.eq(1).float()
    log_p = F.logsigmoid(logits)
    log_1p = F.logsigmoid(-logits)
    p = log_p.exp()
    pos_loss = -((1 - p) ** 2) * log_p * pos
    neg_loss = -((1 - target) ** 4) * p**2 * log_1p * (1 - pos)
    return (pos_loss.sum() + neg_loss.sum()) / pos.sum().clamp(min=1.0)


@torch.no_grad()
def decode_centers(
    heat: Tensor, size: Tensor, offset: Tensor | None, top_k: int = 100
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The head's maps as detections, per image: CenterNet's decoding (a 3 x 3 max-pool keeps the
    local peaks, then the top ``top_k`` (cell, class) pairs; no NMS).

    heat (B, C, G, G) logits, size (B, 2, G, G) log (w, h) in cells, offset (B, 2, G, G) or None
    (then the cell's middle). Returns per image ``(boxes (K, 4) xyxy, scores (K,), labels (K,))``
    with boxes in cells of the grid: multiply by ``STRIDE`` for input pixels.
    """
    logits = heat.float()
    # Peaks on the logits, not the probabilities: sigmoid saturates to ties at 1.0.
    p = torch.sigmoid(logits) * (F.max_pool2d(logits, 3, stride=1, padding=1) == logits)
    B, C, G, _ = p.shape
    scores, idx = p.reshape(B, -1).topk(min(top_k, C * G * G))
    labels, cell = idx // (G * G), idx % (G * G)
    i, j = cell // G, cell % G
    out = []
    for b in range(B):
        wh = size[b].float().exp()[:, i[b], j[b]].T  # (K, 2)
        if offset is None:
            d = torch.full_like(wh, 0.5)
        else:
            d = offset[b].float()[:, i[b], j[b]].T
        cx, cy = j[b].float() + d[:, 0], i[b].float() + d[:, 1]
        boxes = torch.stack(
            [cx - wh[:, 0] / 2, cy - wh[:, 1] / 2, cx + wh[:, 0] / 2, cy + wh[:, 1] / 2], 1
        )
        out.append((boxes.numpy(), scores[b].numpy(), labels[b].numpy()))
    return out


@torch.no_grad()
def score_centers(
    model: ResNet18,
    head: CenterHead,
    items: list[tuple[Path, str]],
    categories: list[str],
    min_pixels: int,
    image_size: int,
    device: torch.device,
    bf16: bool = False,
    iou: float = 0.5,
    batch_size: int = 32,
) -> tuple[float, dict[str, float]]:
    """mAP@``iou`` of the head as a detector (:func:`decode_centers`) on ``(scene dir, key)``
    views, scored like the detectors (``cogrnav.perception.ap``): (mAP, AP per category that has
    ground truth)."""
    from cogrnav.perception.ap import ImageDetections, mean_average_precision

    by_dir: dict[Path, list[str]] = {}
    for d, k in items:
        by_dir.setdefault(d, []).append(k)
    records: list[ImageDetections] = []
    for d, keys in by_dir.items():
        with SceneImages(d) as s:
            w, h = s.image_size()
            scale = np.array([w, h, w, h], dtype=np.float32) * STRIDE / image_size
            for i in range(0, len(keys), batch_size):
                ks = keys[i : i + batch_size]
                x = to_tensor([s.image(k) for k in ks], image_size).to(device)
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                    c2 = model.layer2_features(x)
                    c3 = model.layer3(c2)
                    maps = head(c2, c3, model.layer4(c3))
                for k, (b, sc, lb) in zip(ks, decode_centers(*maps), strict=True):
                    gt = s.boxes(k, categories, min_pixels)
                    records.append(ImageDetections(b * scale, sc, lb, gt.boxes, gt.labels))
    m, ap, _ = mean_average_precision(records, len(categories), iou)
    per = {c: round(float(a), 4) for c, a in zip(categories, ap, strict=True) if not math.isnan(a)}
    return (0.0 if math.isnan(m) else round(float(m), 4)), per


def pretrain_centers(
    scene_dirs: list[Path],
    categories: list[str],
    min_pixels: int,
    steps: int,
    batch_size: int,
    lr: float,
    image_size: int,
    seed: int,
    device: torch.device,
    log: Any = None,
    bf16: bool = False,
    warmup_steps: int = 100,
    size_weight: float = 0.1,
    offset_weight: float = 0.0,
    checkpoint_every: int = 0,
    on_checkpoint: Callable[[int, ResNet18, CenterHead], None] | None = None,
    extra: nn.Module | None = None,
    extra_lr: float = 0.0,
    extra_loss: ExtraLoss | None = None,
    channels_last: bool = False,
) -> tuple[ResNet18, dict[str, Any]]:
    """Train a ResNet-18 from random weights on dense object centres in the given training views.

    Each step samples ``batch_size`` views uniformly (seeded), mirrors each with probability 0.5
    (its targets with it), and minimises :func:`focal_heat_loss` + ``size_weight`` x L1 on the
    log box size at the centre cells, with AdamW (``lr``, weight decay 1e-4), a linear warm-up
    of ``warmup_steps`` then cosine decay to 10 %, bf16 autocast when ``bf16``. Returns the
    ResNet-18 (eval mode, ``fc`` of width C left at its initial weights) and a provenance dict.

    ``offset_weight > 0`` adds the offset head and its L1 loss (CenterNet's weight is 1).
    ``on_checkpoint(step, resnet, head)`` is called after every ``checkpoint_every`` steps and
    after the last step, with both in eval mode (they go back to training after it, except after
    the last step).

    ``extra`` (a module trained with them at ``extra_lr``, e.g. the DETR decoder of
    ``arch='centernet_detr'``) adds ``extra_loss(p, c2, maps, targets)`` to every step's loss:
    ``p`` the neck's map (B, W, G, G), ``c2`` layer2's (B, 128, G, G), ``maps`` the head's three
    outputs and ``targets`` per image ``{"class_labels": (K,), "boxes": (K, 4) cxcywh in [0, 1]}``
    of the (possibly mirrored) view, transformers' DETR target format.

    ``channels_last`` trains the trunk and heads on channels-last tensors (oneDNN's bf16
    convolutions are faster so: a step 0.83x as long on the 2-core AMD VM,
    ``benchmarks/bench_centernet_step.py``); the results differ by float rounding only, and the
    returned modules are contiguous again.
    """
    if steps < 1:
        raise ValueError("pretrain_steps must be >= 1")
    if not scene_dirs:
        raise ValueError("centre pretraining needs at least one training scene")
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    scenes = [SceneImages(d) for d in scene_dirs]
    grid = image_size // STRIDE
    C = len(categories)
    try:
        items = [(si, key) for si, s in enumerate(scenes) for key in s.keys]
        if not items:
            raise ValueError(f"no views found in training scenes {[d.name for d in scene_dirs]}")
        model = ResNet18(num_classes=C).to(device)
        head = CenterHead(C, offset=offset_weight > 0).to(device)
        layout = torch.channels_last if channels_last else torch.contiguous_format
        model.to(memory_format=layout)  # type: ignore[call-overload]
        head.to(memory_format=layout)  # type: ignore[call-overload]
        params = list(model.parameters()) + list(head.parameters())
        groups: list[dict[str, Any]] = [{"params": params, "lr": lr}]
        if extra is not None:
            if extra_loss is None:
                raise ValueError("pretrain_centers: extra needs extra_loss")
            groups.append({"params": list(extra.parameters()), "lr": extra_lr})
            params = params + groups[1]["params"]
            extra.train()
        opt = torch.optim.AdamW(groups, lr=lr, weight_decay=1e-4, foreach=True)

        def lr_at(step: int) -> float:
            if step < warmup_steps:
                return (step + 1) / warmup_steps
            t = (step - warmup_steps) / max(1, steps - warmup_steps)
            return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * t))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
        curve: list[float] = []
        heat_curve: list[float] = []
        extra_curve: list[float] = []
        model.train()
        head.train()
        for step in range(steps):
            idx = rng.integers(0, len(items), size=batch_size)
            flips = rng.random(batch_size) < 0.5
            imgs, heats, cells, sizes, offs, batch_of = [], [], [], [], [], []
            targets: list[dict[str, Tensor]] = []
            for b, (i, fl) in enumerate(zip(idx, flips, strict=True)):
                si, key = items[int(i)]
                im = scenes[si].image(key)
                if fl:
                    im = np.ascontiguousarray(im[:, ::-1])
                imgs.append(im)
                w, h = scenes[si].image_size()
                gt = scenes[si].boxes(key, categories, min_pixels)
                hm, ctr, ls, off = center_targets(gt, C, w, h, grid, bool(fl))
                if extra is not None:
                    targets.append(_detr_target(gt, w, h, bool(fl), device))
                heats.append(hm)
                cells.append(ctr)
                sizes.append(ls)
                offs.append(off)
                batch_of.append(np.full(len(ctr), b, dtype=np.int64))
            x = to_tensor(imgs, image_size).to(device).contiguous(memory_format=layout)
            target = torch.from_numpy(np.stack(heats)).to(device)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                c2 = model.layer2_features(x)
                c3 = model.layer3(c2)
                c4 = model.layer4(c3)
                p = head.neck(c2, c3, c4)
                heat, size, offset = head.heads(p)
            lh = focal_heat_loss(heat, target)
            loss = lh
            if extra_loss is not None and extra is not None:
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                    lx = extra_loss(p, c2, (heat, size, offset), targets)
                loss = loss + lx
                extra_curve.append(float(lx.detach()))
            ctr_all = np.concatenate(cells)
            if len(ctr_all):
                bi = torch.from_numpy(np.concatenate(batch_of)).to(device)
                ci = torch.from_numpy(ctr_all).to(device)
                pred = size.float()[bi, :, ci[:, 0], ci[:, 1]]  # (K, 2)
                ls_t = torch.from_numpy(np.concatenate(sizes)).to(device)
                loss = loss + size_weight * F.l1_loss(pred, ls_t)
                if offset is not None:
                    pred_off = offset.float()[bi, :, ci[:, 0], ci[:, 1]]
                    off_t = torch.from_numpy(np.concatenate(offs)).to(device)
                    loss = loss + offset_weight * F.l1_loss(pred_off, off_t)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            sched.step()
            curve.append(float(loss.detach()))
            heat_curve.append(float(lh.detach()))
            if log is not None and (step + 1) % max(1, steps // 20) == 0:
                more = f", set {np.mean(extra_curve[-20:]):.4f}" if extra_curve else ""
                log(
                    f"resnet18 centres step {step + 1}/{steps} loss {np.mean(curve[-20:]):.4f} "
                    f"(heat {np.mean(heat_curve[-20:]):.4f}{more}) "
                    f"{time.perf_counter() - t0:.0f} s"
                )
            last = step + 1 == steps
            if on_checkpoint is not None and (
                last or (checkpoint_every and (step + 1) % checkpoint_every == 0)
            ):
                model.eval()
                head.eval()
                if extra is not None:
                    extra.eval()
                on_checkpoint(step + 1, model, head)
                if not last:
                    model.train()
                    head.train()
                    if extra is not None:
                        extra.train()
        model.eval()
        model.to(memory_format=torch.contiguous_format)  # type: ignore[call-overload]
        head.to(memory_format=torch.contiguous_format)  # type: ignore[call-overload]
        if extra is not None:
            extra.eval()
    finally:
        for s in scenes:
            s.close()
    prov = pretrain_provenance(
        "centers", scene_dirs, len(items), categories, min_pixels, steps, batch_size, lr,
        image_size, seed, device, curve, t0,
    )  # fmt: skip
    prov.update(warmup_steps=warmup_steps, size_weight=size_weight, bf16=bf16)
    if channels_last:
        prov["channels_last"] = True
    if offset_weight:
        prov["offset_weight"] = offset_weight
    if extra_curve:
        prov["extra_lr"] = extra_lr
        every = max(1, len(extra_curve) // 100)
        prov["extra_loss_curve"] = [round(v, 5) for v in extra_curve[::every]]
    return model, prov


def _detr_target(gt: GtBoxes, width: int, height: int, flip: bool, device: torch.device) -> dict:
    """One view's boxes in transformers' DETR target format (cxcywh in [0, 1]), mirrored with
    the image when ``flip``."""
    b = np.asarray(gt.boxes, dtype=np.float32).reshape(-1, 4)
    x0, y0, x1, y1 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    if flip:
        x0, x1 = width - x1, width - x0
    boxes = np.stack(
        [(x0 + x1) / 2 / width, (y0 + y1) / 2 / height, (x1 - x0) / width, (y1 - y0) / height], 1
    )
    return {
        "class_labels": torch.as_tensor(np.asarray(gt.labels, dtype=np.int64), device=device),
        "boxes": torch.from_numpy(np.ascontiguousarray(boxes, dtype=np.float32)).to(device),
    }
