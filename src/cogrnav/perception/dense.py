"""Dense one-to-many supervision of RT-DETR's encoder proposals (a training-only loss).

RT-DETR picks its decoder queries from the encoder: every token of the fused multi-scale map
(28x28 + 14x14 + 7x7 at 224 px) gets class logits (``enc_score_head``) and a box
(``enc_bbox_head`` + its anchor), and the top-scoring tokens become the queries. As published,
only the selected tokens are supervised, one-to-one (Hungarian), so in a short schedule the
backbone and the encoder learn from a handful of matched boxes per image. The DETR family's
answer to slow convergence is a *hybrid* assignment: keep the one-to-one loss that makes the
decoder's set prediction duplicate-free, and add a one-to-many loss with a dense assigner during
training only (H-DETR, Jia et al., CVPR 2023; Co-DETR, Zong et al., ICCV 2023, which supervises
the encoder with ATSS/FCOS-style heads). Here that loss goes straight onto RT-DETR's own
encoder heads, so no module is added and the trained model is a plain
``RTDetrForObjectDetection`` whose inference is unchanged.

The assigner is FCOS's (Tian et al., 2019) with centre sampling: a token is a positive of a gt
box when its cell centre lies inside the box, within ``radius`` strides of the box centre, on a
level whose size range holds the box's longer side; the token whose cell holds the box centre
on the finest level allowed is always a positive (CenterNet-style), so that boxes narrower than
a stride -- most of this world's small targets -- get one too. A token claimed by several boxes
goes to the smallest. Losses are RT-DETR's own: varifocal on the class logits (IoU-aware
targets), L1 and GIoU on the boxes, each normalised by the number of positives.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import torch
import torch.nn.functional as F
from torch import Tensor

RADIUS = 1.5
"""Centre sampling radius, in strides of the token's level (FCOS's 1.5)."""


def token_grid(
    shapes: Sequence[tuple[int, int]], image_size: int
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The encoder tokens in RT-DETR's flattening order (level by level, row-major).

    Returns cell centres ``(N, 2)`` in pixels (x, y), each token's level ``(N,)`` (0 = finest),
    its stride in pixels ``(N,)`` and the per-level allowed range of a box's longer side
    ``(L, 2)`` in pixels: the finest level takes boxes up to 8 strides, the coarsest from 2
    strides up, the levels between both bounds (overlapping, as FCOS's ranges do). Cached per
    (shapes, size): every training step asks for the same grid. Do not modify the results.
    """
    return _token_grid(tuple((int(h), int(w)) for h, w in shapes), image_size)


@lru_cache(maxsize=16)
def _token_grid(
    shapes: tuple[tuple[int, int], ...], image_size: int
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    cs, lv, st, ranges = [], [], [], []
    n = len(shapes)
    for i, (h, w) in enumerate(shapes):
        stride = image_size / w
        ys, xs = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
        c = torch.stack(
            [(xs.flatten() + 0.5) * image_size / w, (ys.flatten() + 0.5) * image_size / h], 1
        )
        cs.append(c)
        lv.append(torch.full((h * w,), i, dtype=torch.long))
        st.append(torch.full((h * w,), stride))
        lo = 0.0 if i == 0 else 2.0 * stride
        hi = float("inf") if i == n - 1 else 8.0 * stride
        ranges.append([lo, hi])
    return torch.cat(cs), torch.cat(lv), torch.cat(st), torch.tensor(ranges)


def assign(
    boxes: Tensor, shapes: list[tuple[int, int]], image_size: int, radius: float = RADIUS
) -> Tensor:
    """Dense one-to-many assignment of one image's gt boxes to encoder tokens.

    boxes ``(G, 4)`` normalised cxcywh (transformers' label format). Returns ``(N,)`` long: the
    index of the gt box each token is a positive of, or -1 for a negative.
    """
    centres, level, stride, ranges = token_grid(shapes, image_size)
    n = centres.shape[0]
    out = torch.full((n,), -1, dtype=torch.long)
    if boxes.numel() == 0:
        return out
    b = boxes.detach().float().cpu() * image_size  # (G, 4) pixels
    cx, cy, bw, bh = b.unbind(1)
    x0, y0, x1, y1 = cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2
    side = torch.maximum(bw, bh)  # (G,)
    px, py = centres[:, :1], centres[:, 1:]  # (N, 1)
    inside = (px > x0) & (px < x1) & (py > y0) & (py < y1)  # (N, G)
    r = (radius * stride)[:, None]
    near = ((px - cx).abs() <= r) & ((py - cy).abs() <= r)
    lo, hi = ranges[level, 0][:, None], ranges[level, 1][:, None]
    scale_ok = (side >= lo) & (side <= hi)  # (N, G)
    pos = inside & near & scale_ok
    # The cell holding each box centre on the finest level whose range allows the box (the
    # ranges overlap and cover every size, so there is always one).
    allowed = (side[:, None] >= ranges[None, :, 0]) & (side[:, None] <= ranges[None, :, 1])
    first = allowed.float().argmax(1)  # (G,)
    hw = torch.tensor(shapes)[first]  # (G, 2)
    starts = torch.tensor([0] + [h * w for h, w in shapes]).cumsum(0)[first]
    col = (cx / image_size * hw[:, 1]).floor().long().clamp(min=0).minimum(hw[:, 1] - 1)
    row = (cy / image_size * hw[:, 0]).floor().long().clamp(min=0).minimum(hw[:, 0] - 1)
    pos[starts + row * hw[:, 1] + col, torch.arange(b.shape[0])] = True
    area = (bw * bh)[None, :].expand(n, -1)
    cost = torch.where(pos, area, torch.full_like(area, float("inf")))
    best = cost.argmin(1)
    has = pos.any(1)
    out[has] = best[has]
    return out


def _xyxy(b: Tensor) -> Tensor:
    cx, cy, w, h = b.unbind(-1)
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], -1)


def paired_giou(a: Tensor, b: Tensor) -> tuple[Tensor, Tensor]:
    """IoU and generalised IoU of paired cxcywh boxes ``(P, 4)`` -> ``(P,)``, ``(P,)``."""
    a, b = _xyxy(a), _xyxy(b)
    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    lt, rb = torch.maximum(a[:, :2], b[:, :2]), torch.minimum(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(1)
    union = area_a + area_b - inter
    iou = inter / union.clamp(min=1e-7)
    elt, erb = torch.minimum(a[:, :2], b[:, :2]), torch.maximum(a[:, 2:], b[:, 2:])
    hull = (erb - elt).clamp(min=0).prod(1)
    return iou, iou - (hull - union) / hull.clamp(min=1e-7)


def dense_loss(
    logits: Tensor,
    coord_logits: Tensor,
    labels: list[dict[str, Tensor]],
    shapes: list[tuple[int, int]],
    image_size: int,
    alpha: float = 0.75,
    gamma: float = 2.0,
    weight_l1: float = 5.0,
    weight_giou: float = 2.0,
) -> tuple[Tensor, dict[str, float]]:
    """The one-to-many loss on every encoder token (see the module docstring).

    logits ``(B, N, C)`` = ``enc_outputs_class``; coord_logits ``(B, N, 4)`` =
    ``enc_outputs_coord_logits`` (box logits, anchors included); labels = the detector's
    targets (``class_labels`` (G,), ``boxes`` (G, 4) cxcywh). Returns the loss (a scalar, in
    float32) and its parts. RT-DETR's weights: varifocal 1 (its alpha 0.75, gamma 2), L1 5,
    GIoU 2.
    """
    bsz, n, c = logits.shape
    if sum(h * w for h, w in shapes) != n:
        raise ValueError(f"dense_loss: {n} encoder tokens, but the level shapes {shapes} give "
                         f"{sum(h * w for h, w in shapes)}")  # fmt: skip
    logits = logits.float()
    boxes = coord_logits.float().sigmoid()
    target = torch.zeros_like(logits)
    pred_pos, gt_pos, rows, cols, cls = [], [], [], [], []
    for i, lab in enumerate(labels):
        a = assign(lab["boxes"], shapes, image_size).to(logits.device)
        idx = torch.nonzero(a >= 0).flatten()
        if idx.numel() == 0:
            continue
        g = a[idx]
        pred_pos.append(boxes[i, idx])
        gt_pos.append(lab["boxes"].to(boxes)[g])
        rows.append(torch.full_like(idx, i))
        cols.append(idx)
        cls.append(lab["class_labels"].to(logits.device)[g])
    num = max(1, sum(int(x.numel()) for x in cols))
    if not cols:  # no gt in the batch: every token is a negative
        loss_vfl = F.binary_cross_entropy_with_logits(
            logits, target, weight=alpha * logits.sigmoid().detach().pow(gamma), reduction="sum"
        )
        return loss_vfl / num, {"dense_vfl": float(loss_vfl.detach()) / num, "dense_pos": 0.0}
    pb, gb = torch.cat(pred_pos), torch.cat(gt_pos)
    r, k, y = torch.cat(rows), torch.cat(cols), torch.cat(cls)
    iou, giou = paired_giou(pb, gb)
    target[r, k, y] = iou.detach().clamp(min=0.0)
    prob = logits.sigmoid().detach()
    onehot = torch.zeros_like(logits)
    onehot[r, k, y] = 1.0
    weight = alpha * prob.pow(gamma) * (1 - onehot) + target
    loss_vfl = F.binary_cross_entropy_with_logits(logits, target, weight=weight, reduction="sum")
    loss_l1 = (pb - gb).abs().sum()
    loss_giou = (1 - giou).sum()
    loss = (loss_vfl + weight_l1 * loss_l1 + weight_giou * loss_giou) / num
    parts = {
        "dense_vfl": float(loss_vfl.detach()) / num,
        "dense_l1": float(loss_l1.detach()) / num,
        "dense_giou": float(loss_giou.detach()) / num,
        "dense_pos": num / bsz,
    }
    return loss, parts
