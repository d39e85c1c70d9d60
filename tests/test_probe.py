"""The linear probe of ResNet-18 features, the presence+grid self-pretraining, and the
transformers-backbone -> torchvision renaming (round trip with detr.resnet_to_hf_backbone)."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch

from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.data import GtBoxes
from cogrnav.perception.probe import (
    average_precision,
    fit_logistic,
    markdown_table,
    probe,
    random_state_dict,
    view_labels,
)
from cogrnav.perception.resnet import (
    ResNet18,
    grid_targets,
    hf_backbone_to_resnet,
    layer4_grid_size,
    pretrain_resnet,
    resnet_from_state_dict,
)
from cogrnav.perception.stages import RESNET_PROVENANCE, RESNET_WEIGHTS, ResNetStage, load_resnet
from cogrnav.perception.toy import make_toy_dataset

ROOT = Path(__file__).resolve().parents[1]
L2 = (1e-2, 1.0)  # a short grid keeps the L-BFGS fits of these tiny probes fast
SPLITS = {"train": ["FloorPlan1", "FloorPlan2"], "val": ["FloorPlan21"], "test": ["FloorPlan22"]}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Toy dataset (12 views a room, 64 px) with far objects and the smoke ResNet-18 weights."""
    root = tmp_path_factory.mktemp("probe") / "data"
    make_toy_dataset(root, SPLITS, views_per_scene=12, size=64, seed=3)
    # Every other gt row 3 m away: visible (<= 1.5 m) then differs from presence.
    for scene in (s for v in SPLITS.values() for s in v):
        path = root / scene / "gt_boxes.json"
        gt = json.loads(path.read_text())
        for rows in gt.values():
            for i, r in enumerate(rows):
                r[6] = 1.0 if i % 2 == 0 else 3.0
        path.write_text(json.dumps(gt))
    meta = json.loads((root / "dataset.json").read_text())
    scenes = [s for v in SPLITS.values() for s in v]
    meta["stages"]["resnet18"] = ResNetStage(PerceptionConfig.preset("smoke")).prepare(
        root, meta, scenes
    )
    (root / "dataset.json").write_text(json.dumps(meta))
    return root


# --- probe -------------------------------------------------------------------------------------


def test_view_labels_apply_pixels_and_distance_rule() -> None:
    cats = ["Bowl", "Chair", "Sink"]
    rows = [
        ["Bowl|1|0|1", 0, 0, 5, 5, 20, 1.0],  # visible
        ["Chair|1|0|1", 0, 0, 5, 5, 20, 2.0],  # present, too far
        ["Sink|1|0|1", 0, 0, 5, 5, 3, 0.5],  # too small
        ["Mug|1|0|1", 0, 0, 5, 5, 99, 0.5],  # not a category
    ]
    vis, pres = view_labels(rows, cats, min_pixels=10, max_distance=1.5)
    assert vis.tolist() == [1, 0, 0] and pres.tolist() == [1, 1, 0]


def test_average_precision_definition() -> None:
    y = np.array([1, 0, 0, 0, 1, 0, 0, 0, 0, 0])
    assert average_precision(np.zeros(10), y) == pytest.approx(0.2)  # constant = positive rate
    assert average_precision(y.astype(float), y) == 1.0
    # ranks 1 and 3 positive: (0.5 * 1) + (0.5 * 2/3)
    assert average_precision(np.array([4.0, 3, 2, 1]), np.array([1, 0, 1, 0])) == pytest.approx(
        0.5 + 1 / 3
    )
    assert math.isnan(average_precision(np.ones(3), np.zeros(3)))


def test_logistic_head_separates_informative_features_and_not_noise() -> None:
    """The probe's head + AP: informative features score near 1, label noise near chance."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 16)).astype(np.float32)
    y = np.stack([x[:, 0] > 0.5, x[:, 1] + x[:, 2] > 1.0], 1).astype(np.float32)
    w, b = fit_logistic(x[:400], y[:400], l2=1e-3)
    s = x[400:] @ w + b
    assert min(average_precision(s[:, k], y[400:, k]) for k in range(2)) > 0.95
    y_noise = rng.permutation(y)
    w, b = fit_logistic(x[:400], y_noise[:400], l2=1e-3)
    s = x[400:] @ w + b
    for k in range(2):
        rate = y_noise[400:, k].mean()
        assert abs(average_precision(s[:, k], y_noise[400:, k]) - rate) < 0.15


def test_probe_structure_and_determinism(toy: Path) -> None:
    trained = torch.load(toy / RESNET_WEIGHTS, map_location="cpu", weights_only=True)
    sds = {"random": random_state_dict(0), "dataset": trained}
    r = probe(toy, sds, train_views=16, test_views=8, seed=0, l2_grid=L2)
    assert r["train_views"] == 16 and r["test_views"] == 8
    assert r["test_scenes"] == ["FloorPlan22"] and set(r["train_scenes"]) <= set(SPLITS["train"])
    assert r["l2_selection"]["held_out_scenes"] and r["l2_selection"]["val_views"] > 0
    assert r["visibility_distance"] == 1.5
    # the far rows make visible a strict subset of presence
    pos = r["positives"]
    assert sum(pos["visible"]["test"].values()) < sum(pos["presence"]["test"].values())
    for ls in ("visible", "presence"):
        chance = r["chance"][ls]
        assert 0 < chance["macro_ap"] <= 1
        evaluated = [c for c, v in chance["per_category"].items() if v is not None]
        assert evaluated == [c for c, n in pos[ls]["test"].items() if n > 0]
        for name in sds:
            row = r["backbones"][name][ls]
            assert 0 <= row["macro_ap"] <= 1 and math.isfinite(row["macro_ap"])
            assert [c for c, v in row["per_category"].items() if v is not None] == evaluated
            assert all(0 <= v <= 1 for v in row["per_category"].values() if v is not None)
            assert row["l2"] in r["l2_selection"]["grid"]
        assert r["backbones"]["random"]["seconds"]["total"] >= 0
    table = markdown_table(r)
    assert "| chance (positive rate) |" in table and "| dataset |" in table
    json.dumps(r)  # JSON-ready
    # same seed, same views and numbers (the random row alone: it does not depend on the others)
    again = probe(toy, {"random": random_state_dict(0)}, 16, 8, seed=0, l2_grid=L2)
    assert again["backbones"]["random"]["visible"] == r["backbones"]["random"]["visible"]
    assert again["positives"] == r["positives"]


def _tool(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_probe_and_pretrain_tools(toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    pre = _tool("pretrain_resnet")
    with pytest.raises(SystemExit):  # never overwrites the dataset's weights
        pre.main(["--data", str(toy), "--out", str(toy / "weights" / "x.pt"), "--steps", "1"])
    out = tmp_path / "r18.pt"
    args = ["--data", str(toy), "--out", str(out), "--steps", "2", "--image-size", "32"]
    assert pre.main([*args, "--batch-size", "2", "--task", "presence+grid", "--threads", "1"]) == 0
    prov = json.loads(out.with_suffix(".json").read_text())
    assert prov["pretrain_task"] == "presence+grid" and prov["steps"] == 2
    resnet_from_state_dict(torch.load(out, weights_only=True))
    capsys.readouterr()
    res = tmp_path / "probe.json"
    argv = ["--data", str(toy), "--random", "--weights", f"mine={out}", "--train-views", "8"]
    argv += ["--test-views", "4", "--l2-grid", "0.1", "--out", str(res)]
    assert _tool("probe_resnet").main(argv) == 0
    table = capsys.readouterr().out
    assert "| random |" in table and "| mine |" in table
    assert set(json.loads(res.read_text())["backbones"]) == {"random", "mine"}


# --- presence+grid self-pretraining ------------------------------------------------------------


@pytest.mark.parametrize("size", [64, 96, 100])
def test_layer4_grid_size_matches_the_network(size: int) -> None:
    with torch.no_grad():
        c4 = ResNet18(num_classes=2).eval().features(torch.zeros(1, 3, size, size))[1]
    assert c4.shape[-1] == c4.shape[-2] == layer4_grid_size(size)
    assert layer4_grid_size(224) == 7


def test_grid_targets_cells_and_flip() -> None:
    gt = GtBoxes(
        labels=np.array([0, 1]),
        boxes=np.array([[0, 0, 32, 32], [40, 10, 64, 11]], dtype=np.float32),  # x1/y1 exclusive
        pixels=np.array([1024, 24]),
        object_ids=["a", "b"],
    )
    g = grid_targets(gt, 3, 64, 64, grid=4)  # 16-px cells
    assert g[0].astype(int).tolist() == [[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]
    assert g[1].astype(int).tolist() == [[0, 0, 1, 1], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]
    assert not g[2].any()
    flipped = gt.boxes.copy()
    flipped[:, [0, 2]] = 64 - gt.boxes[:, [2, 0]]
    gf = grid_targets(GtBoxes(gt.labels, flipped, gt.pixels, gt.object_ids), 3, 64, 64, 4)
    assert (gf == g[..., ::-1]).all()  # what the training loop's flip relies on


def test_presence_grid_pretraining_learns_and_saves_torchvision_layout(toy: Path) -> None:
    meta = json.loads((toy / "dataset.json").read_text())
    dirs = [toy / s for s in SPLITS["train"]]
    cats = list(meta["categories"])
    args = (dirs, cats, meta["visibility_min_pixels"], 12, 8, 1e-3, 64, 0, torch.device("cpu"))
    model, prov = pretrain_resnet(*args, task="presence+grid")
    curve = prov["loss_curve"]
    assert all(math.isfinite(v) for v in curve) and len(curve) == 12
    assert np.mean(curve[-3:]) < np.mean(curve[:3])
    assert prov["pretrain_task"] == "presence+grid" and "grid" in prov["task"]
    assert prov["grid_size"] == 2 and math.isfinite(prov["loss_grid_last10"])
    sd = model.state_dict()
    assert set(sd) == set(ResNet18(num_classes=len(cats)).state_dict())  # no grid head
    resnet_from_state_dict(sd)
    with pytest.raises(ValueError, match="pretrain_task"):
        pretrain_resnet(*args, task="boxes")


def test_stage_records_task_and_retrains_on_change(tmp_path: Path) -> None:
    root = tmp_path / "data"
    make_toy_dataset(root, SPLITS, views_per_scene=4, size=64, seed=1)
    meta = json.loads((root / "dataset.json").read_text())
    scenes = [s for v in SPLITS.values() for s in v]
    cfg = PerceptionConfig.preset("smoke")
    prov = ResNetStage(cfg).prepare(root, meta, scenes)
    assert prov["pretrain_task"] == "presence" and "pretrain_task" not in prov["request"]
    cfg.pretrain_task = "presence+grid"
    prov2 = ResNetStage(cfg).prepare(root, meta, scenes)
    assert prov2["request"]["pretrain_task"] == "presence+grid"
    assert prov2["pretrain_task"] == "presence+grid"
    assert prov2["weights_sha256"] != prov["weights_sha256"]  # retrained, not reused
    saved = json.loads((root / RESNET_PROVENANCE).read_text())
    assert saved["pretrain_task"] == "presence+grid"
    model, _ = load_resnet(root, torch.device("cpu"))  # strict torchvision layout
    assert model.fc.out_features == len(meta["categories"])


# --- transformers backbone names ---------------------------------------------------------------


def test_hf_backbone_round_trip() -> None:
    from cogrnav.perception.detr import resnet_to_hf_backbone

    torch.manual_seed(0)
    sd = ResNet18(num_classes=5).state_dict()
    back = hf_backbone_to_resnet(resnet_to_hf_backbone(sd))
    want = {k: v for k, v in sd.items() if not k.startswith("fc.") and "num_batches" not in k}
    assert set(back) == set(want)
    assert all(torch.equal(back[k], want[k]) for k in want)
    # also without the "model." prefix, and num_batches_tracked ignored
    bare = {k.removeprefix("model."): v for k, v in resnet_to_hf_backbone(sd).items()}
    bare["embedder.embedder.normalization.num_batches_tracked"] = torch.tensor(3)
    assert set(hf_backbone_to_resnet(bare)) == set(want)
    with pytest.raises(KeyError):
        hf_backbone_to_resnet({"model.pooler.weight": torch.zeros(1)})


def test_hf_backbone_of_transformers_computes_the_same_features() -> None:
    """A transformers ResNet-18 backbone renamed into ResNet18 gives its layer4 map exactly."""
    transformers = pytest.importorskip("transformers")
    cfg = transformers.ResNetConfig(
        layer_type="basic",
        depths=[2, 2, 2, 2],
        hidden_sizes=[64, 128, 256, 512],
        embedding_size=64,
        out_features=["stage4"],
    )
    torch.manual_seed(0)
    hf = transformers.ResNetBackbone(cfg).eval()
    for m in hf.modules():  # non-trivial BN statistics
        if isinstance(m, torch.nn.BatchNorm2d):
            assert m.running_mean is not None and m.running_var is not None
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    sd = {f"model.{k}": v for k, v in hf.state_dict().items()}
    ours = ResNet18(num_classes=1)
    missing = ours.load_state_dict(hf_backbone_to_resnet(sd), strict=False)
    assert sorted(missing.missing_keys) == ["fc.bias", "fc.weight"] and not missing.unexpected_keys
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        ref = hf(x).feature_maps[-1]
        got = ours.eval().features(x)[1]
    assert torch.allclose(ref, got, atol=1e-5)
