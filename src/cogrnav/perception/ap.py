"""Average precision at an IoU threshold (PASCAL-VOC style, all-point interpolation by default).

Small and dependency-free so the detector's held-out mAP@0.5 can be computed anywhere.
``interpolation="coco101"`` gives COCO's 101-recall-point AP instead (equal to pycocotools'
COCOeval at one IoU threshold, area range ``all``; tests/test_ap_pycocotools.py checks it). The two
differ by at most 0.01 per class: both average the same monotone precision envelope over recall,
one as an integral, the other at recall 0, 0.01, ..., 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Interpolation = Literal["all", "coco101"]


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of xyxy boxes: (N, 4) x (M, 4) -> (N, M)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area_a = np.clip(a[:, 2:] - a[:, :2], 0, None).prod(-1)
    area_b = np.clip(b[:, 2:] - b[:, :2], 0, None).prod(-1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def average_precision(
    scores: np.ndarray, tp: np.ndarray, n_gt: int, interpolation: Interpolation = "all"
) -> float:
    """AP from per-detection scores and true-positive flags; NaN when there is no ground truth.

    Precision is made monotone (the envelope). ``all``: integrated over every recall step (VOC
    2010+). ``coco101``: averaged at recall 0, 0.01, ..., 1, 0 above the highest recall (COCO).
    """
    if interpolation not in ("all", "coco101"):
        raise ValueError(f"interpolation must be 'all' or 'coco101', not {interpolation!r}")
    if n_gt == 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-np.asarray(scores), kind="stable")
    hits = np.asarray(tp, dtype=np.float64)[order]
    ctp = np.cumsum(hits)
    cfp = np.cumsum(1.0 - hits)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1e-12)
    if interpolation == "coco101":
        envelope = np.maximum.accumulate(precision[::-1])[::-1]
        # pycocotools' recall thresholds and lookup (first detection reaching each recall).
        idx = np.searchsorted(recall, np.linspace(0.0, 1.0, 101), side="left")
        at = envelope[np.minimum(idx, len(recall) - 1)]
        return float(np.where(idx < len(recall), at, 0.0).mean())
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    steps = np.nonzero(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[steps + 1] - mrec[steps]) * mpre[steps + 1]))


@dataclass
class ImageDetections:
    """Predictions (any number per class) and ground truth of one image; boxes xyxy pixels."""

    boxes: np.ndarray  # (N, 4)
    scores: np.ndarray  # (N,)
    labels: np.ndarray  # (N,) int
    gt_boxes: np.ndarray  # (M, 4)
    gt_labels: np.ndarray  # (M,) int


def mean_average_precision(
    images: list[ImageDetections],
    num_classes: int,
    iou_threshold: float = 0.5,
    interpolation: Interpolation = "all",
) -> tuple[float, np.ndarray, np.ndarray]:
    """(mAP over classes that have ground truth, AP per class (C,) with NaN = no gt, gt counts (C,)).

    Per class, detections of all images are ranked by score; each is a true positive if its
    best-IoU unmatched gt box of that class in its image has IoU >= ``iou_threshold``.
    ``interpolation``: see :func:`average_precision`.
    """
    ap = np.full(num_classes, np.nan)
    n_gt = np.zeros(num_classes, dtype=np.int64)
    for c in range(num_classes):
        scores: list[float] = []
        tps: list[bool] = []
        for im in images:
            g = im.gt_boxes[im.gt_labels == c]
            n_gt[c] += len(g)
            sel = im.labels == c
            d, s = im.boxes[sel], im.scores[sel]
            if len(d) == 0:
                continue
            order = np.argsort(-s, kind="stable")
            d, s = d[order], s[order]
            used = np.zeros(len(g), dtype=bool)
            iou = box_iou(d, g) if len(g) else np.zeros((len(d), 0))
            for i in range(len(d)):
                hit = False
                if len(g):
                    cand = np.where(used, -1.0, iou[i])
                    j = int(np.argmax(cand))
                    if cand[j] >= iou_threshold:
                        used[j] = True
                        hit = True
                scores.append(float(s[i]))
                tps.append(hit)
        ap[c] = average_precision(np.array(scores), np.array(tps), int(n_gt[c]), interpolation)
    valid = ~np.isnan(ap)
    return (float(ap[valid].mean()) if valid.any() else float("nan")), ap, n_gt
