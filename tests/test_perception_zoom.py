"""Zoom-in crop augmentation of the detector's training views (``DetrTrainConfig.zoom``)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from cogrnav.errors import UsageError
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.data import GtBoxes
from cogrnav.perception.detr import _request, train_detr, zoom_crop
from cogrnav.perception.toy import make_toy_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _gt(boxes: list[list[float]], pixels: list[int]) -> GtBoxes:
    return GtBoxes(
        labels=np.arange(len(boxes), dtype=np.int64),
        boxes=np.array(boxes, dtype=np.float32).reshape(-1, 4),
        pixels=np.array(pixels, dtype=np.int64),
        object_ids=[f"o{i}" for i in range(len(boxes))],
    )


def test_zoom_crop_shifts_clips_and_applies_the_visibility_rule() -> None:
    img = np.arange(100 * 100 * 3, dtype=np.uint8).reshape(100, 100, 3)
    gt = _gt(
        [
            [30, 30, 40, 40],  # inside the window: shifted by (20, 20)
            [10, 50, 30, 60],  # half inside (x 20..30 of 10..30): 100 px * 0.5 = 50 kept
            [15, 70, 25, 80],  # half inside, but 16 px * 0.5 = 8 < 11: dropped
            [85, 85, 95, 95],  # outside the 60-px window at (20, 20): dropped
        ],
        [100, 100, 16, 50],
    )
    # frac 0.6 -> side 60; u = v = 0.5 of the free range (40) -> corner (20, 20)
    crop, out = zoom_crop(img, gt, 0.6, 0.5, 0.5, 11)
    assert crop.shape == (60, 60, 3)
    np.testing.assert_array_equal(crop, img[20:80, 20:80])
    assert out.labels.tolist() == [0, 1]
    np.testing.assert_allclose(out.boxes, [[10, 10, 20, 20], [0, 30, 10, 40]])
    assert out.pixels.tolist() == [100, 50]
    assert out.object_ids == ["o0", "o1"]


def test_a_full_window_changes_nothing() -> None:
    img = np.zeros((64, 64, 3), dtype=np.uint8)
    gt = _gt([[0, 0, 64, 10], [5, 5, 9, 20]], [500, 40])
    crop, out = zoom_crop(img, gt, 1.0, 0.3, 0.9, 11)
    assert crop.shape == img.shape
    np.testing.assert_array_equal(out.boxes, gt.boxes)
    assert out.pixels.tolist() == [500, 40]


def test_zoom_trains_is_recorded_and_stays_out_of_the_default_fingerprint(tmp_path: Path) -> None:
    from cogrnav.perception.cli import Train, _config

    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": [], "test": []}, views_per_scene=4)
    meta = json.loads((root / "dataset.json").read_text())
    base = PerceptionConfig.preset("smoke")
    cfg = dataclasses.replace(base.detr, steps=3, zoom=0.4)
    scenes = [root / "FloorPlan1"]
    _, prov = train_detr(scenes, meta["categories"], 1, cfg, torch.device("cpu"), 0, None)
    assert prov["config"]["zoom"] == 0.4 and np.isfinite(prov["loss_last"])
    # zoom = 0 draws nothing from the sampling stream: the same views and flips as before
    _, p0 = train_detr(scenes, meta["categories"], 1, dataclasses.replace(cfg, zoom=0.0),
                       torch.device("cpu"), 0, None)  # fmt: skip
    assert p0["gt_boxes_seen"] >= prov["gt_boxes_seen"]  # a crop can only drop boxes
    with pytest.raises(ValueError, match="zoom=0.4 crops the training images"):
        train_detr(scenes, meta["categories"], 1,
                   dataclasses.replace(cfg, inputs="resnet18_maps"), torch.device("cpu"), 0,
                   {"x": torch.zeros(1)})  # fmt: skip
    with pytest.raises(ValueError, match=r"must be in \[0, 1\)"):
        train_detr(scenes, meta["categories"], 1, dataclasses.replace(cfg, zoom=1.0),
                   torch.device("cpu"), 0, None)  # fmt: skip
    base.detr = dataclasses.replace(base.detr, zoom=0.0)
    assert "zoom" not in _request(base, ["s"], meta)["config"]
    base.detr = dataclasses.replace(base.detr, zoom=0.3)
    assert _request(base, ["s"], meta)["config"]["zoom"] == 0.3
    assert _config(Train(data=root, preset="quick", zoom=0.25)).detr.zoom == 0.25
    with pytest.raises(UsageError, match="--zoom"):
        Train(data=root, preset="quick", zoom=1.0).validate()
