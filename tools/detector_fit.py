"""Fit vs generalisation of a saved RT-DETR: mAP@0.5 on training views and on held-out views.

    python tools/detector_fit.py --data runs/quick/data --splits train val --views 400
    python tools/detector_fit.py --data runs/quick/data --splits train test --iou 0.5 0.3 0.1

Scores the detector (default ROOT/weights/detr) on ``--views`` evenly spaced views of each split
(the same fixed subset rule as ``--curve-every``), two ways:

- ``queries``: the model's output, decoded as ``cogrnav detector eval`` does (top-100
  (query, class) pairs);
- ``encoder``: RT-DETR's encoder proposals alone (every token's class logits and box, before the
  decoder): the top-300 (token, class) pairs, per-class NMS at IoU 0.5, top 100. This shows what
  the dense one-to-many loss (``--dense-aux``) taught the encoder, and what the decoder adds.

A high train mAP with a low held-out one means the detector generalises poorly from the training
rooms; a low train mAP means it has not fitted them yet (more steps would help). ``--iou 0.5 0.3
0.1`` scores each at several IoU thresholds: a category that gains much below 0.5 is found but
badly placed, one that stays at 0 is not found. ``--image-size`` runs the detector at another
input size than it trained at.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from cogrnav.perception.ap import ImageDetections, box_iou, mean_average_precision
from cogrnav.perception.data import min_pixels_of
from cogrnav.perception.detr import (
    DETR_WEIGHTS,
    _curve_items,
    _cxcywh_to_xyxy_pixels,
    load_detr,
    query_predictions,
    subset_outputs,
    uses_sigmoid,
)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float = 0.5) -> np.ndarray:
    """Greedy NMS: indices of the kept boxes, best first."""
    order = np.argsort(-scores)
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        order = rest[box_iou(boxes[i : i + 1], boxes[rest])[0] < iou] if rest.size else rest
    return np.array(keep, dtype=np.int64)


def encoder_predictions(
    logits: torch.Tensor, coord_logits: torch.Tensor, width: int, height: int, top_k: int = 100
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One image's encoder proposals ``(N, C)`` logits, ``(N, 4)`` box logits -> boxes, scores,
    labels (top-300 pairs, per-class NMS 0.5, ``top_k`` best)."""
    probs = logits.float().sigmoid()
    boxes = _cxcywh_to_xyxy_pixels(coord_logits.float().sigmoid(), width, height).numpy()
    sc, idx = probs.flatten().topk(min(300, probs.numel()))
    tok = (idx // probs.shape[1]).numpy()
    lab = (idx % probs.shape[1]).numpy()
    s = sc.numpy()
    out_b, out_s, out_l = [], [], []
    for c in np.unique(lab):
        m = lab == c
        k = nms(boxes[tok[m]], s[m])
        out_b.append(boxes[tok[m]][k])
        out_s.append(s[m][k])
        out_l.append(lab[m][k])
    b, s2, lb = np.concatenate(out_b), np.concatenate(out_s), np.concatenate(out_l)
    o = np.argsort(-s2)[:top_k]
    return b[o], s2[o], lb[o]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--weights", type=Path, default=None, help="default ROOT/weights/detr")
    ap.add_argument("--splits", nargs="+", default=["train", "val"])
    ap.add_argument("--views", type=int, default=400)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--image-size",
        type=int,
        default=None,
        help="input size to run the detector at (default: the size it trained at)",
    )
    ap.add_argument("--iou", type=float, nargs="+", default=[0.5],
                    help="IoU thresholds to score at (e.g. 0.5 0.3 0.1: a category that gains "
                    "much below 0.5 is found but badly placed)")  # fmt: skip
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    meta = json.loads((args.data / "dataset.json").read_text())
    cats = list(meta["categories"])
    min_px = min_pixels_of(meta)
    model, prov = load_detr(args.weights or args.data / DETR_WEIGHTS, torch.device("cpu"))
    if not uses_sigmoid(model):
        raise SystemExit("tools/detector_fit.py reads RT-DETR's encoder proposals: an rt_detr "
                         "detector is needed")  # fmt: skip
    size = args.image_size or int(prov["config"]["image_size"])
    bf16 = bool(prov.get("train_bf16", False))
    for split in args.splits:
        items = _curve_items([args.data / s for s in meta["splits"][split]], args.views)
        recs: dict[str, list[ImageDetections]] = {"queries": [], "encoder": []}
        with torch.no_grad():
            for s, keys, out in subset_outputs(model, items, size, torch.device("cpu"), bf16):
                w, h = s.image_size()
                for j, k in enumerate(keys):
                    gt = s.boxes(k, cats, min_px)
                    q = query_predictions(out.logits[j].float(), out.pred_boxes[j].float(),
                                          w, h, True)  # fmt: skip
                    e = encoder_predictions(out.enc_outputs_class[j],
                                            out.enc_outputs_coord_logits[j], w, h)  # fmt: skip
                    recs["queries"].append(ImageDetections(*q, gt.boxes, gt.labels))
                    recs["encoder"].append(ImageDetections(*e, gt.boxes, gt.labels))
        for mode, r in recs.items():
            for thr in args.iou:
                m, ap_c, _ = mean_average_precision(r, len(cats), thr)
                per = " ".join(f"{c}:{a:.2f}" for c, a in zip(cats, ap_c, strict=True)
                               if not math.isnan(a))  # fmt: skip
                print(f"{split:5s} {mode:7s} mAP@{thr:g} {m:.4f} ({len(r)} views)  {per}",
                      flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
