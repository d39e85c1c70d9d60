"""``cogrnav.perception.ap`` against the reference implementation, pycocotools' COCOeval.

COCOeval is run at one IoU threshold (0.5), area range ``all`` and 100 detections per image, so
its per-class AP is exactly COCO's 101-point AP@0.5: ``interpolation="coco101"`` must equal it,
and the default all-point (VOC) AP must lie within 0.01 of it (a bound that holds for any input).
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from cogrnav.perception.ap import ImageDetections, box_iou, mean_average_precision

NUM_CLASSES = 6
SIZE = 300.0


def _random_box(rng: np.random.Generator) -> np.ndarray:
    w, h = rng.uniform(8, 120, size=2)
    x0, y0 = rng.uniform(0, SIZE - w), rng.uniform(0, SIZE - h)
    return np.array([x0, y0, x0 + w, y0 + h])


def _jitter(rng: np.random.Generator, box: np.ndarray, scale: float) -> np.ndarray:
    w, h = box[2] - box[0], box[3] - box[1]
    out = box + rng.normal(0, scale, size=4) * np.array([w, h, w, h])
    out = np.clip(out, 0, SIZE)
    out[2:] = np.maximum(out[2:], out[:2] + 1.0)  # keep a positive width and height
    return out


def random_problem(seed: int, n_images: int = 12) -> list[ImageDetections]:
    """Noisy, duplicated, mislabelled and stray detections; empty images; odd classes.

    Class 4 has ground truth but is never predicted (AP 0); class 5 is only predicted (no gt,
    AP NaN); every third image has no ground truth at all.
    """
    rng = np.random.default_rng(seed)
    images = []
    for i in range(n_images):
        n_gt = 0 if i % 3 == 2 else int(rng.integers(1, 7))
        gt_boxes = np.array([_random_box(rng) for _ in range(n_gt)]).reshape(-1, 4)
        gt_labels = rng.integers(0, 5, size=n_gt)
        boxes, labels = [], []
        for b, c in zip(gt_boxes, gt_labels, strict=True):
            for _ in range(int(rng.choice([0, 1, 1, 1, 2]))):  # missed, found, or duplicated
                boxes.append(_jitter(rng, b, float(rng.choice([0.03, 0.15, 0.3]))))
                labels.append(int(c) if rng.random() < 0.85 else int(rng.integers(0, 4)))
        for _ in range(int(rng.integers(0, 5))):  # strays, including the gt-less class 5
            boxes.append(_random_box(rng))
            labels.append(int(rng.choice([0, 1, 2, 3, 5])))
        labels_arr = np.array(labels, dtype=np.int64)
        keep = labels_arr != 4  # class 4 is never predicted
        images.append(
            ImageDetections(
                boxes=np.array(boxes).reshape(-1, 4)[keep],
                scores=rng.uniform(0.01, 1.0, size=len(labels))[keep],
                labels=labels_arr[keep],
                gt_boxes=gt_boxes,
                gt_labels=gt_labels,
            )
        )
    return images


def _xywh(b: np.ndarray) -> list[float]:
    return [float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])]


def coco_ap50(images: list[ImageDetections], num_classes: int) -> np.ndarray:
    """Per-class AP@0.5 from pycocotools (NaN where a class has no ground truth)."""
    gt_anns, dets = [], []
    for i, im in enumerate(images):
        for b, c in zip(im.gt_boxes, im.gt_labels, strict=True):
            xywh = _xywh(b)
            gt_anns.append(
                {
                    "id": len(gt_anns) + 1,  # COCOeval treats matched gt id 0 as unmatched
                    "image_id": i,
                    "category_id": int(c) + 1,
                    "bbox": xywh,
                    "area": xywh[2] * xywh[3],
                    "iscrowd": 0,
                }
            )
        for b, s, c in zip(im.boxes, im.scores, im.labels, strict=True):
            dets.append(
                {"image_id": i, "category_id": int(c) + 1, "bbox": _xywh(b), "score": float(s)}
            )
    gt = COCO()
    gt.dataset = {
        "images": [{"id": i, "width": SIZE, "height": SIZE} for i in range(len(images))],
        "annotations": gt_anns,
        "categories": [{"id": c + 1, "name": str(c)} for c in range(num_classes)],
    }
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, iouType="bbox")
        ev.params.iouThrs = np.array([0.5])
        ev.params.areaRng = [[0.0, 1e10]]
        ev.params.areaRngLbl = ["all"]
        ev.params.maxDets = [100]
        ev.params.useCats = 1
        ev.evaluate()
        ev.accumulate()
    precision = ev.eval["precision"]  # (T=1, R=101, K, A=1, M=1), -1 where a class has no gt
    assert precision.shape == (1, 101, num_classes, 1, 1)
    p = precision[0, :, :, 0, 0]
    return np.where((p > -1).all(axis=0), p.mean(axis=0), np.nan)


SEEDS = list(range(8))


def test_random_problems_cover_the_edge_cases() -> None:
    images = [im for seed in SEEDS for im in random_problem(seed)]
    assert any(len(im.gt_boxes) == 0 for im in images)
    assert not any((im.labels == 4).any() for im in images) and any(
        (im.gt_labels == 4).any() for im in images
    )
    assert any((im.labels == 5).any() for im in images)
    assert not any((im.gt_labels == 5).any() for im in images)
    # Plenty of predictions near the 0.5 IoU decision boundary, on both sides of it.
    ious = np.concatenate(
        [box_iou(im.boxes, im.gt_boxes).max(1) for im in images if len(im.gt_boxes)]
    )
    assert ((ious > 0.3) & (ious < 0.5)).sum() > 20 and ((ious >= 0.5) & (ious < 0.7)).sum() > 20


@pytest.mark.parametrize("seed", SEEDS)
def test_coco101_ap_equals_pycocotools_cocoeval(seed: int) -> None:
    images = random_problem(seed)
    ref = coco_ap50(images, NUM_CLASSES)
    m, ours, n_gt = mean_average_precision(images, NUM_CLASSES, 0.5, interpolation="coco101")
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(ref))
    assert np.isnan(ours[5]) and ours[4] == 0.0 and (n_gt[:5] > 0).all()
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9, equal_nan=True)
    assert m == pytest.approx(float(np.nanmean(ref)), abs=1e-9)
    assert 0.05 < m < 0.95  # a non-trivial problem


@pytest.mark.parametrize("seed", SEEDS)
def test_default_all_point_ap_is_within_a_hundredth_of_pycocotools(seed: int) -> None:
    images = random_problem(seed)
    ref = coco_ap50(images, NUM_CLASSES)
    _, ours, _ = mean_average_precision(images, NUM_CLASSES, 0.5)
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(ref))
    # Same envelope f(r), integral vs mean at r = k/100: |difference| <= 1/100 for any input.
    np.testing.assert_allclose(ours, ref, rtol=0, atol=0.01, equal_nan=True)
