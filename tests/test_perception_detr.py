"""The DETR path: backbone initialisation, a tiny training run, export layout, eval, the CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.detr import (
    DETR_WEIGHTS,
    build_detr,
    export_rows,
    init_backbone,
    load_detr,
    train_detr,
)
from cogrnav.perception.resnet import ResNet18
from cogrnav.perception.stages import DETECTION_FILE, make_stages
from cogrnav.perception.toy import make_toy_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")


SPLITS = {"train": ["FloorPlan1", "FloorPlan2"], "val": ["FloorPlan21"], "test": ["FloorPlan22"]}
VIEWS = 4


def tiny_cfg() -> PerceptionConfig:
    """Smallest DETR that still exercises every part (1+1 layers, 10 queries, 64 px)."""
    cfg = PerceptionConfig.preset("smoke")
    cfg.detector = "detr"
    cfg.detr = dataclasses.replace(
        cfg.detr,
        steps=4,
        batch_size=2,
        image_size=64,
        num_queries=10,
        encoder_layers=1,
        decoder_layers=1,
        ffn_dim=128,
        lr=5e-4,
        lr_backbone=5e-5,
        score_threshold=0.0,  # keep every class's best query so the export has C rows
    )
    return cfg


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, PerceptionConfig]:
    """Toy dataset baked with ResNet-18 + a tiny DETR (trained in prepare, then exported)."""
    root = tmp_path_factory.mktemp("detr") / "data"
    cfg = tiny_cfg()
    return root, bake_toy(root, cfg, seed=5), cfg


def bake_toy(root: Path, cfg: PerceptionConfig, seed: int) -> dict:
    """Make the toy dataset at ``root`` and run both perception stages on it; returns its meta."""
    make_toy_dataset(root, SPLITS, views_per_scene=VIEWS, size=64, seed=seed)
    meta = json.loads((root / "dataset.json").read_text())
    scenes = [s for v in SPLITS.values() for s in v]
    for st in make_stages(cfg):
        meta["stages"][st.name] = st.prepare(root, meta, scenes)
        for s in scenes:
            st.run_scene(root / s, meta)
    return meta


def test_detr_backbone_equals_our_resnet18_after_initialisation() -> None:
    resnet = ResNet18(num_classes=22).eval()
    g = torch.Generator().manual_seed(0)
    for m in resnet.modules():  # non-trivial BN statistics so the comparison means something
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(m.num_features, generator=g) + 0.5)
    model = build_detr(tiny_cfg().detr, [f"c{i}" for i in range(22)]).eval()
    init_backbone(model, resnet.state_dict())
    x = torch.randn(1, 3, 96, 96, generator=g)
    with torch.no_grad():
        ours = resnet.features(x)[1]
        theirs = model.model.backbone(x, torch.ones(1, 96, 96, dtype=torch.long))[0][0]
    assert theirs.shape == ours.shape == (1, 512, 3, 3)
    torch.testing.assert_close(theirs, ours, rtol=1e-4, atol=1e-4)


def test_export_rows_keep_the_best_query_of_each_class() -> None:
    # 3 queries, 2 classes (+ no-object). Query 0 is class 0's best, query 2 is class 1's best.
    logits = torch.tensor([[4.0, 0.0, 0.0], [1.0, 0.0, 2.0], [0.0, 3.0, 0.0]])
    boxes = torch.tensor([[0.5, 0.5, 0.2, 0.4], [0.1, 0.1, 0.1, 0.1], [0.25, 0.75, 0.5, 0.5]])
    hidden = torch.arange(3 * 256, dtype=torch.float32).view(3, 256)
    r = export_rows(logits, boxes, hidden, width=200, height=100, threshold=0.5)
    assert r["labels"].tolist() == [0, 1]
    p = torch.tensor([4.0, 0.0, 0.0]).softmax(0)[0].item()
    np.testing.assert_allclose(r["scores"][0], p, rtol=1e-6)
    np.testing.assert_allclose(r["bboxes"], [[80, 30, 120, 70], [0, 50, 100, 100]], atol=1e-4)
    np.testing.assert_array_equal(r["features"], hidden[[0, 2]].numpy().astype(np.float16))
    assert r["features"].dtype == np.float16 and r["bboxes"].dtype == np.float32
    # A high threshold drops class 1 (p = e^3 / (e^3 + 2) ~ 0.91 survives, so use 0.95).
    assert export_rows(logits, boxes, hidden, 200, 100, threshold=0.95)["labels"].tolist() == [0]


def test_tiny_detr_training_reduces_the_hungarian_loss(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": [], "test": []}, views_per_scene=4)
    meta = json.loads((root / "dataset.json").read_text())
    cfg = tiny_cfg().detr
    cfg.steps = 16
    model, prov = train_detr(
        [root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, None
    )
    losses = [r["loss"] for r in prov["loss_curve"]]
    assert len(losses) == 16 and all(np.isfinite(losses))
    assert np.mean(losses[-4:]) < 0.9 * np.mean(losses[:4])
    assert prov["gt_boxes_seen"] > 0 and prov["backbone_init"] == "random"
    assert {"loss_ce", "loss_bbox", "loss_giou"} <= set(prov["loss_curve"][0])


def test_bake_with_detr_trains_on_train_scenes_evaluates_held_out_and_exports(trained) -> None:
    root, meta, _ = trained
    prov = meta["stages"]["detr"]
    assert prov["detector"] == "detr" and prov["label"] == "detr"
    assert prov["scenes"] == SPLITS["train"]
    assert prov["backbone_init"] == "resnet18 weights"
    assert set(prov["eval"]) == {"val", "test"}
    ev = prov["eval"]["val"]
    assert ev["scenes"] == ["FloorPlan21"] and ev["views"] == VIEWS
    assert 0.0 <= ev["mAP@0.5"] <= 1.0
    assert set(ev["AP@0.5"]) == set(meta["categories"])
    saved = json.loads((root / DETR_WEIGHTS / "provenance.json").read_text())
    assert saved["request"]["seed"] == 0 and saved["config"]["num_queries"] == 10
    C = len(meta["categories"])
    for scene in SPLITS["val"]:
        with h5py.File(root / scene / DETECTION_FILE) as f:
            assert f.attrs["detector"] == "detr"
            for key in f:
                g = f[key]
                k = len(g["labels"])
                assert k == C  # threshold 0: every class's best query is kept
                assert g["features"].shape == (k, 256) and g["features"].dtype == np.float16
                assert g["scores"].dtype == np.float32 and g["labels"].dtype == np.int64
                assert g["bboxes"].shape == (k, 4) and g["bboxes"].dtype == np.float32
                assert g["labels"][()].tolist() == list(range(C))
                b = g["bboxes"][()]
                assert (b >= 0).all() and (b[:, 2] <= 64).all() and (b[:, 3] <= 64).all()
                assert (b[:, 2] >= b[:, 0]).all() and (b[:, 3] >= b[:, 1]).all()
                assert ((g["scores"][()] > 0) & (g["scores"][()] <= 1)).all()


def test_saved_detector_reloads_and_reproduces_its_detections(trained) -> None:
    root, meta, cfg = trained
    from cogrnav.perception.stages import DetectionStage

    scene = root / "FloorPlan22"
    with h5py.File(scene / DETECTION_FILE) as f:
        before = {k: f[k]["features"][()] for k in f}
    model, prov = load_detr(root / DETR_WEIGHTS, torch.device("cpu"))
    assert prov["config"]["image_size"] == 64
    DetectionStage(cfg).run_scene(scene, meta)  # a fresh stage loads the saved weights
    with h5py.File(scene / DETECTION_FILE) as f:
        for k, v in before.items():
            np.testing.assert_array_equal(f[k]["features"][()], v)


def test_detector_cli_train_eval_export(trained, tmp_path: Path, capsys) -> None:
    from cogrnav.cli import main as cogrnav_main

    root, meta, _ = trained
    out = tmp_path / "eval.json"
    assert (
        cogrnav_main(["detector", "eval", "--data", str(root), "--split", "val", "--out", str(out)])
        == 0
    )
    res = json.loads(out.read_text())
    assert (
        res["scenes"] == ["FloorPlan21"]
        and res["mAP@0.5"] == meta["stages"]["detr"]["eval"]["val"]["mAP@0.5"]
    )
    assert "mAP@0.5" in capsys.readouterr().out

    args = ["detector", "export", "--data", str(root), "--scenes", "FloorPlan21",
            "--score-threshold", "0.99", "--no-progress"]  # fmt: skip
    assert cogrnav_main(args) == 0
    with h5py.File(root / "FloorPlan21" / DETECTION_FILE) as f:
        assert all((f[k]["scores"][()] >= 0.99).all() for k in f)
    assert (
        json.loads((root / "dataset.json").read_text())["stages"]["detr"]["score_threshold"] == 0.99
    )

    args = ["detector", "train", "--data", str(root), "--preset", "smoke", "--steps", "2",
            "--batch-size", "1", "--image-size", "32", "--layers", "1", "--num-queries", "5",
            "--force"]  # fmt: skip
    assert cogrnav_main(args) == 0
    saved = json.loads((root / DETR_WEIGHTS / "provenance.json").read_text())
    assert saved["config"]["steps"] == 2 and saved["config"]["num_queries"] == 5
    assert "val" in saved["eval"]


def test_train_no_evaluate_skips_the_held_out_pass_and_a_reuse_chooses_the_thresholds(
    trained, tmp_path: Path, capsys, monkeypatch
) -> None:
    """`detector train --no-evaluate` saves the detector without touching val or test (no
    mAP, no export thresholds); the same request later reuses it and chooses them then."""
    import shutil

    import cogrnav.perception.detr as detr_mod
    from cogrnav.cli import main as cogrnav_main

    src, _, _ = trained
    root = tmp_path / "data"
    shutil.copytree(src, root)
    real = detr_mod.evaluate_with_slots

    def no_pass(*a, **k):
        raise AssertionError("--no-evaluate ran a held-out forward pass")

    monkeypatch.setattr(detr_mod, "evaluate_with_slots", no_pass)
    args = ["detector", "train", "--data", str(root), "--preset", "smoke", "--steps", "2",
            "--batch-size", "1", "--image-size", "32", "--layers", "1", "--num-queries", "5"]  # fmt: skip
    assert cogrnav_main([*args, "--force", "--no-evaluate"]) == 0
    assert "not evaluated (--no-evaluate)" in capsys.readouterr().out
    saved = json.loads((root / DETR_WEIGHTS / "provenance.json").read_text())
    assert saved["eval"] == {} and "thresholds" not in saved
    assert cogrnav_main([*args, "--no-evaluate"]) == 0  # reused as it is: still no pass
    monkeypatch.setattr(detr_mod, "evaluate_with_slots", real)
    assert cogrnav_main(args) == 0  # the same request: reused, thresholds chosen now
    out = capsys.readouterr().out
    assert "export thresholds" in out
    again = json.loads((root / DETR_WEIGHTS / "provenance.json").read_text())
    assert again["seconds"] == saved["seconds"] and "thresholds" in again


@pytest.fixture(scope="module")
def trained_maps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, PerceptionConfig]:
    """Toy dataset baked with ResNet-18 maps + a tiny DETR that reads those stored maps."""
    root = tmp_path_factory.mktemp("detr_maps") / "data"
    cfg = tiny_cfg()
    cfg.bf16 = "off"  # float32 maps, so the pixel path can be compared closely
    cfg.detr = dataclasses.replace(cfg.detr, inputs="resnet18_maps", image_size=224, steps=6)
    return root, bake_toy(root, cfg, seed=6), cfg


def test_maps_detector_trains_on_stored_maps_and_exports(trained_maps) -> None:
    root, meta, _ = trained_maps
    prov = meta["stages"]["detr"]
    assert prov["inputs"] == "resnet18_maps" and prov["config"]["inputs"] == "resnet18_maps"
    saved = json.loads((root / DETR_WEIGHTS / "provenance.json").read_text())
    losses = [r["loss"] for r in saved["loss_curve"]]
    assert len(losses) == 6 and all(np.isfinite(losses))
    assert 0.0 <= prov["eval"]["test"]["mAP@0.5"] <= 1.0
    with h5py.File(root / "FloorPlan22" / DETECTION_FILE) as f:
        assert f.attrs["detector"] == "detr" and len(f) == VIEWS
        for key in f:
            assert f[key]["features"].shape == (len(meta["categories"]), 256)


def test_maps_detector_keeps_the_backbone_frozen_and_runs_on_pixels_too(trained_maps) -> None:
    """The saved model's backbone is the dataset's ResNet-18, so feeding it the image gives the
    same detections as feeding it the stored maps (up to the maps' float16 storage)."""
    from cogrnav.perception.data import SceneImages, to_tensor
    from cogrnav.perception.detr import SceneMaps, forward_detr
    from cogrnav.perception.stages import load_resnet

    root, _, _ = trained_maps
    model, prov = load_detr(root / DETR_WEIGHTS, torch.device("cpu"))
    resnet, _ = load_resnet(root, torch.device("cpu"))
    ours = resnet.state_dict()
    theirs = model.model.backbone.state_dict()
    # One weight checked by name: training did not move the (frozen) backbone.
    torch.testing.assert_close(
        theirs["model.embedder.embedder.convolution.weight"], ours["conv1.weight"]
    )
    with SceneImages(root / "FloorPlan21") as s, SceneMaps(root / "FloorPlan21") as m:
        keys = s.keys[:2]
        maps = torch.from_numpy(m.maps(keys))
        pixels = to_tensor([s.image(k) for k in keys], 224)
    with torch.no_grad():
        a = forward_detr(model, maps, "resnet18_maps")
        b = forward_detr(model, pixels, "pixels")
    assert a.logits.shape == b.logits.shape == (2, 10, len(prov["categories"]) + 1)
    torch.testing.assert_close(a.pred_boxes, b.pred_boxes, rtol=0, atol=2e-3)
    torch.testing.assert_close(a.logits, b.logits, rtol=0, atol=2e-2)


def test_maps_detector_needs_the_resnet_backbone_and_224px(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": [], "test": []}, views_per_scene=2)
    meta = json.loads((root / "dataset.json").read_text())
    cfg = dataclasses.replace(tiny_cfg().detr, inputs="resnet18_maps", image_size=224)
    with pytest.raises(ValueError, match="init_backbone"):
        train_detr([root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, None)
    sd = ResNet18(num_classes=22).state_dict()
    bad = dataclasses.replace(cfg, image_size=128)
    with pytest.raises(ValueError, match="224"):
        train_detr([root / "FloorPlan1"], meta["categories"], 1, bad, torch.device("cpu"), 0, sd)
    with pytest.raises(FileNotFoundError, match="resnet18_featuremap.hdf5"):
        train_detr([root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, sd)


def test_fine_tuning_from_a_local_pretrained_detector_replaces_the_class_head(
    tmp_path: Path,
) -> None:
    """``init_from`` (the paper preset's COCO DETR-R50 path). A COCO checkpoint cannot be
    downloaded here, so a tiny DETR with 91 labels saved by ``save_pretrained`` stands in for
    it: the fine-tuned model keeps its weights except the new 22-class head."""
    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": [], "test": []}, views_per_scene=4)
    meta = json.loads((root / "dataset.json").read_text())
    coco = build_detr(tiny_cfg().detr, [f"coco{i}" for i in range(91)])
    coco.save_pretrained(tmp_path / "coco")
    cfg = dataclasses.replace(tiny_cfg().detr, init_from=tmp_path / "coco", steps=2, lr=0.0)
    cfg.lr_backbone = 0.0
    model, prov = train_detr(
        [root / "FloorPlan1"], meta["categories"], 1, cfg, torch.device("cpu"), 0, None
    )
    assert model.class_labels_classifier.out_features == len(meta["categories"]) + 1
    assert prov["backbone_init"].startswith("pretrained detector")
    assert prov["config"]["init_from"] == str(tmp_path / "coco")
    ours, theirs = model.state_dict(), coco.state_dict()
    key = "model.backbone.model.embedder.embedder.convolution.weight"
    torch.testing.assert_close(ours[key], theirs[key])  # lr 0: the pretrained weights kept
    with pytest.raises(FileNotFoundError, match="save_pretrained"):
        bad = dataclasses.replace(cfg, init_from=tmp_path / "nothing")
        train_detr([root / "FloorPlan1"], meta["categories"], 1, bad, torch.device("cpu"), 0, None)


def test_export_uses_the_thresholds_chosen_on_val(
    trained, tmp_path: Path, capsys, monkeypatch
) -> None:
    """`detector calibrate` writes per-class thresholds into the provenance; `detector export`
    (and the bake's stage, and the footnote) then use them without a flag."""
    import shutil

    import cogrnav.perception.detr as detr_mod
    from cogrnav.cli import main as cogrnav_main
    from cogrnav.perception.slots import SlotScores
    from cogrnav.train.aids import detector_label

    src, meta, _ = trained
    root = tmp_path / "data"
    shutil.copytree(src, root)
    cats = list(meta["categories"])
    C = len(cats)
    real = detr_mod.evaluate_with_slots
    n = 400  # more views than the 4 of the toy's val so every class can be placed

    def slots_from_the_real_forward(model, scene_dirs, *a, **k):
        res, s = real(model, scene_dirs, *a, **k)
        # Keep the real forward (and its record) but make the slots placeable: class k is
        # present, and hit, exactly when its score clears (k + 1) / (C + 2).
        rng = np.random.default_rng(len(scene_dirs))
        scores = rng.random((n, C))
        hit = scores >= (np.arange(C) + 1) / (C + 2)
        return res, SlotScores(scores, hit, hit.copy())

    monkeypatch.setattr(detr_mod, "evaluate_with_slots", slots_from_the_real_forward)
    assert cogrnav_main(["detector", "calibrate", "--data", str(root)]) == 0
    assert "export thresholds chosen on val" in capsys.readouterr().out
    rec = json.loads((root / DETR_WEIGHTS / "provenance.json").read_text())["thresholds"]
    assert rec["split"] == "val" and rec["fallback"] == [] and set(rec["per_class"]) == set(cats)
    assert "test" in rec and rec["per_class_f1"] == 1.0  # the cuts are found exactly
    vec = np.array([rec["per_class"][c] for c in cats])
    assert (np.diff(vec) > 0).all()  # one threshold per class, in the order of their cuts

    assert cogrnav_main(["detector", "export", "--data", str(root), "--no-progress"]) == 0
    st = json.loads((root / "dataset.json").read_text())["stages"]["detr"]
    assert st["export_threshold"] == "per-class, chosen on val" and st["score_threshold"] is None
    assert "threshold per-class, chosen on val" in detector_label(root)
    with h5py.File(root / "FloorPlan22" / DETECTION_FILE) as f:
        for key in f:
            lab, sc = f[key]["labels"][()], f[key]["scores"][()]
            assert (sc >= vec[lab].astype(np.float32)).all()
    # the bake's stage reads the same thresholds (no explicit config threshold)
    from cogrnav.perception.stages import DetectionStage

    cfg = tiny_cfg()
    cfg.detr.score_threshold = None
    assert np.allclose(DetectionStage(cfg)._models(root)["thresholds"], vec)
    cfg.detr.score_threshold = 0.5  # an explicit one wins
    assert DetectionStage(cfg)._models(root)["thresholds"] == 0.5
    # so does the robot runtime's dataset detector, which keeps the export's thresholds
    from cogrnav.deploy.detectors import make_detector
    from cogrnav.offline.reader import OfflineDataset

    det = make_detector("dataset", OfflineDataset(root), None, torch.device("cpu"))
    assert np.allclose(det.threshold, vec) and det.info["thresholds"] == "per-class, chosen on val"
    rgb = np.zeros((64, 64, 3), np.uint8)
    rows = det.detect(rgb, torch.zeros(256, 4, 4), np.zeros((512, 7, 7), np.float16), None)
    assert (rows["scores"] >= vec[rows["labels"]].astype(np.float32)).all()
    assert (
        make_detector("dataset", OfflineDataset(root), None, torch.device("cpu"), 0.2).threshold
        == 0.2
    )


def test_view_outcome_sorts_slots_into_hits_false_alarms_and_misses() -> None:
    from cogrnav.perception.figure import view_outcome

    gt_boxes = np.array([[0, 0, 10, 10], [50, 50, 60, 60], [20, 20, 30, 30]], dtype=np.float32)
    gt_labels = np.array([0, 1, 2])
    best_p = np.array([0.9, 0.8, 0.1, 0.7])
    best_b = np.array(
        [[0, 0, 10, 10], [0, 40, 10, 50], [20, 20, 30, 30], [80, 80, 90, 90]], dtype=np.float32
    )
    o = view_outcome(best_p, best_b, 0.5, gt_boxes, gt_labels)
    # 0 on its box; 1 written off its box (and so its gt is missed); 2 on its box but below the
    # threshold (missed, not written); 3 written with no gt of its class (a false alarm).
    assert o.hits.tolist() == [0] and o.false.tolist() == [1, 3] and o.missed.tolist() == [1, 2]
    per_class = np.array([np.inf, 0.5, 0.05, 0.95])  # class 0 switched off, 2's cut lowered
    o = view_outcome(best_p, best_b, per_class, gt_boxes, gt_labels)
    assert o.hits.tolist() == [2] and o.false.tolist() == [1] and o.missed.tolist() == [0, 1]


def test_detector_show_draws_the_export_slots_of_a_split(trained, tmp_path: Path, capsys) -> None:
    """`cogrnav detector show` counts what it draws: at threshold 0 every class slot is written,
    so hits + false alarms = classes x views, and hits + misses = the (view, class) pairs with
    gt, counted here from the gt boxes themselves."""
    from PIL import Image

    from cogrnav.cli import main as cogrnav_main
    from cogrnav.perception.data import SceneImages, min_pixels_of
    from cogrnav.perception.figure import pick_views

    root, meta, _ = trained
    out = tmp_path / "det.png"
    args = ["detector", "show", "--data", str(root), "--split", "test", "--views", "3",
            "--cols", "2", "--out", str(out), "--score-threshold", "0"]  # fmt: skip
    assert cogrnav_main(args) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    cats = list(meta["categories"])
    items = pick_views([root / s for s in meta["splits"]["test"]], cats, min_pixels_of(meta), 3)
    assert len(items) == 3
    dirs = [root / s for s in meta["splits"]["test"]]
    two_each = pick_views(dirs, cats, min_pixels_of(meta), 2 * len(dirs))
    assert [d for d, _ in two_each] == [d for d in dirs for _ in range(2)]  # every room shown
    present = 0
    for d, k in items:
        with SceneImages(d) as s:
            present += len(set(s.boxes(k, cats, min_pixels_of(meta)).labels.tolist()))
    counts = dict(zip(("hits", "false", "missed"),
                      (int(line.split(f" {w}")[0].split()[-1]) for w in ("hits", "false", "missed")),
                      strict=True))  # fmt: skip
    assert f"{out}: 3 test views" in line and "0 for every class (set)" in line
    assert counts["hits"] + counts["false"] == len(cats) * 3
    assert counts["hits"] + counts["missed"] == present
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 600 and im.size[1] > 700  # 2 x 2 views
    assert cogrnav_main(["detector", "show", "--data", str(root), "--views", "0"]) == 2
