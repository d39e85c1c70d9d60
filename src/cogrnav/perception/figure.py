"""A picture of what a saved detector gives the agent, against the ground truth.

``cogrnav detector show`` draws a grid of views of one split. In each view, every class slot
the export would write (the class's best query, at or above its export threshold: exactly the
rows of ``detr_features_22cls.hdf5``) is drawn as a box with its class and score: green when it
lies on a gt box of its class (IoU >= 0.5, the slot rule of :mod:`cogrnav.perception.slots`),
red when it does not. The gt boxes of classes present but not hit are drawn dashed in yellow:
what the agent does not see. mAP says how much is missed; this shows what.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cogrnav.perception.data import SceneImages
from cogrnav.perception.slots import view_slots

_LABEL_BOX = {"facecolor": "black", "alpha": 0.55, "pad": 0.6, "linewidth": 0}
"""Behind each label: the bright box colours stay readable on light walls."""


@dataclass
class ViewOutcome:
    """One view's export slots against its ground truth (class indices)."""

    hits: np.ndarray
    """Classes written on a gt box of their class."""
    false: np.ndarray
    """Classes written elsewhere (no gt box of the class at IoU >= 0.5)."""
    missed: np.ndarray
    """Classes present in the view but not hit."""


def view_outcome(
    best_p: np.ndarray,
    best_boxes: np.ndarray,
    thresholds: float | np.ndarray,
    gt_boxes: np.ndarray,
    gt_labels: np.ndarray,
) -> ViewOutcome:
    """Hits, false alarms and misses of one view from its per-class best probability ``(C,)``
    and box ``(C, 4)`` xyxy px, the export thresholds (one, or ``(C,)``) and its gt."""
    written = best_p >= np.asarray(thresholds, dtype=np.float64)
    match, present = view_slots(best_p, best_boxes, gt_boxes, gt_labels)
    hit = written & match
    return ViewOutcome(
        np.flatnonzero(hit), np.flatnonzero(written & ~match), np.flatnonzero(present & ~hit)
    )


def pick_views(
    scene_dirs: list[Path], categories: list[str], min_pixels: int, n: int
) -> list[tuple[Path, str]]:
    """``n`` fixed views: an equal share from each scene (the first scenes take the remainder),
    evenly spaced over its views that hold at least one gt box (an empty view shows nothing)."""
    per_scene: list[list[tuple[Path, str]]] = []
    for d in scene_dirs:
        with SceneImages(d) as s:
            keys = [(d, k) for k in s.keys if len(s.boxes(k, categories, min_pixels).labels)]
        if keys:
            per_scene.append(keys)
    out: list[tuple[Path, str]] = []
    left = n
    for i, keys in enumerate(per_scene):
        share = min(len(keys), -(-left // (len(per_scene) - i)))  # ceil of what is left
        if share < 1:
            continue
        idx = np.unique(np.linspace(0, len(keys) - 1, share).round().astype(int))
        out += [keys[int(j)] for j in idx]
        left -= len(idx)
    return out


def draw_detections(
    model: Any,
    items: list[tuple[Path, str]],
    categories: list[str],
    min_pixels: int,
    image_size: int,
    thresholds: float | np.ndarray,
    how: str,
    out: Path,
    cols: int = 4,
    device: torch.device | None = None,
    amp: bool = False,
    title: str = "",
) -> dict[str, Any]:
    """Draw ``items`` (scene dir, key) with the detector's export slots into the PNG ``out``.

    Returns the counts over the drawn views (``hits``, ``false``, ``missed``, ``views``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from cogrnav.perception.detr import _export_slots, subset_outputs, uses_sigmoid

    if not items:
        raise ValueError("no views to draw (the split has no view with a gt box)")
    device = device or torch.device("cpu")
    sig = uses_sigmoid(model)
    cols = max(1, min(cols, len(items)))
    rows = (len(items) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.4 * rows + 0.6), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    counts = {"hits": 0, "false": 0, "missed": 0, "views": 0}
    i = 0
    model.eval()
    for s, keys, outputs in subset_outputs(model, items, image_size, device, amp):
        w, h = s.image_size()
        for j, k in enumerate(keys):
            best_p, best_b = _export_slots(outputs.logits[j], outputs.pred_boxes[j], w, h, sig)
            gt = s.boxes(k, categories, min_pixels)
            o = view_outcome(best_p, best_b, thresholds, gt.boxes, gt.labels)
            ax = axes.flat[i]
            ax.imshow(s.image(k), interpolation="nearest")
            for c in o.missed:
                for x0, y0, x1, y1 in gt.boxes[gt.labels == c]:
                    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.2,
                                           ls="--", ec="yellow"))  # fmt: skip
                    ax.text(x0, y1 + 1, categories[c], color="yellow", fontsize=6, va="top",
                            bbox=_LABEL_BOX)  # fmt: skip
            for c, colour in [(c, "lime") for c in o.hits] + [(c, "#ff5050") for c in o.false]:
                x0, y0, x1, y1 = best_b[c]
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.4,
                                       ec=colour))  # fmt: skip
                ax.text(x0, y0 - 1, f"{categories[c]} {best_p[c]:.2f}", color=colour,
                        fontsize=6, va="bottom", bbox=_LABEL_BOX)  # fmt: skip
            ax.set_title(f"{s.scene_dir.name} {k}", fontsize=6)
            counts["hits"] += len(o.hits)
            counts["false"] += len(o.false)
            counts["missed"] += len(o.missed)
            counts["views"] += 1
            i += 1
    fig.suptitle(
        f"{title}green: written on a gt box of its class (IoU >= 0.5); red: written elsewhere; "
        f"yellow dashed: present, not seen\n{counts['hits']} hits, {counts['false']} false, "
        f"{counts['missed']} missed in {counts['views']} views; export thresholds: {how}",
        fontsize=8,
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return counts
