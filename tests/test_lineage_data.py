"""The lineage's real AI2-Thor offline data (issue 15): both release layouts open, graph-only
scenes evaluate, training names the missing file, and ``bake --source lineage`` derives the rest
without touching the originals. The releases are mimicked on tiny scenes written here."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from tests.datasets import (
    TinyObject,
    TinyScene,
    build_graph,
    optimal_actions,
    rect_grid,
    visibility,
    write_dataset,
)

from cogrnav.categories import ITHOR
from cogrnav.cli import main as cli_main
from cogrnav.envs import EnvConfig, ObjectNavEnv
from cogrnav.offline import DatasetError, OfflineDataset
from cogrnav.offline import reader as R
from cogrnav.offline.validate import validate

torch.set_num_threads(1)


def _scenes() -> list[TinyScene]:
    """Three small kitchens (train / val / test by their AI2-Thor numbers)."""
    grid = rect_grid(3, 2)
    objs = [
        TinyObject("Fridge", 1.4, 0.2),
        TinyObject("Sink", -0.9, 0.3),
        TinyObject("Toaster", 0.3, 1.2, low=True),
    ]
    return [
        TinyScene("FloorPlan1", "Kitchen", "train", grid, objs),
        TinyScene("FloorPlan21", "Kitchen", "val", grid, objs[1:]),
        TinyScene("FloorPlan26", "Kitchen", "test", grid, objs[::-1]),
    ]


def savn_layout(root: Path) -> Path:
    """SAVN's ``thor_offline_data``: ``visible_object_map.json``, no optimal actions, raw
    (H, W, 3) frames in images.hdf5, no features."""
    write_dataset(root, _scenes(), lineage=True, features=False, images=True)
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        (d / R.VISIBLE).rename(d / R.VISIBLE_LEGACY)
        (d / R.OPTIMAL).unlink()
        with h5py.File(d / R.IMAGES, "r") as f:
            frames = {k: R._images.decode(f[k][()]) for k in f}
        with h5py.File(d / R.IMAGES, "w") as f:
            for k, img in frames.items():
                f.create_dataset(k, data=img)
    return root


def pack_detections(scene_dir: Path) -> None:
    """Rewrite our per-key groups as VTNet's packed (K, 264) rows (label = 1 + category)."""
    with h5py.File(scene_dir / R.DETR, "r") as f:
        groups = {k: {n: f[k][n][()] for n in f[k]} for k in f}
    with h5py.File(scene_dir / R.DETR, "w") as f:
        for k, g in groups.items():
            K = len(g["labels"])
            rows = np.zeros((K + 1, 264), np.float32)  # + one padding row (label 23)
            rows[:K, :256] = g["features"]
            rows[:K, 256] = g["scores"]
            rows[:K, 257] = g["labels"] + 1
            rows[:K, 260:264] = g["bboxes"]
            rows[K, 257] = len(ITHOR.categories) + 1
            f.create_dataset(k, data=rows)


def vtnet_layout(root: Path) -> Path:
    """ECCV-VN/VTNet/HOZ/DOA ``Scene_Data``: 1.5 m map, optimal actions, (512, 7, 7) ResNet maps,
    packed DETR rows, no images."""
    write_dataset(root, _scenes(), lineage=True, features=True, images=False)
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        pack_detections(d)
        with h5py.File(d / R.RESNET, "a") as f:
            for k in list(f):
                a = f[k][()]
                del f[k]
                f.create_dataset(k, data=a.reshape(512, 7, 7))
    return root


def digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    } | {str(p.relative_to(root)) + "/": "" for p in root.rglob("*") if p.is_dir()}


# -- reader ----------------------------------------------------------------------------------
def test_opens_savn_layout_graph_only(tmp_path: Path) -> None:
    savn = savn_layout(tmp_path / "savn")
    ours = OfflineDataset(write_dataset(tmp_path / "ours", _scenes(), features=False))
    ds = OfflineDataset(savn)
    assert ds.lineage and ds.split("val") == ["FloorPlan21"]
    for name in ("FloorPlan1", "FloorPlan26"):
        sc, ref = ds.scene(name), ours.scene(name)
        assert sc.visibility_file == R.VISIBLE_LEGACY
        np.testing.assert_array_equal(sc.transitions, ref.transitions)
        np.testing.assert_array_equal(sc.distances(), ref.distances())
        assert sc.image(sc.keys[0]).shape == ref.image(ref.keys[0]).shape  # raw frames
    rep = validate(savn, require=("world", "images"), images="all", raise_on_error=False)
    assert rep.ok, [str(e) for e in rep.errors]
    with pytest.raises(DatasetError) as e:
        ds.scene("FloorPlan1").resnet()
    assert e.value.file == R.RESNET and "--source lineage" in str(e.value)
    (savn / "FloorPlan21" / R.VISIBLE_LEGACY).unlink()
    (err,) = validate(savn, raise_on_error=False).errors
    assert err.scene == "FloorPlan21" and "visible_object_map" in err.file


def test_visibility_from_savn_raw_metadata(tmp_path: Path) -> None:
    root = savn_layout(tmp_path / "savn")
    d = root / "FloorPlan1"
    vis = json.loads((d / R.VISIBLE_LEGACY).read_text())
    keys = sorted(build_graph(_scenes()[0].grid).nodes)
    meta = {
        k: {"objects": [{"objectId": o, "visible": k in ks} for o, ks in vis.items()]} for k in keys
    }
    want = OfflineDataset(root).scene("FloorPlan1").visible_targets.copy()
    (d / R.VISIBLE_LEGACY).unlink()
    (d / R.METADATA).write_text(json.dumps(meta))
    sc = OfflineDataset(root).scene("FloorPlan1")
    assert sc.visibility_file == R.METADATA
    np.testing.assert_array_equal(sc.visible_targets, want)


def test_reads_vtnet_packed_detections(tmp_path: Path) -> None:
    groups = OfflineDataset(write_dataset(tmp_path / "g", _scenes(), lineage=True, images=False))
    packed = OfflineDataset(vtnet_layout(tmp_path / "p"))
    for name in groups.scenes:
        for min_score in (0.0, 0.5):
            a, b = (
                groups.scene(name).detections(min_score),
                packed.scene(name).detections(min_score),
            )
            for field in ("features", "boxes", "scores", "mask"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
        np.testing.assert_array_equal(groups.scene(name).resnet(), packed.scene(name).resnet())
    rep = validate(packed.root, require=("world", "resnet18", "detr"), raise_on_error=False)
    assert rep.ok, [str(e) for e in rep.errors]


# -- graph-only scenes: episodes and oracle/random eval; training names the missing file -----
@pytest.mark.parametrize("agent", ["oracle", "random"])
def test_eval_on_graph_only_scenes(tmp_path: Path, agent: str) -> None:
    root = savn_layout(tmp_path / "savn")
    out = tmp_path / f"{agent}.jsonl"
    args = ["eval", "--agent", agent, "--data", str(root), "--split", "test"]
    assert (
        cli_main([*args, "--episodes-out", str(out), "--max-episodes", "20", "--no-progress"]) == 0
    )
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(recs) == 20 and {r["scene"] for r in recs} == {"FloorPlan26"}
    if agent == "oracle":
        assert all(r["success"] for r in recs)
    assert not any(p.name.startswith(".") or p.suffix == ".tmp" for p in root.rglob("*"))


def test_training_names_missing_feature_file(tmp_path: Path) -> None:
    root = savn_layout(tmp_path / "savn")
    env = ObjectNavEnv(root, EnvConfig(split="train"))
    with pytest.raises(DatasetError) as e:
        env.reset(seed=0)
    assert e.value.file in (R.RESNET, R.DETR) and e.value.scene == "FloorPlan1"
    assert "cogrnav bake --source lineage" in str(e.value) and str(root) in str(e.value)


def test_train_cli_on_graph_only_scenes_says_how(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = savn_layout(tmp_path / "savn")
    args = ["train", "--data", str(root), "--variant", "baseline", "--out", str(tmp_path / "run")]
    assert cli_main([*args, "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert f"FloorPlan1/{R.RESNET}: file missing" in err
    assert f"cogrnav bake --source lineage --from {root}" in err and "--resnet-weights" in err


# -- bake --source lineage -------------------------------------------------------------------
@pytest.fixture
def weights(tmp_path: Path) -> Path:
    from cogrnav.perception.resnet import ResNet18

    torch.manual_seed(0)
    p = tmp_path / "resnet18_imagenet.pt"
    torch.save(ResNet18().state_dict(), p)
    return p


def test_bake_lineage_derives_missing_files_and_keeps_originals(
    tmp_path: Path, weights: Path
) -> None:
    src = savn_layout(tmp_path / "release")
    vt = vtnet_layout(tmp_path / "vt")  # FloorPlan26 comes from the VTNet release instead
    d26 = src / "FloorPlan26"
    for f in d26.iterdir():
        f.unlink()
    for f in (vt / "FloorPlan26").iterdir():
        (d26 / f.name).write_bytes(f.read_bytes())
    # Keep FloorPlan26's images out of the way of the ResNet stage: a tiny scene of 48 views.
    before = digest(src)
    out = tmp_path / "derived"
    args = ["bake", "--source", "lineage", "--from", str(src), "--out", str(out)]
    extra = ["--resnet-weights", str(weights), "--perception-device", "cpu", "--no-progress"]
    assert cli_main([*args, *extra]) == 0
    assert digest(src) == before  # the originals are untouched
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["format"] == R.FORMAT and meta["generator"] == "lineage"
    assert meta["source"] == str(src.resolve()) and meta["splits"]["test"] == ["FloorPlan26"]
    ds = OfflineDataset(out)
    assert not ds.lineage
    for spec in _scenes():
        sc, orig = ds.scene(spec.name), OfflineDataset(src).scene(spec.name)
        np.testing.assert_array_equal(sc.transitions, orig.transitions)  # actions now stored
        assert all(
            "action" in e for e in json.loads((out / spec.name / R.GRAPH).read_text())["links"]
        )
        np.testing.assert_array_equal(sc.distances(), orig.distances())
        assert sc.resnet().shape == (len(sc.keys), 512, 7, 7)
    # optimal_action.json derived where the release had none, equal to an independent BFS.
    g = build_graph(_scenes()[0].grid)
    want = optimal_actions(g, visibility(_scenes()[0], sorted(g.nodes)))
    got = json.loads((out / "FloorPlan1" / R.OPTIMAL).read_text())
    assert got == want
    # Features computed from images.hdf5 with the given weights; VTNet's copied and converted.
    with h5py.File(out / "FloorPlan1" / R.RESNET) as f:
        assert f.attrs["weights_sha256"]
    np.testing.assert_array_equal(
        ds.scene("FloorPlan26").resnet(), OfflineDataset(vt).scene("FloorPlan26").resnet()
    )
    a, b = (
        ds.scene("FloorPlan26").detections(),
        OfflineDataset(vt).scene("FloorPlan26").detections(),
    )
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.mask, b.mask)
    assert (out / "episodes" / "test.jsonl").exists() and (out / "episodes" / "val.jsonl").exists()
    rep = validate(out, require=("world", "resnet18"), raise_on_error=False)
    assert rep.ok, [str(e) for e in rep.errors]
    with pytest.raises(DatasetError) as e:  # no detections in SAVN's release: training says so
        ds.scene("FloorPlan1").detections()
    assert e.value.file == R.DETR and "--source lineage" in str(e.value)
    # Resumable: a second run changes nothing.
    snap = digest(out)
    assert cli_main([*args, *extra]) == 0
    assert digest(out) == snap


def test_trained_detector_exports_into_a_derived_dataset(tmp_path: Path, weights: Path) -> None:
    """SAVN's release has images but no detections: a saved cogrnav DETR (here a random tiny one)
    writes them into the derived dataset with `cogrnav detector export --weights`."""
    import dataclasses

    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.detr import build_detr, save_detr

    src = savn_layout(tmp_path / "release")
    before = digest(src)
    out = tmp_path / "derived"
    bake = ["bake", "--source", "lineage", "--from", str(src), "--out", str(out), "--no-progress"]
    assert cli_main([*bake, "--resnet-weights", str(weights), "--perception-device", "cpu"]) == 0
    cfg = PerceptionConfig.preset("smoke").detr
    cfg = dataclasses.replace(
        cfg, image_size=64, num_queries=10, encoder_layers=1, decoder_layers=1, ffn_dim=128,
        score_threshold=0.0,
    )  # fmt: skip
    torch.manual_seed(0)
    det = tmp_path / "detr"
    save_detr(build_detr(cfg, list(ITHOR.categories)), det, {"config": dataclasses.asdict(cfg)})
    export = ["detector", "export", "--data", str(out), "--weights", str(det), "--device", "cpu"]
    assert cli_main([*export, "--threads", "1", "--no-progress"]) == 0
    ds = OfflineDataset(out)
    for name in ds.scenes:
        slots = ds.scene(name).detections()
        assert slots.mask.any(axis=1).all()  # every view has its per-class best queries
    assert validate(out, require=("world", "resnet18", "detr"), raise_on_error=False).ok
    assert digest(src) == before


def test_bake_lineage_refuses_overlap_and_mismatch(tmp_path: Path) -> None:
    src = savn_layout(tmp_path / "release")
    before = digest(src)
    inside = ["bake", "--source", "lineage", "--from", str(src), "--out", str(src / "out")]
    assert cli_main(inside) == 2
    assert cli_main(["bake", "--from", str(src), "--out", str(tmp_path / "x")]) == 2
    ours = write_dataset(tmp_path / "ours", _scenes()[:1])
    assert (
        cli_main(["bake", "--source", "lineage", "--from", str(ours), "--out", str(tmp_path / "y")])
        == 2
    )
    assert digest(src) == before
