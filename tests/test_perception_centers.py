"""Dense object-centre self-pretraining of the ResNet-18 (``cogrnav.perception.centers``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from cogrnav.perception.centers import (
    STRIDE,
    CenterHead,
    center_targets,
    focal_heat_loss,
    pretrain_centers,
)
from cogrnav.perception.data import GtBoxes
from cogrnav.perception.resnet import ResNet18, resnet_from_state_dict
from cogrnav.perception.toy import make_toy_dataset

SPLITS = {"train": ["FloorPlan1", "FloorPlan2"], "val": ["FloorPlan21"], "test": ["FloorPlan22"]}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _gt() -> GtBoxes:
    return GtBoxes(
        labels=np.array([0, 2]),
        # a 48 x 8 px box centred at (24, 12) and a 2 x 2 px one at (57, 41); x1/y1 exclusive
        boxes=np.array([[0, 8, 48, 16], [56, 40, 58, 42]], dtype=np.float32),
        pixels=np.array([384, 4]),
        object_ids=["a", "b"],
    )


def test_center_targets_peaks_sizes_and_flip() -> None:
    heat, ctr, ls, off = center_targets(_gt(), 3, 64, 64, grid=8)  # 8-px cells
    assert ctr.tolist() == [[1, 3], [5, 7]]  # (row, col) of (24, 12) and (57, 41)
    assert heat[0, 1, 3] == 1.0 and heat[2, 5, 7] == 1.0
    assert heat.max() == 1.0 and (heat == 1.0).sum() == 2  # one peak per box
    assert not heat[1].any()  # a class without boxes stays empty
    # The small box's Gaussian has the floor width 0.5 cells: its neighbour is exp(-2).
    assert math.isclose(heat[2, 5, 6], math.exp(-2.0), rel_tol=1e-6)
    # The wide box (6 x 1 cells: sx = 1, sy = 0.5) spreads wider along x than along y.
    assert math.isclose(heat[0, 1, 4], math.exp(-0.5), rel_tol=1e-6)
    assert math.isclose(heat[0, 2, 3], math.exp(-2.0), rel_tol=1e-6)
    np.testing.assert_allclose(ls[0], [math.log(6.0), math.log(1.0)], atol=1e-6)
    hf, cf, lf, of = center_targets(_gt(), 3, 64, 64, grid=8, flip=True)
    # A mirrored image moves centre x to 64 - x: (40, 12) -> col 5, (7, 41) -> col 0.
    assert cf.tolist() == [[1, 5], [5, 0]]
    np.testing.assert_allclose(lf, ls)


def test_focal_loss_rewards_the_right_heatmap() -> None:
    heat, _, _, _ = center_targets(_gt(), 3, 64, 64, grid=8)
    target = torch.from_numpy(heat)[None]
    good = torch.logit(target.clamp(1e-4, 1 - 1e-4))
    bad = torch.logit((1 - target).clamp(1e-4, 1 - 1e-4))
    assert focal_heat_loss(good, target) < 0.05 and focal_heat_loss(bad, target) > 1.0
    assert torch.isfinite(focal_heat_loss(torch.full_like(target, -50.0), target))


def test_head_output_is_on_the_stride_8_grid() -> None:
    m, head = ResNet18(num_classes=3).eval(), CenterHead(3).eval()
    with torch.no_grad():
        c2 = m.layer2_features(torch.zeros(2, 3, 64, 64))
        c3 = m.layer3(c2)
        heat, size, off = head(c2, c3, m.layer4(c3))
    assert heat.shape == (2, 3, 64 // STRIDE, 64 // STRIDE) and size.shape == (2, 2, 8, 8)
    assert torch.allclose(torch.sigmoid(heat), torch.tensor(0.1), atol=0.05)  # CenterNet's prior


def _toy(tmp_path: Path, views: int, seed: int) -> tuple[Path, dict, list[str]]:
    """A toy dataset of the four SPLITS rooms: (root, its dataset.json, every scene)."""
    root = tmp_path / "data"
    make_toy_dataset(root, SPLITS, views_per_scene=views, size=64, seed=seed)
    scenes = [s for v in SPLITS.values() for s in v]
    return root, json.loads((root / "dataset.json").read_text()), scenes


def test_pretrain_centers_learns_and_is_a_plain_resnet(tmp_path: Path) -> None:
    root, meta, _ = _toy(tmp_path, 8, 2)
    cats = list(meta["categories"])
    dirs = [root / s for s in SPLITS["train"]]
    args = (dirs, cats, meta["visibility_min_pixels"], 30, 8, 2e-3, 64, 0, torch.device("cpu"))
    model, prov = pretrain_centers(*args, warmup_steps=5)
    curve = prov["loss_curve"]
    assert len(curve) == 30 and all(math.isfinite(v) for v in curve)
    assert np.mean(curve[-5:]) < 0.7 * np.mean(curve[:5])
    assert prov["pretrain_task"] == "centers" and prov["views"] == 16
    sd = model.state_dict()
    assert set(sd) == set(ResNet18(num_classes=len(cats)).state_dict())  # the head is dropped
    resnet_from_state_dict(sd)
    again, _ = pretrain_centers(*args, warmup_steps=5)  # seeded: the same weights
    assert all(torch.equal(v, again.state_dict()[k]) for k, v in sd.items())


def test_the_resnet_stage_pretrains_on_centres_when_asked(tmp_path: Path) -> None:
    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.stages import RESNET_PROVENANCE, ResNetStage, load_resnet

    root, meta, scenes = _toy(tmp_path, 4, 1)
    cfg = PerceptionConfig.preset("smoke")
    cfg.pretrain_task = "centers"
    prov = ResNetStage(cfg).prepare(root, meta, scenes)
    assert prov["request"]["pretrain_task"] == "centers" and prov["pretrain_task"] == "centers"
    assert prov["scenes"] == SPLITS["train"]  # never the val or test rooms
    assert json.loads((root / RESNET_PROVENANCE).read_text())["pretrain_task"] == "centers"
    load_resnet(root, torch.device("cpu"))  # strict torchvision layout


def test_detector_centers_steps_pretrains_its_own_backbone_and_leaves_the_dataset(
    tmp_path: Path,
) -> None:
    import dataclasses

    from cogrnav.perception.cli import Train, _config
    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.detr import DETR_WEIGHTS, _request, load_detr, train_or_reuse
    from cogrnav.perception.stages import RESNET_WEIGHTS, make_stages

    root, meta, scenes = _toy(tmp_path, 4, 3)
    cfg = PerceptionConfig.preset("smoke")
    cfg.detector = "detr"
    cfg.with_arch("smoke", "rt_detr")
    cfg.bf16 = "off"
    meta["stages"]["resnet18"] = make_stages(cfg)[0].prepare(root, meta, scenes)
    dataset_resnet = (root / RESNET_WEIGHTS).read_bytes()
    assert "centers_steps" not in _request(cfg, SPLITS["train"], meta)["config"]  # default off
    cfg.detr = dataclasses.replace(
        cfg.detr, train_bf16=False, steps=2, eval_splits=(), choose_thresholds=False,
        centers_steps=3,
    )  # fmt: skip
    prov = train_or_reuse(root, meta, None, cfg, None)
    assert prov["backbone_init"] == "centre-pretrained ResNet-18 (3 steps)"
    assert prov["backbone_centers"]["steps"] == 3
    assert prov["backbone_centers"]["pretrain_task"] == "centers"
    assert prov["seconds_with_centers"] >= prov["seconds"]
    assert prov["request"]["config"]["centers_steps"] == 3
    assert (root / RESNET_WEIGHTS).read_bytes() == dataset_resnet  # the agent's features stay
    # The detector's backbone is the centre-pretrained one, not the dataset's ResNet-18.
    model, _ = load_detr(root / DETR_WEIGHTS, torch.device("cpu"))
    stem = next(v for k, v in model.state_dict().items() if "embedder.convolution.weight" in k)
    resnet = torch.load(root / RESNET_WEIGHTS, weights_only=True)
    assert stem.shape == resnet["conv1.weight"].shape
    assert not torch.equal(stem, resnet["conv1.weight"])
    assert train_or_reuse(root, meta, None, cfg, None)["seconds"] == prov["seconds"]  # reused
    assert _config(Train(data=root, preset="quick", centers_steps=500)).detr.centers_steps == 500


def test_decode_centers_reads_perfect_maps_back_as_the_gt_boxes() -> None:
    from cogrnav.perception.ap import ImageDetections, mean_average_precision
    from cogrnav.perception.centers import decode_centers

    gt = GtBoxes(
        labels=np.array([0, 2, 1]),
        boxes=np.array([[0, 8, 48, 16], [56, 40, 58, 42], [10, 30, 23, 51]], dtype=np.float32),
        pixels=np.array([384, 4, 200]),
        object_ids=["a", "b", "c"],
    )
    for flip in (False, True):
        heat, ctr, ls, off = center_targets(gt, 3, 64, 64, grid=8, flip=flip)
        assert ((off >= 0) & (off <= 1)).all()
        size, offset = torch.zeros(1, 2, 8, 8), torch.zeros(1, 2, 8, 8)
        for (i, j), s, o in zip(ctr, ls, off, strict=True):
            size[0, :, i, j], offset[0, :, i, j] = torch.from_numpy(s), torch.from_numpy(o)
        logits = torch.logit(torch.from_numpy(heat)[None].clamp(1e-4, 1 - 1e-4))
        ((boxes, scores, labels),) = decode_centers(logits, size, offset, top_k=3)
        want = gt.boxes.copy()
        if flip:
            want[:, [0, 2]] = 64 - gt.boxes[:, [2, 0]]
        order = np.argsort(labels)
        np.testing.assert_allclose(boxes[order] * STRIDE, want[np.argsort(gt.labels)], atol=1e-3)
        assert np.allclose(scores, 1.0, atol=1e-3)
        rec = ImageDetections(boxes * STRIDE, scores, labels, want, gt.labels)
        assert mean_average_precision([rec], 3, 0.9)[0] == 1.0
        # Without the offset head a box sits in its cell's middle: the tiny box misses IoU 0.5.
        ((b0, _, l0),) = decode_centers(logits, size, None, top_k=3)
        tiny = b0[l0 == 2][0] * STRIDE
        assert not np.allclose(tiny, want[gt.labels == 2][0], atol=0.5)


def test_offset_head_and_checkpoints_score_the_head_as_a_detector(tmp_path: Path) -> None:
    from cogrnav.perception.centers import score_centers

    root, meta, _ = _toy(tmp_path, 8, 2)
    cats, mp = list(meta["categories"]), meta["visibility_min_pixels"]
    dirs = [root / s for s in SPLITS["train"]]
    items = [(d, k) for d in dirs for k in json.loads((d / "gt_boxes.json").read_text())][:6]
    seen: list[tuple[int, float, bool]] = []

    def on_checkpoint(step: int, resnet: ResNet18, head: CenterHead) -> None:
        assert head.offset is not None and not head.training and not resnet.training
        m, per = score_centers(resnet, head, items, cats, mp, 64, torch.device("cpu"))
        assert 0.0 <= m <= 1.0 and all(0.0 <= a <= 1.0 for a in per.values())
        seen.append((step, m, bool(per)))

    args = (dirs, cats, mp, 20, 8, 2e-3, 64, 0, torch.device("cpu"))
    model, prov = pretrain_centers(
        *args, warmup_steps=5, offset_weight=1.0, checkpoint_every=10, on_checkpoint=on_checkpoint
    )
    assert [s for s, _, _ in seen] == [10, 20] and all(has for _, _, has in seen)
    assert prov["offset_weight"] == 1.0 and not model.training
    plain, prov0 = pretrain_centers(*args, warmup_steps=5)
    assert "offset_weight" not in prov0
    # The offset loss changes the training, so the backbone differs from the plain one.
    assert not torch.equal(model.state_dict()["conv1.weight"], plain.state_dict()["conv1.weight"])
