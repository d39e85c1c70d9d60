"""The export's score thresholds, chosen on the val split by the F1 of its detection slots.

The export (:func:`cogrnav.perception.detr.export_rows`) writes at most one detection per class
and view: the class's best query, if its probability clears a threshold. That (view, class)
"slot" is what the agent's object graph reads, so the threshold decides how many false objects
and missed objects the agent sees. mAP does not depend on it; navigation does (measured:
docs/perception.md, "Effect on navigation").

A slot is

* a **true positive** if it is written and its box overlaps a ground-truth box of its class in
  that view at IoU >= 0.5 (the mAP's matching rule);
* a **false positive** if it is written and does not (the class is absent, or the box is wrong);
* a **false negative** if the class has a ground-truth box in the view and the slot is not a
  true positive.

F1 = 2 TP / (2 TP + FP + FN) = 2 TP / (written + present), counted over *all* slots (micro F1).
:func:`choose_thresholds` picks, on the val views, one threshold per class that together maximise
that micro F1: it starts from the best single threshold for every class and improves one class's
threshold at a time (coordinate ascent; every pass can only raise the F1), where a class may
also be switched off (threshold None: never written) when all its slots together lower the F1.
So a class's slot is written when it adds true positives at a precision above about F1 / 2, the
known optimum for F1 (Lipton et al., 2014). Classes with fewer than ``min_positives`` present
slots on val keep the single threshold, since a handful of views cannot place one.

Maximising each class's own F1 instead was tried first and is worse: a class the detector
barely finds has its own optimum at a very low threshold (Bowl: 0.045), so its many false slots
lowered the micro F1 on val from 0.494 (one threshold) to 0.425 (docs/perception.md, "Export
thresholds"). The rule was chosen on val only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cogrnav.perception.ap import box_iou

RULE = (
    "per-class thresholds maximising the micro F1 of all val slots (IoU 0.5; None = never "
    "written); classes with < {n} val positives keep the best single threshold"
)
"""How the thresholds were chosen, as recorded in the provenance (``{n}``: ``min_positives``)."""


@dataclass
class SlotScores:
    """Every (view, class) slot of a set of views, before any threshold.

    scores: (N, C) float -- the class's best query's probability;
    match: (N, C) bool -- that query's box hits a gt box of the class at IoU >= 0.5;
    present: (N, C) bool -- the class has a gt box in the view.
    """

    scores: np.ndarray
    match: np.ndarray
    present: np.ndarray

    @property
    def views(self) -> int:
        return int(self.scores.shape[0])


def view_slots(
    best_p: np.ndarray,
    best_boxes: np.ndarray,
    gt_boxes: np.ndarray,
    gt_labels: np.ndarray,
    iou_threshold: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """(match (C,), present (C,)) of one view from its per-class best probability (C,) and box
    (C, 4 xyxy px) and its ground truth (M, 4) / (M,)."""
    c = len(best_p)
    match = np.zeros(c, dtype=bool)
    present = np.zeros(c, dtype=bool)
    labels = np.asarray(gt_labels, dtype=np.int64)
    present[labels] = True
    for k in np.flatnonzero(present):
        g = np.asarray(gt_boxes)[labels == k]
        match[k] = bool(box_iou(best_boxes[k : k + 1], g).max() >= iou_threshold)
    return match, present


def stack_slots(rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> SlotScores:
    """:class:`SlotScores` from per-view ``(best_p, match, present)`` triples."""
    if not rows:
        raise ValueError("no views: cannot build slot scores")
    return SlotScores(
        np.stack([r[0] for r in rows]).astype(np.float64),
        np.stack([r[1] for r in rows]).astype(bool),
        np.stack([r[2] for r in rows]).astype(bool),
    )


def best_threshold(
    scores: np.ndarray, match: np.ndarray, n_present: int
) -> tuple[float | None, float]:
    """(threshold, F1) maximising F1 = 2 TP / (written + present) over "write every slot with
    score >= t"; (None, 0.0) when no threshold gives a true positive.

    Ties in score are kept or dropped together; of equally good thresholds the highest (fewest
    written slots) wins.
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    m = np.asarray(match, dtype=bool).ravel()
    if len(s) == 0 or n_present == 0:
        return None, 0.0
    order = np.argsort(-s, kind="stable")
    s, m = s[order], m[order]
    ctp = np.cumsum(m)
    written = np.arange(1, len(s) + 1)
    # Only the last slot of a run of equal scores is a reachable cut.
    last = np.ones(len(s), dtype=bool)
    last[:-1] = s[:-1] != s[1:]
    f1 = np.where(last, 2.0 * ctp / (written + n_present), -1.0)
    i = int(np.argmax(f1))  # first maximum = highest threshold
    if ctp[i] == 0:
        return None, 0.0
    return float(s[i]), float(f1[i])


def _cuts(scores: np.ndarray, match: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every reachable "write score >= t" cut of one class, plus "write none" first:
    (thresholds (K+1,) with NaN for none, true positives (K+1,), written (K+1,))."""
    order = np.argsort(-scores, kind="stable")
    s, m = scores[order], match[order]
    last = np.ones(len(s), dtype=bool)
    last[:-1] = s[:-1] != s[1:]
    ctp = np.cumsum(m)[last]
    written = np.arange(1, len(s) + 1)[last]
    return (
        np.concatenate([[np.nan], s[last]]),
        np.concatenate([[0], ctp]),
        np.concatenate([[0], written]),
    )


def _written_at(cuts: tuple[np.ndarray, np.ndarray, np.ndarray], t: float | None) -> int:
    """Index into :func:`_cuts` of threshold ``t`` (None = write none)."""
    thr = cuts[0]
    if t is None:
        return 0
    idx = np.flatnonzero(thr[1:] >= t)  # descending: the last cut still >= t
    return int(idx[-1]) + 1 if len(idx) else 0


def choose_thresholds(
    slots: SlotScores, categories: list[str], min_positives: int = 20, max_passes: int = 20
) -> dict[str, Any]:
    """The export's thresholds from val slots (module doc): a JSON-ready record with ``global``
    (the best single threshold), ``per_class`` {category: threshold, None = never written},
    ``fallback`` (the classes that keep the single one), the val micro F1 of both, the rule."""
    n_present = int(slots.present.sum())
    g, g_f1 = best_threshold(slots.scores, slots.match, n_present)
    if g is None:
        raise ValueError(
            f"no threshold gives a single true positive on {slots.views} views: the detector "
            "finds nothing there; train it longer (`cogrnav detector train`) before choosing"
        )
    c = len(categories)
    cuts = [_cuts(slots.scores[:, k], slots.match[:, k]) for k in range(c)]
    at = [_written_at(cuts[k], g) for k in range(c)]
    free = [k for k in range(c) if int(slots.present[:, k].sum()) >= min_positives]
    tp = np.array([cuts[k][1][at[k]] for k in range(c)], dtype=np.float64)
    wr = np.array([cuts[k][2][at[k]] for k in range(c)], dtype=np.float64)
    for _ in range(max_passes):
        changed = False
        for k in free:
            tp_o, wr_o = tp.sum() - tp[k], wr.sum() - wr[k]
            f1 = 2.0 * (tp_o + cuts[k][1]) / (wr_o + cuts[k][2] + n_present)
            best = int(np.argmax(f1))
            if f1[best] > f1[at[k]] + 1e-12:  # strict: ties keep the current cut, so it ends
                at[k], tp[k], wr[k] = best, cuts[k][1][best], cuts[k][2][best]
                changed = True
        if not changed:
            break
    per_class: dict[str, float | None] = {}
    for k, name in enumerate(categories):
        if k not in free:
            per_class[name] = g
        else:
            t = cuts[k][0][at[k]]
            # unrounded: exports compare float32 scores with it
            per_class[name] = None if np.isnan(t) else float(t)
    return {
        "rule": RULE.format(n=min_positives),
        "min_positives": int(min_positives),
        "views": slots.views,
        "global": g,
        "global_f1": round(g_f1, 4),
        "per_class_f1": round(float(2.0 * tp.sum() / (wr.sum() + n_present)), 4),
        "per_class": per_class,
        "fallback": [categories[k] for k in range(c) if k not in free],
    }


def slot_report(
    slots: SlotScores, categories: list[str], thresholds: float | np.ndarray
) -> dict[str, Any]:
    """Precision, recall and F1 of the slots written at ``thresholds`` (a float or (C,)), per
    class and over all slots (micro), and the written slots per view."""
    thr = np.broadcast_to(np.asarray(thresholds, dtype=np.float64), (slots.scores.shape[1],))
    written = slots.scores >= thr[None, :]
    tp = written & slots.match

    def prf(tp_n: int, w_n: int, p_n: int) -> dict[str, float | None]:
        return {
            "precision": round(tp_n / w_n, 4) if w_n else None,
            "recall": round(tp_n / p_n, 4) if p_n else None,
            "f1": round(2 * tp_n / (w_n + p_n), 4) if (w_n + p_n) else None,
        }

    per = {
        name: {
            **prf(int(tp[:, k].sum()), int(written[:, k].sum()), int(slots.present[:, k].sum())),
            "present": int(slots.present[:, k].sum()),
        }
        for k, name in enumerate(categories)
    }
    return {
        "views": slots.views,
        "micro": prf(int(tp.sum()), int(written.sum()), int(slots.present.sum())),
        "written_per_view": round(float(written.sum()) / max(1, slots.views), 3),
        "present_per_view": round(float(slots.present.sum()) / max(1, slots.views), 3),
        "per_class": per,
    }


def threshold_vector(record: dict[str, Any], categories: list[str]) -> np.ndarray:
    """(C,) thresholds in ``categories`` order from a :func:`choose_thresholds` record (None ->
    inf: never written); a category it lacks is an error naming it (the detector was
    calibrated for other classes)."""
    per = record.get("per_class") or {}
    missing = [c for c in categories if c not in per]
    if missing:
        raise ValueError(
            f"export thresholds lack categories {missing}: re-choose them with "
            "`cogrnav detector calibrate --data ROOT`"
        )
    return np.array(
        [np.inf if per[c] is None else float(per[c]) for c in categories], dtype=np.float64
    )
