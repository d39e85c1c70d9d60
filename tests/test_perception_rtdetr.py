"""RT-DETR, the quick preset's learned detector: backbone, sigmoid decoding, bake, reload, CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import torch

from cogrnav.errors import UsageError
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.detr import (
    DETR_WEIGHTS,
    build_detr,
    export_rows,
    forward_cached,
    init_backbone,
    load_detr,
    query_predictions,
    train_detr,
    trunk_prefix,
    uses_sigmoid,
)
from cogrnav.perception.resnet import ResNet18
from cogrnav.perception.stages import DETECTION_FILE, DetectionStage, make_stages
from cogrnav.perception.toy import make_toy_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")


SPLITS = {"train": ["FloorPlan1", "FloorPlan2"], "val": ["FloorPlan21"], "test": ["FloorPlan22"]}
VIEWS = 4


def rt_cfg() -> PerceptionConfig:
    """The smoke preset switched to RT-DETR (1 decoder layer, 10 queries, 64 px)."""
    cfg = PerceptionConfig.preset("smoke")
    cfg.detector = "detr"
    cfg.with_arch("smoke", "rt_detr")
    cfg.bf16 = "off"
    cfg.detr = dataclasses.replace(cfg.detr, train_bf16=False, score_threshold=0.0)
    return cfg


@pytest.fixture(scope="module")
def baked(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, PerceptionConfig]:
    root = tmp_path_factory.mktemp("rtdetr") / "data"
    cfg = rt_cfg()
    make_toy_dataset(root, SPLITS, views_per_scene=VIEWS, size=64, seed=3)
    meta = json.loads((root / "dataset.json").read_text())
    scenes = [s for v in SPLITS.values() for s in v]
    for st in make_stages(cfg):
        meta["stages"][st.name] = st.prepare(root, meta, scenes)
        for s in scenes:
            st.run_scene(root / s, meta)
    return root, meta, cfg


def test_quick_preset_trains_rt_detr_and_keeps_the_maps_detr_as_an_arch() -> None:
    q = PerceptionConfig.preset("quick")
    assert q.detector == "oracle"  # the learned detector is opted into (--detector detr)
    assert q.detr.arch == "rt_detr" and q.detr.inputs == "pixels" and q.detr.image_size == 224
    # It trains on 80 of the lineage's training rooms (docs/perception.md); smoke on its own.
    assert (q.detr.rooms_per_type, q.detr.room_views) == (20, 200)
    s = PerceptionConfig.preset("smoke")
    s.with_arch("smoke", "rt_detr")
    assert s.detr.rooms_per_type == 0
    q.with_arch("quick", "detr")
    assert q.detr.arch == "detr" and q.detr.inputs == "resnet18_maps"
    assert q.detr.rooms_per_type == 0  # rendered rooms have no stored maps
    p = PerceptionConfig.preset("paper")
    assert p.detr.arch == "detr"  # the paper's DETR
    with pytest.raises(ValueError, match="no 'rt_detr' detector schedule for preset 'paper'"):
        p.with_arch("paper", "rt_detr")


def test_rt_detr_backbone_equals_our_resnet18_after_initialisation() -> None:
    resnet = ResNet18(num_classes=22).eval()
    g = torch.Generator().manual_seed(1)
    for m in resnet.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
    for frozen in (True, False):
        d = dataclasses.replace(rt_cfg().detr, freeze_backbone_bn=frozen)
        model = build_detr(d, [f"c{i}" for i in range(22)]).eval()
        assert uses_sigmoid(model)
        init_backbone(model, resnet.state_dict())
        x = torch.randn(1, 3, 96, 96, generator=g)
        with torch.no_grad():
            ours = resnet.features(x)[1]  # layer4
            maps = model.model.backbone(x, torch.ones(1, 96, 96, dtype=torch.long))
        assert [tuple(f.shape[1:]) for f, _ in maps] == [(128, 12, 12), (256, 6, 6), (512, 3, 3)]
        torch.testing.assert_close(maps[-1][0], ours, rtol=1e-4, atol=1e-4)


def test_sigmoid_export_and_decoding_have_no_no_object_column() -> None:
    # 3 queries x 2 classes, sigmoid logits. Query 1 is the best of both classes.
    logits = torch.tensor([[0.0, -3.0], [2.0, 1.0], [-1.0, 0.5]])
    boxes = torch.tensor([[0.5, 0.5, 0.2, 0.4], [0.25, 0.75, 0.5, 0.5], [0.1, 0.1, 0.1, 0.1]])
    hidden = torch.arange(3 * 256, dtype=torch.float32).view(3, 256)
    r = export_rows(logits, boxes, hidden, 200, 100, threshold=0.5, sigmoid=True)
    assert r["labels"].tolist() == [0, 1]  # both classes survive: sigmoid(1) = 0.73 >= 0.5
    np.testing.assert_allclose(r["scores"], torch.tensor([2.0, 1.0]).sigmoid().numpy(), rtol=1e-6)
    np.testing.assert_array_equal(r["features"], hidden[[1, 1]].numpy().astype(np.float16))
    # The softmax reading of the same logits would drop column 1 as "no object".
    assert export_rows(logits, boxes, hidden, 200, 100, 0.0)["labels"].tolist() == [0]
    b, s, lab = query_predictions(logits, boxes, 200, 100, sigmoid=True, top_k=3)
    assert lab.tolist() == [0, 1, 1] and np.all(np.diff(s) <= 0)  # (q1,c0), (q1,c1), (q2,c1)
    np.testing.assert_allclose(b[0], b[1])  # one query predicts two classes
    np.testing.assert_allclose(b[0], [0, 50, 100, 100], atol=1e-4)


def test_tiny_rt_detr_learns_and_records_its_map_curve(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(
        root, {"train": ["FloorPlan1"], "val": ["FloorPlan21"], "test": []}, views_per_scene=4
    )
    meta = json.loads((root / "dataset.json").read_text())
    # 32 steps at lr 1e-3: the loss ratio (last 4 / first 4) was 0.63-0.75 over seeds 0-3 at
    # 1 and 2 threads;
    # 16 steps at 5e-4 (0.89-0.91) sat too close to the threshold.
    cfg = dataclasses.replace(
        rt_cfg().detr, steps=32, curve_every=16, curve_views=3, lr=1e-3, lr_backbone=1e-3,
        warmup_steps=0,
    )  # fmt: skip
    _, prov = train_detr(
        [root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, None,
        curve_dirs=[root / "FloorPlan21"],
    )  # fmt: skip
    losses = [r["loss"] for r in prov["loss_curve"]]
    assert len(losses) == 32 and all(np.isfinite(losses))
    assert np.mean(losses[-4:]) < 0.85 * np.mean(losses[:4])
    assert {"loss_vfl", "loss_bbox", "loss_giou"} <= set(prov["loss_curve"][0])
    assert prov["arch"] == "rt_detr" and "RTDetrForObjectDetection" in prov["implementation"]
    assert [c["step"] for c in prov["map_curve"]] == [16, 32]
    assert all(0.0 <= c["mAP@0.5"] <= 1.0 for c in prov["map_curve"])


def test_rt_detr_refuses_the_stored_maps(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": [], "test": []}, views_per_scene=2)
    meta = json.loads((root / "dataset.json").read_text())
    cfg = dataclasses.replace(rt_cfg().detr, inputs="resnet18_maps", image_size=224)
    sd = ResNet18(num_classes=22).state_dict()
    with pytest.raises(ValueError, match="inputs='pixels'"):
        train_detr([root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, sd)


def test_bake_with_rt_detr_exports_the_22cls_layout_and_reloads(baked) -> None:
    root, meta, cfg = baked
    prov = meta["stages"]["detr"]
    assert prov["detector"] == "detr" and prov["arch"] == "rt_detr"
    assert prov["backbone_init"] == "resnet18 weights" and set(prov["eval"]) == {"val", "test"}
    C = len(meta["categories"])
    scene = root / "FloorPlan22"
    with h5py.File(scene / DETECTION_FILE) as f:
        assert len(f) == VIEWS
        before = {}
        for key in f:
            g = f[key]
            assert g["labels"][()].tolist() == list(range(C))  # threshold 0: one row per class
            assert g["features"].shape == (C, 256) and g["features"].dtype == np.float16
            s = g["scores"][()]
            assert ((s > 0) & (s < 1)).all()
            before[key] = g["features"][()]
    model, saved = load_detr(root / DETR_WEIGHTS, torch.device("cpu"))
    assert type(model).__name__ == "RTDetrForObjectDetection" and saved["arch"] == "rt_detr"
    DetectionStage(cfg).run_scene(scene, meta)  # a fresh stage loads the saved weights
    with h5py.File(scene / DETECTION_FILE) as f:
        for k, v in before.items():
            np.testing.assert_array_equal(f[k]["features"][()], v)


def test_detector_cli_arch_flag(baked, tmp_path: Path) -> None:
    from cogrnav.cli import main as cogrnav_main
    from cogrnav.perception.cli import Train, _config

    root, _, _ = baked
    c = _config(Train(data=root, preset="quick", arch="detr"))
    assert c.detr.arch == "detr" and c.detr.inputs == "resnet18_maps"
    with pytest.raises(UsageError, match="--arch"):
        _config(Train(data=root, preset="paper", arch="rt_detr"))
    out = tmp_path / "eval.json"
    args = ["detector", "eval", "--data", str(root), "--split", "test", "--out", str(out)]
    assert cogrnav_main(args) == 0
    res = json.loads(out.read_text())
    prov = json.loads((root / DETR_WEIGHTS / "provenance.json").read_text())
    assert res["mAP@0.5"] == prov["eval"]["test"]["mAP@0.5"]


def test_run_detector_flag_reaches_the_bake(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The README's switch to the learned detector, run as printed (up to the bake, which is
    replaced: the real quick bake with RT-DETR training takes most of an hour), bakes with
    ``detector="detr"``; without the flag the preset's oracle stays."""
    import shlex

    import cogrnav.sources.bake as bake_mod
    from cogrnav.cli import main as cogrnav_main

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    lines = [ln for ln in readme.splitlines() if "cogrnav run" in ln and "--detector detr" in ln]
    assert len(lines) == 3, lines  # the preset's RT-DETR, the CenterNet, and it in one pass
    seen: list[Any] = []

    class Stop(Exception):
        pass

    def fake_bake(cfg: Any) -> None:
        seen.append(cfg)
        raise Stop

    monkeypatch.setattr(bake_mod, "bake", fake_bake)
    monkeypatch.chdir(tmp_path)
    for line in lines:
        words = shlex.split(line.strip().strip("`"))
        assert words[0].endswith("cogrnav") and words[1] == "run"
        with pytest.raises(Stop):
            cogrnav_main(words[1:])
        assert seen[-1].detector == "detr" and seen[-1].preset == "quick"
    assert [c.detector_arch for c in seen] == [None, "centernet", "centernet"]
    assert [c.features for c in seen] == ["resnet18", "resnet18", "detector"]
    with pytest.raises(Stop):
        cogrnav_main(["run", "--preset", "quick", "--out", str(tmp_path / "q")])
    assert seen[-1].detector is None  # the preset's own: oracle


def test_footnote_names_the_learned_detector_and_its_held_out_map(tmp_path: Path) -> None:
    from cogrnav.train.aids import _text, detector_label

    def meta(detr: dict) -> Path:
        (tmp_path / "dataset.json").write_text(json.dumps({"stages": {"detr": detr}}))
        return tmp_path

    rt = {"detector": "detr", "arch": "rt_detr", "eval": {"val": {"mAP@0.5": 0.19},
                                                          "test": {"mAP@0.5": 0.215}}}  # fmt: skip
    assert detector_label(meta(rt)) == "learned rt_detr (test mAP@0.5 0.215)"
    assert detector_label(meta({"detector": "detr"})) == "learned detr"
    assert detector_label(meta({"detector": "oracle"})) == "oracle"
    # the export threshold reaches the footnote too (before it was recorded: the number)
    chosen = {**rt, "export_threshold": "per-class, chosen on val"}
    assert detector_label(meta(chosen)) == (
        "learned rt_detr (test mAP@0.5 0.215; threshold per-class, chosen on val)"
    )
    assert detector_label(meta({**rt, "score_threshold": 0.1})) == (
        "learned rt_detr (test mAP@0.5 0.215; threshold 0.1)"
    )
    aids = {"oracle_detections": False, "detector": detector_label(meta(rt))}
    assert _text("oracle_detections", False, aids) == (
        "detections: learned rt_detr (test mAP@0.5 0.215)"
    )


@pytest.mark.parametrize("frozen", [2, 3, 4])
def test_cached_trunk_forward_equals_the_pixel_forward(frozen: int) -> None:
    cats = [f"c{i}" for i in range(5)]
    d = dataclasses.replace(rt_cfg().detr, freeze_backbone_bn=False)
    model = build_detr(d, cats).eval()
    g = torch.Generator().manual_seed(frozen)
    for m in model.modules():  # non-trivial running statistics: the prefix must use them
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
    x = torch.randn(2, 3, 64, 64, generator=g)
    with torch.no_grad():
        full = model(pixel_values=x)
        levels = trunk_prefix(model, x, frozen)
        cached = forward_cached(model, levels, frozen)
    assert [f.shape[1] for f in levels] == [128, 256, 512][: frozen - 1]
    torch.testing.assert_close(cached.logits, full.logits, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(cached.pred_boxes, full.pred_boxes, rtol=1e-4, atol=1e-4)
    assert type(model.model.backbone).__name__ == "RTDetrConvEncoder"  # restored after the call


def test_cached_trunk_training_keeps_the_frozen_stages_and_trains_the_rest(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": [], "test": []}, views_per_scene=4)
    meta = json.loads((root / "dataset.json").read_text())
    cfg = dataclasses.replace(
        rt_cfg().detr, steps=4, frozen_stages=2, freeze_backbone_bn=False, lr=1e-3,
        lr_backbone=1e-3, warmup_steps=0,
    )  # fmt: skip
    torch.manual_seed(0)
    before = build_detr(cfg, meta["categories"]).state_dict()
    model, prov = train_detr(
        [root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, None
    )
    after = model.state_dict()
    frozen = [k for k in after if ".embedder." in k or ".stages.0." in k or ".stages.1." in k]
    trained = [k for k in after if ".stages.3." in k and k.endswith("weight")]
    assert frozen and trained
    for k in frozen:  # weights and batch-norm statistics untouched
        torch.testing.assert_close(after[k], before[k], rtol=0, atol=0)
    assert any(not torch.equal(after[k], before[k]) for k in trained)
    assert prov["config"]["frozen_stages"] == 2 and np.isfinite(prov["loss_last"])
    assert type(model.model.backbone).__name__ == "RTDetrConvEncoder"


def test_frozen_stages_refuse_detr() -> None:
    d = dataclasses.replace(rt_cfg().detr, arch="detr", frozen_stages=2, dense_aux=0.0)
    with pytest.raises(ValueError, match="frozen_stages=2 caches RT-DETR"):
        train_detr([Path("nowhere")], ["a"], 1, d, torch.device("cpu"), 0, None)


def test_levels_add_the_stride_4_map_and_keep_the_default_fingerprint(baked) -> None:
    from cogrnav.perception.cli import Train, _config
    from cogrnav.perception.detr import _request

    cats = [f"c{i}" for i in range(5)]
    d = dataclasses.replace(rt_cfg().detr, levels=(1, 2, 3, 4), freeze_backbone_bn=False)
    model = build_detr(d, cats).train()
    assert model.config.feat_strides == [4, 8, 16, 32]
    assert model.config.encoder_in_channels == [64, 128, 256, 512]
    x = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    labels = [
        {"class_labels": torch.tensor([1]), "boxes": torch.tensor([[0.5, 0.5, 0.1, 0.1]])}
    ] * 2
    out = model(pixel_values=x, labels=labels)
    out.loss.backward()
    # The stride-4 map is really read: stage 1's weights get gradient from the encoder's input
    # projection of level 0, not only through the deeper stages.
    proj = model.model.encoder_input_proj[0][0].weight
    assert proj.shape[1] == 64 and proj.grad is not None and proj.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="levels=\\(2, 3\\)"):
        build_detr(dataclasses.replace(d, levels=(2, 3)), cats)
    root, _, _ = baked
    with pytest.raises(UsageError, match="--levels"):
        _config(Train(data=root, preset="quick", levels=(3, 2, 4)))
    four = _config(Train(data=root, preset="quick", levels=(1, 2, 3, 4)))
    assert four.detr.levels == (1, 2, 3, 4)
    # The default stays out of the reuse fingerprint: detectors saved before the field still match.
    cfg = rt_cfg()
    meta = {"categories": cats}
    assert "levels" not in _request(cfg, ["a"], meta)["config"]
    cfg.detr = d
    assert _request(cfg, ["a"], meta)["config"]["levels"] == [1, 2, 3, 4]


def test_detector_fit_tool_scores_queries_and_encoder_proposals(
    baked: tuple[Path, dict, PerceptionConfig],
) -> None:
    import subprocess
    import sys

    root, _, _ = baked
    tool = Path(__file__).resolve().parents[1] / "tools" / "detector_fit.py"
    res = subprocess.run(
        [sys.executable, str(tool), "--data", str(root), "--splits", "train", "test",
         "--views", "4", "--threads", "1"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    lines = res.stdout.splitlines()
    assert [ln.split()[:2] for ln in lines] == [
        ["train", "queries"], ["train", "encoder"], ["test", "queries"], ["test", "encoder"]
    ]  # fmt: skip
    assert all("mAP@0.5" in ln and "(4 views)" in ln for ln in lines)
    # Several IoU thresholds: one line each, in the order asked, for each split and readout.
    res = subprocess.run(
        [sys.executable, str(tool), "--data", str(root), "--splits", "test", "--views", "4",
         "--threads", "1", "--iou", "0.5", "0.1", "--image-size", "96"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert [ln.split()[:3] for ln in res.stdout.splitlines()] == [
        ["test", "queries", "mAP@0.5"], ["test", "queries", "mAP@0.1"],
        ["test", "encoder", "mAP@0.5"], ["test", "encoder", "mAP@0.1"],
    ]  # fmt: skip


def test_detector_fit_nms_keeps_the_best_of_overlapping_boxes() -> None:
    import importlib.util

    tool = Path(__file__).resolve().parents[1] / "tools" / "detector_fit.py"
    spec = importlib.util.spec_from_file_location("detector_fit", tool)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30]], dtype=np.float32)
    assert mod.nms(boxes, np.array([0.5, 0.9, 0.1])).tolist() == [1, 2]
