"""Perception at bake time: ResNet-18, GloVe, oracle detections, the bake stages, AP."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from cogrnav.categories import ITHOR, ROBOTHOR, object_type
from cogrnav.perception.ap import ImageDetections, average_precision, mean_average_precision
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.glove import category_vectors, load_glove
from cogrnav.perception.oracle import ORACLE_LABEL, box_pool
from cogrnav.perception.resnet import ResNet18, load_state_dict_file, resnet_from_state_dict
from cogrnav.perception.stages import (
    DETECTION_FILE,
    RESNET_FILE,
    DetectionStage,
    ResNetStage,
    make_stages,
)
from cogrnav.perception.toy import make_toy_dataset
from cogrnav.sources.stage import Stage


def torchvision_resnet18_shapes() -> dict[str, tuple[int, ...]]:
    """torchvision's ResNet-18 state-dict keys and shapes, written out independently of our model."""
    shapes: dict[str, tuple[int, ...]] = {"conv1.weight": (64, 3, 7, 7)}

    def bn(prefix: str, c: int) -> None:
        for f in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"{prefix}.{f}"] = (c,)
        shapes[f"{prefix}.num_batches_tracked"] = ()

    bn("bn1", 64)
    cin = 64
    for li, c in enumerate((64, 128, 256, 512), 1):
        for b in (0, 1):
            p = f"layer{li}.{b}"
            shapes[f"{p}.conv1.weight"] = (c, cin if b == 0 else c, 3, 3)
            bn(f"{p}.bn1", c)
            shapes[f"{p}.conv2.weight"] = (c, c, 3, 3)
            bn(f"{p}.bn2", c)
            if b == 0 and li > 1:
                shapes[f"{p}.downsample.0.weight"] = (c, cin, 1, 1)
                bn(f"{p}.downsample.1", c)
        cin = c
    shapes["fc.weight"] = (1000, 512)
    shapes["fc.bias"] = (1000,)
    return shapes


def synthetic_state_dict(seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    sd: dict[str, torch.Tensor] = {}
    for k, s in torchvision_resnet18_shapes().items():
        if k.endswith("num_batches_tracked"):
            sd[k] = torch.tensor(100)
        elif k.endswith("running_var"):
            sd[k] = torch.rand(s, generator=g) + 0.5
        else:
            sd[k] = torch.randn(s, generator=g) * 0.05
    return sd


pytestmark = pytest.mark.usefixtures("one_torch_thread")


SPLITS = {"train": ["FloorPlan1", "FloorPlan2"], "val": ["FloorPlan21"], "test": []}
VIEWS = 6


def make_toy(root: Path, seed: int = 3) -> dict:
    # Not square on purpose: catches width/height mix-ups in box scaling and pooling.
    return make_toy_dataset(root, SPLITS, views_per_scene=VIEWS, size=(64, 48), seed=seed)


@pytest.fixture()
def toy(tmp_path: Path) -> tuple[Path, dict]:
    """A fresh, unbaked toy dataset (images + gt boxes only)."""
    return tmp_path / "data", make_toy(tmp_path / "data")


@pytest.fixture(scope="module")
def baked(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict]:
    """A toy dataset with both perception stages baked (smoke preset, oracle detector)."""
    root = tmp_path_factory.mktemp("baked") / "data"
    views = make_toy(root)
    meta = _bake(root, make_stages(smoke_cfg(detector="oracle")))
    return root, views, meta


def smoke_cfg(**kw: object) -> PerceptionConfig:
    cfg = PerceptionConfig.preset("smoke")
    return dataclasses.replace(cfg, **kw)  # type: ignore[arg-type]


def _meta(root: Path) -> dict:
    return json.loads((root / "dataset.json").read_text())


def _all_scenes(meta: dict) -> list[str]:
    return [s for names in meta["splits"].values() for s in names]


def _bake(root: Path, stages: list) -> dict:
    """What the bake orchestrator does with our stages: prepare once, then run_scene per scene."""
    meta = _meta(root)
    for st in stages:
        meta["stages"][st.name] = st.prepare(root, meta, _all_scenes(meta))
        for s in _all_scenes(meta):
            info = st.run_scene(root / s, meta)
            assert info["views"] == VIEWS
    return meta


# --- ResNet-18 -----------------------------------------------------------------------------


def test_resnet_has_torchvision_names_and_loads_a_saved_state_dict_strictly(tmp_path: Path) -> None:
    ours = {k: tuple(v.shape) for k, v in ResNet18().state_dict().items()}
    assert ours == torchvision_resnet18_shapes()
    sd = synthetic_state_dict()
    path = tmp_path / "resnet18-imagenet.pth"
    torch.save(sd, path)
    model = resnet_from_state_dict(load_state_dict_file(path)).eval()
    for k, v in model.state_dict().items():
        assert torch.equal(v, sd[k]), k
    c3, c4 = model.features(torch.zeros(1, 3, 224, 224))
    assert c3.shape == (1, 256, 14, 14) and c4.shape == (1, 512, 7, 7)
    del sd["layer3.1.bn2.bias"]
    with pytest.raises(ValueError, match="layer3.1.bn2.bias"):
        resnet_from_state_dict(sd)


def test_resnet_self_pretraining_is_deterministic_and_uses_train_scenes_only(toy) -> None:
    root, _ = toy
    meta = _meta(root)
    stage = ResNetStage(smoke_cfg())
    assert isinstance(stage, Stage)
    prov = stage.prepare(root, meta, _all_scenes(meta))
    assert prov["source"] == "self-pretrained"
    assert prov["scenes"] == SPLITS["train"] and prov["views"] == 2 * VIEWS
    assert prov["steps"] == 3 and prov["seed"] == 0 and np.isfinite(prov["loss_last10"])
    sha = prov["weights_sha256"]
    assert (root / "weights" / "resnet18.pt").exists()
    assert json.loads((root / "weights" / "resnet18.json").read_text())["weights_sha256"] == sha
    # Resumable: a second prepare with the same request reuses the weights.
    assert stage.prepare(root, meta, _all_scenes(meta))["weights_sha256"] == sha

    # Same seed, fresh copy of the data -> bit-identical weights; another seed -> different ones.
    other = root.parent / "other"
    make_toy(other)
    assert ResNetStage(smoke_cfg()).prepare(other, meta, _all_scenes(meta))["weights_sha256"] == sha
    prov2 = ResNetStage(smoke_cfg(seed=1)).prepare(other, meta, _all_scenes(meta))
    assert prov2["weights_sha256"] != sha and prov2["request"]["seed"] == 1


def test_resnet_stage_writes_one_float16_map_per_view_deterministically(baked) -> None:
    root, views, meta = baked
    assert meta["stages"]["resnet18"]["source"] == "self-pretrained"
    scene = root / "FloorPlan21"
    with h5py.File(scene / RESNET_FILE) as f:
        assert sorted(f.keys()) == sorted(views["FloorPlan21"])
        first = sorted(f.keys())[0]
        a = f[first][()]
        assert a.shape == (1, 512, 7, 7) and a.dtype == np.float16
        assert np.isfinite(a).all() and a.std() > 0
        assert f.attrs["weights_sha256"] == meta["stages"]["resnet18"]["weights_sha256"]
        # Different views give different maps.
        assert not np.array_equal(f[sorted(f.keys())[1]][()], a)
    # Deterministic features: a re-run (fresh stage object) writes the same numbers.
    ResNetStage(smoke_cfg()).run_scene(scene, meta)
    with h5py.File(scene / RESNET_FILE) as f:
        assert np.array_equal(f[first][()], a)


def test_resnet_stage_refuses_random_weights_and_records_a_user_file(toy) -> None:
    root, _ = toy
    meta = _meta(root)
    with pytest.raises(ValueError, match="pretrain_steps"):
        ResNetStage(smoke_cfg(pretrain_steps=0)).prepare(root, meta, _all_scenes(meta))
    path = root.parent / "imagenet.pth"
    torch.save(synthetic_state_dict(), path)
    prov = ResNetStage(smoke_cfg(resnet_weights=path, pretrain_steps=0)).prepare(
        root, meta, _all_scenes(meta)
    )
    import hashlib

    assert prov["source"] == "user file"
    assert prov["path"] == str(path.resolve())
    assert prov["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    with pytest.raises(FileNotFoundError, match="resnet_weights"):
        ResNetStage(smoke_cfg(resnet_weights=root / "nope.pth")).prepare(root, meta, [])


# --- oracle detections ---------------------------------------------------------------------


def test_box_pool_is_the_area_weighted_mean_inside_the_box() -> None:
    fmap = torch.arange(16, dtype=torch.float32).view(1, 4, 4)  # cell (i, j) holds 4i + j
    # 64x64 image -> 16-px cells. Exactly cell (1, 2):
    out = box_pool(fmap, np.array([[32, 16, 48, 32]]), 64, 64)
    assert out.shape == (1, 1) and out.item() == pytest.approx(6.0)
    # Half of cell (0,0) and half of cell (0,1) in x, all of row 0: mean of 0 and 1.
    out = box_pool(fmap, np.array([[8, 0, 24, 16]]), 64, 64)
    assert out.item() == pytest.approx(0.5)
    # A box covering 3/4 of cell (0,0)'s width plus 1/4 of cell (0,1): weights 12 and 4.
    out = box_pool(fmap, np.array([[4, 0, 20, 16]]), 64, 64)
    assert out.item() == pytest.approx((0 * 12 + 1 * 4) / 16)
    assert box_pool(fmap, np.zeros((0, 4)), 64, 64).shape == (0, 1)


def test_oracle_detections_match_the_ground_truth_objects_of_each_frame(baked) -> None:
    root, views, meta = baked
    assert meta["stages"]["detr"]["label"] == ORACLE_LABEL
    min_px = meta["visibility_min_pixels"]
    cats = meta["categories"]
    checked = 0
    for scene, by_key in views.items():
        with h5py.File(root / scene / DETECTION_FILE) as f:
            assert f.attrs["detector"] == ORACLE_LABEL
            assert sorted(f.keys()) == sorted(by_key)
            for key, view in by_key.items():
                g = f[key]
                feats, scores = g["features"][()], g["scores"][()]
                labels, boxes = g["labels"][()], g["bboxes"][()]
                k = len(labels)
                assert feats.shape == (k, 256) and feats.dtype == np.float16
                assert scores.dtype == np.float32 and labels.dtype == np.int64
                assert boxes.shape == (k, 4) and boxes.dtype == np.float32
                assert (scores == 1.0).all()
                # Every object with enough visible pixels in the id buffer is detected once,
                # with its category and the exact box of its pixels.
                expected = []
                for i, oid in enumerate(view.object_ids):
                    ys, xs = np.nonzero(view.ids == i + 1)
                    if len(xs) >= min_px:
                        expected.append(
                            (
                                cats.index(object_type(oid)),
                                xs.min(),
                                ys.min(),
                                xs.max() + 1,
                                ys.max() + 1,
                            )
                        )
                got = sorted((int(lb), *map(int, b)) for lb, b in zip(labels, boxes, strict=True))
                assert got == sorted(tuple(int(v) for v in e) for e in expected)
                checked += k
    assert checked > 10


def test_oracle_detections_are_deterministic(baked) -> None:
    root, _, _ = baked
    scene = root / "FloorPlan1"
    with h5py.File(scene / DETECTION_FILE) as f:
        before = {k: {n: f[k][n][()] for n in f[k]} for k in f}
    # fuse_oracle=False: the detection stage's own ResNet-18 pass, against the file the fused
    # resnet18 stage wrote (the bake's default): identical arrays.
    info = DetectionStage(smoke_cfg(fuse_oracle=False)).run_scene(scene, _meta(root))
    assert "fused" not in info
    with h5py.File(scene / DETECTION_FILE) as f:
        assert set(f) == set(before)
        for k, cols in before.items():
            assert set(f[k]) == set(cols)
            for n, arr in cols.items():
                assert np.array_equal(f[k][n][()], arr), (k, n)


def test_fused_oracle_file_is_reused_only_when_it_matches(baked, tmp_path: Path) -> None:
    import shutil

    root, _, meta = baked
    copy = tmp_path / "data"
    shutil.copytree(root, copy)
    scene = copy / "FloorPlan1"
    stage = DetectionStage(smoke_cfg())
    info = stage.run_scene(scene, _meta(copy))
    assert info["fused"] and info["views"] == VIEWS and info["detections"] > 0
    with h5py.File(scene / DETECTION_FILE, "a") as f:  # as if other weights had made it
        f.attrs["resnet_weights_sha256"] = "0" * 64
    assert "fused" not in DetectionStage(smoke_cfg()).run_scene(scene, _meta(copy))
    with h5py.File(scene / DETECTION_FILE) as f:  # rewritten with the dataset's weights
        assert f.attrs["resnet_weights_sha256"] == meta["stages"]["resnet18"]["weights_sha256"]


def test_detection_stage_needs_the_resnet_stage_first(toy) -> None:
    root, _ = toy
    with pytest.raises(FileNotFoundError, match="resnet18"):
        DetectionStage(smoke_cfg()).prepare(root, _meta(root), [])
    with pytest.raises(ValueError, match="detector"):
        DetectionStage(smoke_cfg(detector="yolo"))  # type: ignore[arg-type]


def test_stages_survive_pickling_for_worker_processes(baked) -> None:
    import pickle

    root, _, meta = baked
    stage = DetectionStage(smoke_cfg())
    stage.run_scene(root / "FloorPlan2", meta)  # fills the model cache
    assert stage._cache
    clone = pickle.loads(pickle.dumps(stage))
    assert clone._cache == {}
    assert clone.run_scene(root / "FloorPlan2", meta)["views"] == VIEWS


def test_presets_exist_and_are_independent_copies() -> None:
    a = PerceptionConfig.preset("quick")
    a.detr.steps = 1
    assert PerceptionConfig.preset("quick").detr.steps != 1
    assert PerceptionConfig.preset("paper").device == "cuda"
    with pytest.raises(ValueError, match="preset"):
        PerceptionConfig.preset("huge")


def test_use_bf16_reads_the_instance_setting_not_the_class_default(monkeypatch) -> None:
    import cogrnav.perception.resnet as resnet

    cpu = torch.device("cpu")
    monkeypatch.setattr(resnet, "bf16_supported", lambda device: True)
    assert PerceptionConfig(bf16="off").use_bf16(cpu) is False
    assert PerceptionConfig(bf16="auto").use_bf16(cpu) is True
    monkeypatch.setattr(resnet, "bf16_supported", lambda device: False)
    assert PerceptionConfig(bf16="on").use_bf16(cpu) is True
    assert PerceptionConfig(bf16="auto").use_bf16(cpu) is False


# --- GloVe ---------------------------------------------------------------------------------


def test_glove_category_vectors_average_the_words_of_camelcase_names() -> None:
    v = category_vectors(ITHOR.categories)
    assert v.shape == (22, 50) and v.dtype == np.float32
    g = load_glove(50)
    i = ITHOR.categories.index("CellPhone")
    np.testing.assert_allclose(v[i], (g.vector("cell") + g.vector("phone")) / 2, rtol=1e-6)
    np.testing.assert_allclose(v[ITHOR.categories.index("Bowl")], g.vector("bowl"))
    assert len({tuple(r) for r in v}) == 22
    assert category_vectors(ROBOTHOR.categories).shape == (22, 50)
    with pytest.raises(ValueError, match="300"):
        category_vectors(ITHOR.categories, dim=300)


def test_glove_reads_a_local_text_file_of_another_width(tmp_path: Path) -> None:
    path = tmp_path / "glove.tiny.4d.txt"
    path.write_text("cell 1 0 0 0\nphone 0 1 0 0\nbowl 0 0 1 0\nthe 9 9 9 9\n")
    v = category_vectors(["CellPhone", "Bowl"], dim=4, path=path)
    np.testing.assert_allclose(v, [[0.5, 0.5, 0, 0], [0, 0, 1, 0]])
    with pytest.raises(KeyError, match="Sink"):
        category_vectors(["Sink"], dim=4, path=path)
    with pytest.raises(ValueError, match="width"):
        category_vectors(["Bowl"], dim=3, path=path)


# --- AP ------------------------------------------------------------------------------------


def test_average_precision_on_hand_checked_cases() -> None:
    assert average_precision(np.array([0.9, 0.8]), np.array([1, 1]), 2) == pytest.approx(1.0)
    # A false positive ranked first: precision 1/2 at recall 1 -> AP 0.5.
    assert average_precision(np.array([0.9, 0.8]), np.array([0, 1]), 1) == pytest.approx(0.5)
    # Half the ground truth found, perfectly ranked: AP 0.5.
    assert average_precision(np.array([0.9]), np.array([1]), 2) == pytest.approx(0.5)
    assert np.isnan(average_precision(np.array([0.5]), np.array([0]), 0))


def test_map_matches_each_ground_truth_box_once_at_iou_half() -> None:
    gt = np.array([[0, 0, 10, 10], [20, 20, 30, 30]], dtype=np.float32)
    im = ImageDetections(
        boxes=np.array(
            [[0, 0, 10, 10], [0, 0, 10, 10], [20, 20, 30, 40], [50, 50, 60, 60]], np.float32
        ),
        scores=np.array([0.9, 0.8, 0.7, 0.6]),
        labels=np.array([0, 0, 1, 0]),
        gt_boxes=gt,
        gt_labels=np.array([0, 1]),
    )
    m, ap, n = mean_average_precision([im], num_classes=3)
    assert ap[0] == pytest.approx(1.0)  # the duplicate and the stray rank below the hit
    assert ap[1] == pytest.approx(1.0)  # IoU 100/200 = 0.5 counts
    assert np.isnan(ap[2]) and list(n) == [1, 1, 0]
    assert m == pytest.approx(1.0)
    im.scores = np.array([0.5, 0.8, 0.7, 0.9])  # the stray now ranks first for class 0
    _, ap, _ = mean_average_precision([im], num_classes=3)
    assert ap[0] == pytest.approx(0.5)


# --- a real rendered frame -----------------------------------------------------------------


def test_oracle_boxes_match_the_objects_of_a_rendered_frame(tmp_path: Path) -> None:
    """World-stage files of a generated scene (a few viewpoints, the real renderer) -> oracle
    detections whose boxes are exactly the rendered pixels of the object they name."""
    scenes = pytest.importorskip("cogrnav.scenes")
    render = pytest.importorskip("cogrnav.render")
    synthetic = pytest.importorskip("cogrnav.sources.synthetic")
    if not hasattr(synthetic, "write_world"):
        pytest.skip("cogrnav.sources.synthetic.write_world is not available")
    scene = scenes.generate("FloorPlan1", seed=0)
    w, h = 96, 72
    wcfg = synthetic.WorldConfig(image_size=(w, h), image_format="png")
    try:
        r = render.Renderer(width=w, height=h, fov=90.0)
    except Exception as e:  # no EGL on this machine
        pytest.skip(f"renderer unavailable: {e}")
    root = tmp_path / "data"
    frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    try:
        r.load(scene)

        def view(x: float, z: float, rot: int, hor: int) -> tuple[np.ndarray, list]:
            rgb, ids = r.render(x, z, rot, hor)
            frames[f"{x:.2f}|{z:.2f}|{rot}|{hor}"] = (rgb, ids)
            return rgb, render.annotate(scene, ids, x, z, rot, hor, scene.camera_height)

        synthetic.write_world(
            root / "FloorPlan1", scene.reachable[:1], scene.agent_y, view, wcfg,
            scene.to_json(), scene.types(),
        )  # fmt: skip
    finally:
        r.close()
    meta = {
        "family": "ithor",
        "image_size": [w, h],
        "visibility_min_pixels": wcfg.min_pixels(),
        "categories": list(ITHOR.categories),
        "targets": list(ITHOR.targets),
        "splits": {"train": ["FloorPlan1"], "val": [], "test": []},
        "stages": {},
    }
    (root / "dataset.json").write_text(json.dumps(meta))
    resnet_stage, det_stage = make_stages(smoke_cfg(detector="oracle"))
    meta["stages"]["resnet18"] = resnet_stage.prepare(root, meta, ["FloorPlan1"])  # weights only
    meta["stages"]["detr"] = det_stage.prepare(root, meta, ["FloorPlan1"])
    det_stage.run_scene(root / "FloorPlan1", meta)
    by_id = {o.object_id: i for i, o in enumerate(scene.objects)}
    checked = 0
    with h5py.File(root / "FloorPlan1" / DETECTION_FILE) as f:
        gt = json.loads((root / "FloorPlan1" / "gt_boxes.json").read_text())
        for key, (_, ids) in frames.items():
            if key not in f:
                continue  # write_world only visits graph nodes; frames may hold extra renders
            labels, boxes = f[key]["labels"][()], f[key]["bboxes"][()]
            rows = [row for row in gt[key] if object_type(row[0]) in ITHOR.categories]
            rows = [row for row in rows if row[5] >= meta["visibility_min_pixels"]]
            assert len(labels) == len(rows)
            for lab, box in zip(labels, boxes, strict=True):
                # The detection claims category `lab` at `box`: some object of that category
                # must have exactly that box in the rendered id buffer.
                matches = []
                for row in rows:
                    if ITHOR.categories.index(object_type(row[0])) != lab:
                        continue
                    ys, xs = np.nonzero(ids == by_id[row[0]] + 1)
                    true = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
                    matches.append(np.array_equal(true, box.astype(int)))
                assert any(matches), (key, ITHOR.categories[lab], box)
                checked += 1
    if checked == 0:
        pytest.skip("no category object visible from the first grid point")


def test_a_resumed_bake_refuses_to_mix_detectors(baked) -> None:
    root, _, meta = baked
    other = dict(
        meta, stages={**meta["stages"], "detr": {**meta["stages"]["detr"], "detector": "detr"}}
    )
    with pytest.raises(RuntimeError, match="same detector"):
        DetectionStage(smoke_cfg(detector="oracle")).run_scene(root / "FloorPlan1", other)
