"""The export's thresholds chosen on val by slot F1 (cogrnav.perception.slots) and their use."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cogrnav.perception.slots import (
    SlotScores,
    best_threshold,
    choose_thresholds,
    slot_report,
    threshold_vector,
    view_slots,
)


def _brute_f1(scores: np.ndarray, match: np.ndarray, n_present: int, t: float) -> float:
    w = scores >= t
    tp = int((w & match).sum())
    return 2 * tp / (int(w.sum()) + n_present)


def test_best_threshold_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 40))
        scores = np.round(rng.random(n), 1)  # ties on purpose
        match = rng.random(n) < 0.5
        present = int(match.sum() + rng.integers(0, 5))
        t, f1 = best_threshold(scores, match, present)
        cands = [_brute_f1(scores, match, present, c) for c in np.unique(scores)]
        if max(cands, default=0.0) == 0.0:
            assert t is None and f1 == 0.0
            continue
        assert t is not None
        assert f1 == pytest.approx(max(cands))
        assert _brute_f1(scores, match, present, t) == pytest.approx(f1)
        # the highest of the equally good thresholds
        best = [c for c, v in zip(np.unique(scores), cands, strict=True) if v == pytest.approx(f1)]
        assert t == pytest.approx(max(best))


def test_best_threshold_prefers_precise_cut() -> None:
    # Two true hits at 0.9/0.8, then junk: the cut lands at 0.8, not at a low default.
    scores = np.array([0.9, 0.8, 0.3, 0.2, 0.15, 0.12])
    match = np.array([True, True, False, False, False, False])
    t, f1 = best_threshold(scores, match, 2)
    assert t == pytest.approx(0.8) and f1 == pytest.approx(1.0)
    assert best_threshold(scores, np.zeros(6, bool), 2) == (None, 0.0)


def test_view_slots_iou_rule() -> None:
    best_p = np.array([0.9, 0.5, 0.4])
    boxes = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [50, 50, 60, 60]], dtype=float)
    gt = np.array([[0, 0, 10, 12], [30, 30, 40, 40]], dtype=float)  # class 0 hit, class 1 missed
    match, present = view_slots(best_p, boxes, gt, np.array([0, 1]))
    assert match.tolist() == [True, False, False]
    assert present.tolist() == [True, True, False]


def _slots(rng: np.random.Generator, n: int = 400) -> SlotScores:
    # A: good (hits score high); B: noisy; Hopeless: present often, almost never hit, its
    # misses scoring high; Rare: too few positives to place a threshold.
    present = np.zeros((n, 4), bool)
    present[:, 0] = rng.random(n) < 0.5
    present[:, 1] = rng.random(n) < 0.5
    present[:, 2] = rng.random(n) < 0.5
    present[:5, 3] = True
    match = present & (rng.random((n, 4)) < 0.9)
    match[:, 2] = present[:, 2] & (rng.random(n) < 0.03)
    scores = np.where(match, 0.5 + 0.5 * rng.random((n, 4)), 0.45 * rng.random((n, 4)))
    scores[:, 1] = np.where(match[:, 1], 0.2 + 0.3 * rng.random(n), 0.35 * rng.random(n))
    scores[:, 2] = 0.6 * rng.random(n)
    return SlotScores(scores, match, present)


CATS = ["A", "B", "Hopeless", "Rare"]


def _micro_f1(slots: SlotScores, vec: np.ndarray) -> float:
    w = slots.scores >= vec[None, :]
    return 2 * int((w & slots.match).sum()) / (int(w.sum()) + int(slots.present.sum()))


def test_choose_thresholds_maximises_micro_f1() -> None:
    slots = _slots(np.random.default_rng(1))
    rec = choose_thresholds(slots, CATS, min_positives=20)
    assert rec["fallback"] == ["Rare"] and rec["per_class"]["Rare"] == rec["global"]
    assert rec["per_class"]["Hopeless"] is None  # switched off: its slots lower the F1
    vec = threshold_vector(rec, CATS)
    assert np.isinf(vec[2])
    f1 = _micro_f1(slots, vec)
    assert f1 == pytest.approx(rec["per_class_f1"], abs=1e-4)
    assert f1 >= rec["global_f1"] - 1e-9
    assert rec["global_f1"] == pytest.approx(_micro_f1(slots, np.full(4, rec["global"])), 1e-3)
    # a local optimum: no single class's other cut (or switching it off) raises the micro F1
    for k in range(3):
        for t in [np.inf, *np.unique(slots.scores[:, k])]:
            other = vec.copy()
            other[k] = t
            assert _micro_f1(slots, other) <= f1 + 1e-12
    # the per-class F1 of a class the detector finds is not worse than at the single threshold
    assert (
        slot_report(slots, CATS, vec)["per_class"]["A"]["f1"]
        >= (slot_report(slots, CATS, rec["global"])["per_class"]["A"]["f1"])
    )
    with pytest.raises(ValueError, match="Rare"):
        threshold_vector({"per_class": {"A": 0.1, "B": 0.2}}, CATS)
    with pytest.raises(ValueError, match="true positive"):
        choose_thresholds(SlotScores(slots.scores, slots.match & False, slots.present), CATS)


def test_slot_report_counts() -> None:
    scores = np.array([[0.9, 0.2], [0.6, 0.7]])
    match = np.array([[True, False], [False, True]])
    present = np.array([[True, True], [False, True]])
    rep = slot_report(SlotScores(scores, match, present), ["A", "B"], 0.5)
    # written: (0,A) hit, (1,A) false, (1,B) hit -> TP 2, written 3, present 3
    assert rep["micro"] == {"precision": round(2 / 3, 4), "recall": round(2 / 3, 4), "f1": 0.6667}
    assert rep["written_per_view"] == 1.5 and rep["present_per_view"] == 1.5
    assert rep["per_class"]["B"]["recall"] == 0.5


def test_export_rows_per_class_threshold() -> None:
    from cogrnav.perception.detr import export_rows, export_thresholds

    # 3 queries, 2 classes (sigmoid): class 0 best 0.6, class 1 best 0.3
    logits = torch.logit(torch.tensor([[0.6, 0.1], [0.2, 0.3], [0.1, 0.05]]))
    boxes = torch.full((3, 4), 0.5)
    hidden = torch.zeros(3, 256)
    assert export_rows(logits, boxes, hidden, 8, 8, 0.25, True)["labels"].tolist() == [0, 1]
    vec = np.array([0.7, 0.25])
    assert export_rows(logits, boxes, hidden, 8, 8, vec, True)["labels"].tolist() == [1]
    off = np.array([0.5, np.inf])  # None in the record: never written
    assert export_rows(logits, boxes, hidden, 8, 8, off, True)["labels"].tolist() == [0]
    old = {"config": {"score_threshold": 0.1}}  # saved before thresholds were chosen
    assert export_thresholds(old, ["a", "b"]) == (0.1, "0.1 for every class (not chosen on val)")
    tried = {"config": {"score_threshold": None}, "thresholds": None}  # nothing found on val
    assert export_thresholds(tried, ["a"]) == (0.1, "0.1 for every class (none chosen)")
    prov = {**old, "thresholds": {"per_class": {"a": 0.7, "b": 0.25}, "split": "val"}}
    t, how = export_thresholds(prov, ["a", "b"])
    assert np.allclose(t, vec) and how == "per-class, chosen on val"
    assert export_thresholds(prov, ["a", "b"], 0.3) == (0.3, "0.3 for every class (set)")
