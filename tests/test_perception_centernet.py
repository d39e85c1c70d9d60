"""The dense CenterNet-style detector (``--arch centernet``, not a DETR): its forward reads as
CenterNet's decoding, it saves and reloads through transformers' Auto classes, and it trains,
evaluates, calibrates and exports through the same paths as RT-DETR."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from cogrnav.perception.centernet import (
    NOT_A_PEAK,
    PRIOR_FLOOR,
    build_centernet,
    build_centernet_detr,
    set_loss_fn,
    train_centernet,
)
from cogrnav.perception.centers import STRIDE, decode_centers
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.detr import (
    _cxcywh_to_xyxy_pixels,
    load_detr,
    query_predictions,
    save_detr,
    uses_sigmoid,
)
from cogrnav.perception.toy import make_toy_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SPLITS = {"train": ["FloorPlan1", "FloorPlan2"], "val": ["FloorPlan21"], "test": ["FloorPlan22"]}
CATS = [f"c{i}" for i in range(5)]


def _model() -> torch.nn.Module:
    torch.manual_seed(0)
    m = build_centernet(CATS).eval()
    with torch.no_grad():  # a non-trivial heatmap, so that classes have distinct peaks
        for p in m.head.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return m


def test_forward_is_one_query_per_cell_and_only_peaks_score() -> None:
    m = _model()
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        out = m(pixel_values=x)
    G = 64 // STRIDE
    assert out.logits.shape == (2, G * G, len(CATS)) and out.pred_boxes.shape == (2, G * G, 4)
    assert out.last_hidden_state.shape == (2, G * G, 256)  # the lineage's feature width
    assert uses_sigmoid(m)
    peak = out.logits > NOT_A_PEAK
    assert peak.any(1).all()  # every class has a peak in every image
    assert (~peak).sum() > peak.sum()  # and most (cell, class) pairs are not peaks
    with pytest.raises(ValueError, match="train_centernet"):
        m(pixel_values=x, labels=[{}])


def test_the_projects_decoding_is_centernets_decoding() -> None:
    """query_predictions on the forward = decode_centers on the raw head maps (up to the clamp
    of boxes to the image that every detector's decoding applies)."""
    m = _model()
    x = torch.randn(3, 3, 64, 64)
    with torch.no_grad():
        out = m(pixel_values=x)
        c2 = m.resnet.layer2_features(x)
        c3 = m.resnet.layer3(c2)
        ref = decode_centers(*m.head(c2, c3, m.resnet.layer4(c3)), top_k=100)
    for j, (rb, rs, rl) in enumerate(ref):
        b, s, lab = query_predictions(out.logits[j], out.pred_boxes[j], 64, 64, sigmoid=True)
        np.testing.assert_allclose(np.sort(s)[::-1], rs, rtol=1e-5, atol=1e-6)
        # Pairs that are not peaks score 0 on both sides; which of them fill the top 100 is a tie.
        b, s, lab, rb, rs, rl = b[s > 0], s[s > 0], lab[s > 0], rb[rs > 0], rs[rs > 0], rl[rs > 0]
        assert len(s) > 10
        order, ref_order = np.lexsort((s, lab)), np.lexsort((rs, rl))
        np.testing.assert_array_equal(lab[order], rl[ref_order])
        clamped = np.clip(rb * STRIDE, 0, 64)
        np.testing.assert_allclose(b[order], clamped[ref_order], atol=1e-3)
    # Boxes are cxcywh in [0, 1] of the image, like transformers' detectors.
    xyxy = _cxcywh_to_xyxy_pixels(out.pred_boxes[0], 64, 64)
    assert (xyxy >= 0).all() and (xyxy <= 64).all()


def test_save_and_reload_through_the_auto_classes(tmp_path: Path) -> None:
    m = _model()
    save_detr(m, tmp_path / "det", {"arch": "centernet", "config": {"image_size": 64}})
    assert json.loads((tmp_path / "det" / "config.json").read_text())["model_type"] == (
        "cogrnav_centernet"
    )
    again, prov = load_detr(tmp_path / "det", torch.device("cpu"))
    assert type(again).__name__ == "CenterNetForObjectDetection" and prov["arch"] == "centernet"
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        a, b = m(pixel_values=x), again(pixel_values=x)
    torch.testing.assert_close(a.logits, b.logits)
    torch.testing.assert_close(a.pred_boxes, b.pred_boxes)


def _cfg(arch: str = "centernet") -> PerceptionConfig:
    cfg = PerceptionConfig.preset("smoke")
    cfg.detector = "detr"
    cfg.with_arch("smoke", arch)
    cfg.bf16 = "off"
    cfg.detr = dataclasses.replace(cfg.detr, train_bf16=False, steps=30, batch_size=4)
    return cfg


@pytest.mark.parametrize("arch", ["centernet", "centernet_detr"])
def test_train_or_reuse_trains_evaluates_and_exports_a_centernet(arch: str, tmp_path: Path) -> None:
    from cogrnav.cli import main as cogrnav_main
    from cogrnav.perception.detr import train_or_reuse
    from cogrnav.perception.stages import DETECTION_FILE, make_stages

    root = tmp_path / "data"
    make_toy_dataset(root, SPLITS, views_per_scene=6, size=64, seed=2)
    meta = json.loads((root / "dataset.json").read_text())
    scenes = [s for v in SPLITS.values() for s in v]
    cfg = _cfg(arch)
    meta["stages"]["resnet18"] = make_stages(cfg)[0].prepare(root, meta, scenes)
    cfg.detr = dataclasses.replace(cfg.detr, curve_every=15, curve_views=6)
    prov = train_or_reuse(root, meta, None, cfg, None)
    assert prov["arch"] == arch and prov["backbone_init"].startswith("random")
    assert [r["step"] for r in prov["map_curve"]] == [15, 30]
    if arch == "centernet_detr":  # the first stage is scored beside the set predictions
        assert all(0 <= r["dense_mAP@0.5"] <= 1 for r in prov["map_curve"])
        assert len(prov["set_loss_curve"]) == 30 and "DETR decoder" in prov["implementation"]
    assert set(prov["eval"]) == {"val", "test"} and 0 <= prov["eval"]["test"]["mAP@0.5"] <= 1
    assert prov["loss_last"] < prov["loss_first"]
    assert "thresholds" in prov  # chosen on val, as for RT-DETR
    assert train_or_reuse(root, meta, None, cfg, None)["seconds"] == prov["seconds"]  # reused
    (root / "dataset.json").write_text(json.dumps(meta))
    args = ["detector", "export", "--data", str(root), "--scenes", "FloorPlan22"]
    assert cogrnav_main([*args, "--score-threshold", "0"]) == 0
    with h5py.File(root / "FloorPlan22" / DETECTION_FILE) as f:
        g = f[next(iter(f))]
        assert g["features"].shape == (len(meta["categories"]), 256)  # one row per class
        assert g["labels"][()].tolist() == list(range(len(meta["categories"])))
    saved = json.loads((root / "dataset.json").read_text())["stages"]["detr"]
    assert saved["arch"] == arch


@pytest.mark.parametrize("field", ["dense_aux", "centers_steps", "zoom"])
def test_centernet_refuses_the_transformer_only_options(field: str, tmp_path: Path) -> None:
    cfg = dataclasses.replace(_cfg().detr, **{field: 0.2 if field != "centers_steps" else 3})
    with pytest.raises(ValueError, match=f"DetrTrainConfig.{field}"):
        train_centernet([tmp_path], CATS, 1, cfg, torch.device("cpu"), 0)


def test_bake_detector_arch_switches_the_learned_detector_and_its_fingerprint(
    tmp_path: Path,
) -> None:
    from cogrnav.errors import UsageError
    from cogrnav.sources.bake import BakeConfig, make_stages, stage_fingerprint
    from cogrnav.sources.synthetic import WorldConfig

    base = BakeConfig(out=tmp_path / "d", preset="smoke", detector="detr")
    cn = dataclasses.replace(base, detector_arch="centernet")
    assert "detector_arch" not in stage_fingerprint(base, "detr", 64)  # earlier bakes unchanged
    assert stage_fingerprint(cn, "detr", 64)["detector_arch"] == "centernet"
    stages = make_stages(cn, 64, WorldConfig())
    det = [st for st in stages if getattr(st, "name", "") == "detr"][0]
    assert det.cfg.detr.arch == "centernet"
    with pytest.raises(UsageError, match="--detector detr"):
        make_stages(dataclasses.replace(cn, detector="oracle"), 64, WorldConfig())


def _two_stage() -> torch.nn.Module:
    torch.manual_seed(0)
    m = build_centernet_detr(CATS).eval()
    with torch.no_grad():
        for p in m.head.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return m


def test_an_untrained_decoder_returns_the_dense_stages_top_peaks() -> None:
    m = _two_stage()
    dense = build_centernet(CATS).eval()
    dense.load_state_dict(m.state_dict(), strict=False)  # the same trunk and heads
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        out, ref = m(pixel_values=x), dense(pixel_values=x)
    K = m.config.num_queries
    assert out.logits.shape == (2, K, len(CATS)) and out.pred_boxes.shape == (2, K, 4)
    assert out.last_hidden_state.shape == (2, K, 256)
    assert uses_sigmoid(m)
    # The K queries are the K cells with the highest peak, carrying the dense logits and boxes
    # (the decoder's corrections start at zero); non-peaks sit at the floor, not at NOT_A_PEAK.
    cell = ref.logits.amax(-1).topk(K, dim=1).indices
    want = ref.logits.gather(1, cell[..., None].expand(-1, -1, len(CATS)))
    torch.testing.assert_close(out.logits, want.clamp(min=PRIOR_FLOOR))
    boxes = ref.pred_boxes.gather(1, cell[..., None].expand(-1, -1, 4)).clamp(1e-4, 1 - 1e-4)
    torch.testing.assert_close(out.pred_boxes, boxes, atol=1e-5, rtol=1e-4)
    with pytest.raises(ValueError, match="centernet_detr"):
        m(pixel_values=x, labels=[{}])


def test_the_set_loss_prefers_the_right_boxes_and_trains_decoder_and_trunk() -> None:
    m = _two_stage().train()
    loss = set_loss_fn(len(CATS))
    t = [
        {"class_labels": torch.tensor([1, 3]), "boxes": torch.tensor([[0.3, 0.3, 0.2, 0.2], [0.7, 0.6, 0.3, 0.4]])},
        {"class_labels": torch.tensor([], dtype=torch.int64), "boxes": torch.zeros(0, 4)},
    ]  # fmt: skip
    logits = torch.full((2, 4, len(CATS)), -5.0)
    boxes = torch.full((2, 4, 4), 0.5)
    good_l, good_b = logits.clone(), boxes.clone()
    good_l[0, 0, 1] = good_l[0, 2, 3] = 5.0
    good_b[0, 0], good_b[0, 2] = t[0]["boxes"]
    assert float(loss(good_l, good_b, t)) < float(loss(logits, boxes, t))
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():  # as after a first step: zero corrections pass no gradient back
        m.decoder.class_delta.weight.normal_(0, 0.1)
    p, c2, maps = m.maps(x)
    lo, bo, _ = m.decoder(p, c2, *maps)
    loss(lo, bo, t).backward()
    assert m.decoder.class_delta.weight.grad.abs().sum() > 0
    # The trunk gets the set loss through the queries' content and the memory ...
    assert any(q.grad is not None and q.grad.abs().sum() > 0 for q in m.resnet.parameters())
    # ... but not the dense heads: their outputs enter the decoder detached.
    assert all(q.grad is None or q.grad.abs().sum() == 0 for q in m.head.heat.parameters())


def test_a_two_stage_detector_saves_and_reloads_through_auto(tmp_path: Path) -> None:
    m = _two_stage()
    save_detr(m, tmp_path / "det", {"arch": "centernet_detr", "config": {"image_size": 64}})
    assert json.loads((tmp_path / "det" / "config.json").read_text())["model_type"] == (
        "cogrnav_centernet_detr"
    )
    again, prov = load_detr(tmp_path / "det", torch.device("cpu"))
    assert type(again).__name__ == "CenterNetDetrForObjectDetection"
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(again(pixel_values=x).logits, m(pixel_values=x).logits)


def test_channels_last_training_matches_the_contiguous_one(tmp_path: Path) -> None:
    """``DetrTrainConfig.channels_last``: the same steps up to float rounding, and the trained
    modules come back contiguous (saved files and the one-pass trunk do not depend on it)."""
    from cogrnav.perception.centers import pretrain_centers

    make_toy_dataset(tmp_path, SPLITS, views_per_scene=4, size=64, seed=5)
    dirs = [tmp_path / s for s in SPLITS["train"]]
    cats = json.loads((tmp_path / "dataset.json").read_text())["categories"]
    runs = [
        pretrain_centers(
            dirs,
            cats,
            1,
            2,
            2,
            1e-3,
            64,
            0,
            torch.device("cpu"),
            warmup_steps=1,
            offset_weight=1.0,
            channels_last=cl,
        )  # fmt: skip
        for cl in (False, True)
    ]
    (m0, p0), (m1, p1) = runs
    assert "channels_last" not in p0 and p1["channels_last"] is True
    # The same forward from the same initial weights; after that, AdamW's normalised steps
    # amplify the rounding (about 1e-5 of the loss after one step here, 2e-3 after two).
    a0, a1 = p0["loss_curve"], p1["loss_curve"]
    np.testing.assert_allclose(a0[0], a1[0], rtol=1e-5)
    np.testing.assert_allclose(a0[1], a1[1], rtol=1e-3)
    for (k, a), b in zip(m0.state_dict().items(), m1.state_dict().values(), strict=True):
        assert b.is_contiguous(), k
        torch.testing.assert_close(a, b, rtol=0, atol=5e-3)  # AdamW moves each by <= ~2 lr


def test_channels_last_is_refused_for_the_transformer_detectors(tmp_path: Path) -> None:
    from cogrnav.perception.detr import train_or_reuse

    root = tmp_path / "data"
    make_toy_dataset(root, SPLITS, views_per_scene=2, size=64, seed=6)
    meta = json.loads((root / "dataset.json").read_text())
    cfg = _cfg()
    cfg.with_arch("smoke", "rt_detr")
    cfg.detr = dataclasses.replace(cfg.detr, channels_last=True)
    with pytest.raises(ValueError, match="channels_last is for the dense archs"):
        train_or_reuse(root, meta, None, cfg, None)
