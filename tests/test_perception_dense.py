"""The training-only one-to-many loss on RT-DETR's encoder tokens (``cogrnav.perception.dense``)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from cogrnav.errors import UsageError
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.dense import assign, dense_loss, paired_giou, token_grid
from cogrnav.perception.detr import _request, build_detr, train_detr
from cogrnav.perception.toy import make_toy_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SHAPES = [(28, 28), (14, 14), (7, 7)]  # RT-DETR's strides 8/16/32 at 224 px


def _box(x0: float, y0: float, x1: float, y1: float, size: int = 224) -> list[float]:
    return [(x0 + x1) / 2 / size, (y0 + y1) / 2 / size, (x1 - x0) / size, (y1 - y0) / size]


def test_token_grid_follows_rt_detrs_flattening_order() -> None:
    centres, level, stride, ranges = token_grid(SHAPES, 224)
    assert centres.shape == (784 + 196 + 49, 2)
    assert centres[0].tolist() == [4.0, 4.0] and centres[1].tolist() == [12.0, 4.0]
    assert centres[28].tolist() == [4.0, 12.0]  # row-major: the second row starts at 28
    assert centres[784].tolist() == [8.0, 8.0] and level[784] == 1 and stride[784] == 16
    assert centres[-1].tolist() == [208.0, 208.0] and level[-1] == 2
    assert ranges.tolist() == [[0.0, 64.0], [32.0, 128.0], [64.0, float("inf")]]


def test_a_tiny_box_gets_its_centre_cell_and_a_large_one_many_coarse_tokens() -> None:
    boxes = torch.tensor([_box(101, 101, 106, 106), _box(20, 20, 140, 130)])
    a = assign(boxes, SHAPES, 224)
    tiny = torch.nonzero(a == 0).flatten().tolist()
    # 5 px wide: no cell centre lies inside it, so only the forced centre cell (finest level,
    # row 12 = y 96..104, col 12) is a positive.
    assert tiny == [12 * 28 + 12]
    big = torch.nonzero(a == 1).flatten()
    assert (big >= 784).all()  # 120 px: only the stride-16 and stride-32 levels take it
    assert len(big) >= 9
    _, level, _, _ = token_grid(SHAPES, 224)
    assert set(level[big].tolist()) == {1, 2}
    # Centre sampling: a stride-16 token inside the box but far from its centre is negative.
    corner = 784 + 2 * 14 + 2  # cell centre (40, 40): inside the box, 40 px from its centre
    assert a[corner] == -1
    assert assign(torch.zeros((0, 4)), SHAPES, 224).eq(-1).all()


def test_a_token_claimed_by_two_boxes_goes_to_the_smaller() -> None:
    boxes = torch.tensor([_box(80, 80, 140, 140), _box(100, 100, 120, 120)])
    a = assign(boxes, SHAPES, 224)
    # The cell with centre (108, 108) is inside both and near both centres.
    cell = 13 * 28 + 13
    assert a[cell] == 1
    assert (a == 0).sum() > 0  # the larger box keeps the tokens only it claims


def test_paired_giou_matches_hand_values() -> None:
    a = torch.tensor([[0.5, 0.5, 0.2, 0.2], [0.25, 0.25, 0.1, 0.1]])
    b = torch.tensor([[0.5, 0.5, 0.2, 0.2], [0.75, 0.25, 0.1, 0.1]])
    iou, giou = paired_giou(a, b)
    assert iou.tolist() == pytest.approx([1.0, 0.0], abs=1e-6)
    # Disjoint unit squares 0.4 apart: hull 0.6 x 0.1, union 0.02 -> GIoU = -(0.06-0.02)/0.06.
    assert giou[1].item() == pytest.approx(-2 / 3, abs=1e-5)


def test_dense_loss_is_finite_and_has_gradient_on_the_encoder_heads() -> None:
    d = dataclasses.replace(
        PerceptionConfig.preset("quick").detr, image_size=64, num_queries=10, num_denoising=0,
        decoder_layers=1, train_bf16=False,
    )  # fmt: skip
    model = build_detr(d, [f"c{i}" for i in range(4)]).train()
    labels = [{"class_labels": torch.tensor([2]), "boxes": torch.tensor([[0.5, 0.5, 0.3, 0.3]])}]
    out = model(pixel_values=torch.randn(1, 3, 64, 64), labels=labels)
    shapes = [tuple(t.shape[-2:]) for t in out.encoder_last_hidden_state]
    assert shapes == [(8, 8), (4, 4), (2, 2)]
    loss, parts = dense_loss(out.enc_outputs_class, out.enc_outputs_coord_logits, labels,
                             shapes, 64)  # fmt: skip
    assert torch.isfinite(loss) and loss > 0 and parts["dense_pos"] >= 1
    loss.backward()
    for head in (model.model.enc_score_head, model.model.enc_bbox_head):
        g = [p.grad for p in head.parameters()]
        assert all(x is not None for x in g) and sum(float(x.abs().sum()) for x in g) > 0
    with pytest.raises(ValueError, match="encoder tokens"):
        dense_loss(out.enc_outputs_class, out.enc_outputs_coord_logits, labels, [(8, 8)], 64)


def _rt_cfg() -> PerceptionConfig:
    cfg = PerceptionConfig.preset("smoke")
    cfg.with_arch("smoke", "rt_detr")
    cfg.detr = dataclasses.replace(cfg.detr, train_bf16=False)
    return cfg


def test_training_with_the_dense_loss_lowers_it_and_records_it(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": [], "test": []}, views_per_scene=4)
    meta = json.loads((root / "dataset.json").read_text())
    cfg = dataclasses.replace(
        _rt_cfg().detr, steps=32, lr=1e-3, lr_backbone=1e-3, warmup_steps=0, dense_aux=1.0
    )
    _, prov = train_detr(
        [root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, None
    )
    curve = prov["loss_curve"]
    assert {"dense_vfl", "dense_l1", "dense_giou", "dense_pos"} <= set(curve[0])
    dense = [r["dense_l1"] + r["dense_giou"] for r in curve]
    assert all(np.isfinite(dense))
    assert np.mean(dense[-4:]) < 0.8 * np.mean(dense[:4])
    assert prov["config"]["dense_aux"] == 1.0


def test_dense_aux_needs_rt_detr_and_stays_out_of_the_default_fingerprint(tmp_path: Path) -> None:
    from cogrnav.perception.cli import Train, _config

    d = dataclasses.replace(_rt_cfg().detr, arch="detr", dense_aux=1.0)
    with pytest.raises(ValueError, match="dense_aux=1.0 supervises RT-DETR"):
        train_detr([Path("nowhere")], ["a"], 1, d, torch.device("cpu"), 0, None)
    cfg = _rt_cfg()
    assert cfg.detr.dense_aux == 1.0  # the quick/smoke RT-DETR schedules use it
    assert PerceptionConfig.preset("quick").detr.dense_aux == 1.0
    # Off, it stays out of the reuse fingerprint, so detectors saved before the field existed
    # (trained without it) are still reused.
    cfg.detr = dataclasses.replace(cfg.detr, dense_aux=0.0)
    meta = {"categories": ["a"]}
    assert "dense_aux" not in _request(cfg, ["s"], meta)["config"]
    cfg.detr = dataclasses.replace(cfg.detr, dense_aux=2.0)
    assert _request(cfg, ["s"], meta)["config"]["dense_aux"] == 2.0
    (tmp_path / "dataset.json").write_text("{}")
    assert _config(Train(data=tmp_path, preset="quick", dense_aux=0.5)).detr.dense_aux == 0.5
    with pytest.raises(UsageError, match="--dense-aux"):
        Train(data=tmp_path, preset="quick", dense_aux=-1.0).validate()


def test_a_batch_without_gt_is_all_negatives() -> None:
    logits = torch.zeros(2, 84, 3, requires_grad=True)
    empty = {"class_labels": torch.zeros(0, dtype=torch.long), "boxes": torch.zeros(0, 4)}
    loss, parts = dense_loss(logits, torch.zeros(2, 84, 4), [empty, empty],
                             [(8, 8), (4, 4), (2, 2)], 64)  # fmt: skip
    loss.backward()
    assert parts["dense_pos"] == 0.0 and torch.isfinite(loss) and loss > 0
    assert logits.grad is not None and (logits.grad > 0).all()  # pushes every score down
