"""``features = "detector"``: one forward of the learned dense detector writes the agent's
ResNet-18 maps and the detections. The files must be what the two stages would write with that
trunk and that detector, the held-out scores those of the separate evaluation, and a resumed
bake must reuse them."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import torch

from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.data import SceneImages
from cogrnav.perception.detr import DETR_WEIGHTS, evaluate_with_slots, load_detr
from cogrnav.perception.resnet import extract_features
from cogrnav.perception.stages import (
    DETECTION_FILE,
    RESNET_FILE,
    load_resnet,
    make_stages,
    write_detections,
)
from cogrnav.perception.toy import make_toy_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SPLITS = {"train": ["FloorPlan1", "FloorPlan2"], "val": ["FloorPlan21"], "test": ["FloorPlan22"]}
SCENES = [s for v in SPLITS.values() for s in v]


def _cfg(arch: str, size: int) -> PerceptionConfig:
    cfg = PerceptionConfig.preset("smoke")
    cfg.detector = "detr"
    cfg.with_arch("smoke", arch)
    cfg.bf16 = "off"  # float32 everywhere: the comparisons below are then exact
    cfg.features = "detector"
    cfg.batch_size = 4
    cfg.detr = dataclasses.replace(
        cfg.detr, train_bf16=False, steps=6, batch_size=2, image_size=size
    )
    return cfg


def _bake(root: Path, cfg: PerceptionConfig) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The bake's order: resnet18 prepare + scenes, then detr prepare + scenes."""
    meta = json.loads((root / "dataset.json").read_text())
    infos = []
    for st in make_stages(cfg):
        meta["stages"][st.name] = st.prepare(root, meta, SCENES)
        infos += [st.run_scene(root / s, meta) for s in SCENES]
    (root / "dataset.json").write_text(json.dumps(meta))
    return meta, infos


def _read(path: Path) -> dict[str, dict[str, np.ndarray]]:
    with h5py.File(path) as f:
        return {k: {n: f[k][n][()] for n in f[k]} for k in f}


@pytest.mark.parametrize(("arch", "size"), [("centernet", 224), ("centernet_detr", 64)])
def test_one_pass_writes_what_the_two_stages_would(arch: str, size: int, tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, SPLITS, views_per_scene=5, size=size, seed=3)
    cfg = _cfg(arch, size)
    meta, infos = _bake(root, cfg)
    assert all(i["one_pass"] for i in infos)
    assert all(i["seconds"] >= 0 for i in infos)
    rprov = meta["stages"]["resnet18"]
    assert rprov["source"].startswith(f"trunk of the learned {arch} detector")
    dprov = meta["stages"]["detr"]
    assert set(dprov["eval"]) == {"val", "test"}
    assert dprov["one_pass"]["held_out_scenes"] == ["FloorPlan21", "FloorPlan22"]
    from cogrnav.train.aids import detector_label

    # every table's footnote says where the agent's features came from
    assert detector_label(root).endswith("the agent's ResNet-18 features are its trunk's)")

    # The maps are the saved trunk's own features, as the robot runtime computes them.
    device = torch.device("cpu")
    resnet, _ = load_resnet(root, device)
    model, prov = load_detr(root / DETR_WEIGHTS, device)
    trunk = {k: v.contiguous() for k, v in model.resnet.state_dict().items()}
    for k, v in resnet.state_dict().items():
        torch.testing.assert_close(v, trunk[k])
    for scene in ("FloorPlan1", "FloorPlan22"):
        with SceneImages(root / scene) as s, h5py.File(root / scene / RESNET_FILE) as f:
            assert set(f) == set(s.keys) and f.attrs["weights_sha256"] == rprov["weights_sha256"]
            imgs = [s.image(k) for k in s.keys]
            _, c4 = extract_features(resnet, imgs, device, False)
            stored = np.concatenate([f[k][()] for k in s.keys])
        np.testing.assert_allclose(stored, c4.numpy().astype(np.float16), rtol=0, atol=2e-3)

    # The held-out scores are those of the separate evaluation of the same detector.
    for split, scenes in (("val", SPLITS["val"]), ("test", SPLITS["test"])):
        res, _ = evaluate_with_slots(
            model, [root / s for s in scenes], list(meta["categories"]), int(meta.get(
                "visibility_min_pixels", 1)), size, device, 4, "pixels", False,
        )  # fmt: skip
        assert dprov["eval"][split]["mAP@0.5"] == res["mAP@0.5"]
        assert dprov["eval"][split]["AP@0.5"] == res["AP@0.5"]

    # The detections are what the detr stage exports with this detector and its thresholds,
    # on the held-out scenes (written after the thresholds) and on the others alike.
    from cogrnav.perception.detr import export_thresholds

    thresholds, _ = export_thresholds(prov, list(prov["categories"]), None)
    models = {"detr": model, "thresholds": thresholds, "image_size": size, "inputs": "pixels"}
    n_rows = 0
    for scene in SCENES:
        one = _read(root / scene / DETECTION_FILE)
        write_detections(root / scene, meta, cfg, models, "detr")
        two = _read(root / scene / DETECTION_FILE)
        assert set(one) == set(two)
        for k in one:
            assert one[k]["labels"].tolist() == two[k]["labels"].tolist()
            for n in ("scores", "bboxes", "features"):
                np.testing.assert_allclose(one[k][n], two[k][n], rtol=1e-5, atol=1e-5)
            n_rows += len(one[k]["labels"])
    assert n_rows > 0


def test_a_resumed_one_pass_bake_reuses_the_detector_and_the_files(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, SPLITS, views_per_scene=4, size=64, seed=4)
    cfg = _cfg("centernet", 64)
    meta, _ = _bake(root, cfg)
    stamp = {s: (root / s / RESNET_FILE).stat().st_mtime_ns for s in SCENES}
    time.sleep(0.01)
    again, infos = _bake(root, cfg)
    assert again["stages"]["detr"]["seconds"] == meta["stages"]["detr"]["seconds"]  # not retrained
    assert again["stages"]["detr"]["one_pass"] == meta["stages"]["detr"]["one_pass"]  # not rescored
    assert {s: (root / s / RESNET_FILE).stat().st_mtime_ns for s in SCENES} == stamp
    assert all(i["one_pass"] for i in infos)
    # A scene whose files went missing is written again, from one forward.
    (root / "FloorPlan2" / DETECTION_FILE).unlink()
    st = make_stages(cfg)[0]
    info = st.run_scene(root / "FloorPlan2", again)
    assert info["views"] == 4 and (root / "FloorPlan2" / DETECTION_FILE).is_file()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"detector": "oracle"}, "--detector detr"),
        ({"detector_arch": "rt_detr"}, "centernet"),
        ({"resnet_weights": Path("w.pt")}, "resnet_weights"),
    ],
)
def test_features_detector_needs_a_learned_dense_detector(
    change: dict[str, Any], match: str, tmp_path: Path
) -> None:
    from cogrnav.errors import UsageError
    from cogrnav.sources.bake import BakeConfig, make_stages, stage_fingerprint
    from cogrnav.sources.synthetic import WorldConfig

    ok = BakeConfig(
        out=tmp_path / "d", preset="smoke", detector="detr", detector_arch="centernet",
        features="detector",
    )  # fmt: skip
    assert stage_fingerprint(ok, "resnet18", 64)["weights"] == "detector trunk"
    assert make_stages(ok, 64, WorldConfig())[1].one_pass is not None
    with pytest.raises(UsageError, match=match):
        make_stages(dataclasses.replace(ok, **change), 64, WorldConfig())
