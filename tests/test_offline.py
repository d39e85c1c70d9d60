"""Offline reader, image codec and validator on the hand-made tiny dataset (tests/datasets.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from tests.datasets import (
    IMAGE_SIZE,
    build_graph,
    corridor_scene,
    default_scenes,
    shortest_distances,
    visibility,
    write_dataset,
)

from cogrnav.categories import ITHOR
from cogrnav.offline import DatasetError, OfflineDataset
from cogrnav.offline.images import decode, encode
from cogrnav.offline.validate import main as validate_main
from cogrnav.offline.validate import validate


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("tiny"))


@pytest.fixture
def small(tmp_path: Path) -> Path:
    """A fresh two-scene dataset a test may break."""
    return write_dataset(tmp_path / "ds", scenes=default_scenes()[:2])


# -- images -----------------------------------------------------------------------------------
def test_png_roundtrip_is_exact_and_jpeg_is_close() -> None:
    rng = np.random.default_rng(0)
    img = (rng.random((30, 40, 3)) * 255).astype(np.uint8)
    png = encode(img, "png")
    assert png.dtype == np.uint8 and png.ndim == 1
    np.testing.assert_array_equal(decode(png), img)
    smooth = np.zeros((32, 48, 3), np.uint8)
    smooth[..., 0] = np.arange(48, dtype=np.uint8)[None] * 5
    out = decode(encode(smooth, "jpeg", quality=95).tobytes())
    assert out.shape == (32, 48, 3)
    assert np.abs(out.astype(int) - smooth.astype(int)).mean() < 4
    with pytest.raises(ValueError):
        encode(img[..., 0])


# -- reader -----------------------------------------------------------------------------------
def test_meta_family_splits_room_types(root: Path) -> None:
    ds = OfflineDataset(root)
    assert ds.family is ITHOR
    assert ds.split("train") == ["FloorPlan1", "FloorPlan201"]
    assert ds.split("test") == ["FloorPlan26", "FloorPlan226"]
    assert ds.room_type("FloorPlan201") == "LivingRoom"
    with pytest.raises(DatasetError, match="no split 'nope'"):
        ds.split("nope")


def test_transitions_match_graph_edges(root: Path) -> None:
    ds = OfflineDataset(root)
    sc = ds.scene("FloorPlan1")
    g = build_graph(default_scenes()[0].grid)
    assert sc.keys == sorted(g.nodes)
    assert sc.transitions.shape == (len(sc.keys), 5) and sc.transitions.dtype == np.int32
    expected = np.tile(np.arange(len(sc.keys))[:, None], (1, 5))
    for u, v, a in g.edges(data="action"):
        expected[sc.index[u], a] = sc.index[v]
    np.testing.assert_array_equal(sc.transitions, expected)
    # The blocked cell (0.50, 0.25): moving into it fails; the diagonal past it is corner-cut.
    assert sc.transitions[sc.index["0.25|0.25|90|0"], 0] == sc.index["0.25|0.25|90|0"]
    assert sc.transitions[sc.index["0.25|0.00|45|0"], 0] == sc.index["0.25|0.00|45|0"]
    assert sc.transitions[sc.index["0.00|0.00|45|0"], 0] == sc.index["0.25|0.25|45|0"]


def test_bfs_on_hand_checked_corridor(tmp_path: Path) -> None:
    ds = OfflineDataset(
        write_dataset(tmp_path, scenes=[corridor_scene()], features=False, images=False)
    )
    sc = ds.scene("FloorPlan2")
    d = sc.distance(ITHOR.target_index("Fridge"))
    assert d.dtype == np.int32 and d.shape == (len(sc.keys),)
    assert d[sc.index["0.50|0.00|90|0"]] == 0
    assert d[sc.index["0.00|0.00|0|0"]] == 4  # RotateRight x2, MoveAhead x2
    assert d[sc.index["0.00|0.00|0|30"]] == 5  # ... + LookUp
    assert d[sc.index["0.50|0.00|270|0"]] == 4  # four rotations
    assert d[sc.index["0.25|0.00|90|0"]] == 1
    assert (sc.distance(ITHOR.target_index("Sink")) == -1).all()  # absent target: unreachable


def test_bfs_equals_networkx_on_every_target(root: Path) -> None:
    ds = OfflineDataset(root)
    for spec in default_scenes():
        sc = ds.scene(spec.name)
        g = build_graph(spec.grid)
        vis = visibility(spec, sorted(g.nodes))
        for t, name in enumerate(ITHOR.targets):
            srcs = [k for oid, ks in vis.items() if oid.split("|")[0] == name for k in ks]
            ref = shortest_distances(g, srcs)
            want = np.array([ref.get(k, -1) for k in sc.keys])
            np.testing.assert_array_equal(sc.distance(t), want, err_msg=f"{spec.name} {name}")
            np.testing.assert_array_equal(sc.visible_targets[:, t], want == 0)


def test_features_detections_images(root: Path) -> None:
    ds = OfflineDataset(root)
    sc = ds.scene("FloorPlan1")
    res = sc.resnet()
    assert res.shape == (len(sc.keys), 512, 7, 7) and res.dtype == np.float16
    key = sc.keys[7]
    with h5py.File(root / "FloorPlan1" / "resnet18_featuremap.hdf5") as f:
        np.testing.assert_array_equal(res[7], f[key][()][0])
    det = sc.detections()
    C = len(ITHOR.categories)
    assert det.features.shape == (len(sc.keys), C, 256) and det.features.dtype == np.float16
    assert det.boxes.shape == (len(sc.keys), C, 4) and det.scores.dtype == np.float32
    fridge = ITHOR.category_index("Fridge")
    v = int(np.flatnonzero(sc.visible_targets[:, ITHOR.target_index("Fridge")])[0])
    assert det.mask[v, fridge] and det.scores[v, fridge] == pytest.approx(0.9)  # best of duplicates
    np.testing.assert_allclose(det.boxes[v, fridge], [0.1, 0.1, 0.5, 0.5], rtol=1e-6)  # / (W, H)
    with h5py.File(root / "FloorPlan1" / "detr_features_22cls.hdf5") as f:
        g = f[sc.keys[v]]
        row = int(np.flatnonzero((g["labels"][()] == fridge) & (g["scores"][()] > 0.5))[0])
        np.testing.assert_array_equal(det.features[v, fridge], g["features"][()][row])
    strong = sc.detections(min_score=0.5)
    assert strong.mask.sum() < det.mask.sum()  # the weak false positives are gone
    assert not (det.mask & ~(det.scores > 0)).any()
    img = sc.image(key)
    assert img.shape == (IMAGE_SIZE[1], IMAGE_SIZE[0], 3) and img.dtype == np.uint8
    assert sc.gt_boxes is not None and key in sc.gt_boxes
    assert sc.scene_model() is not None and sc.scene_model().room_type == "Kitchen"  # type: ignore[union-attr]


def test_lru_cache_evicts(root: Path) -> None:
    ds = OfflineDataset(root, cache_size=2)
    a = ds.scene("FloorPlan1")
    assert ds.scene("FloorPlan1") is a
    ds.scene("FloorPlan201")
    ds.scene("FloorPlan21")
    assert ds.scene("FloorPlan1") is not a


def test_opens_lineage_real_data_layout(tmp_path: Path, root: Path) -> None:
    lin = write_dataset(tmp_path / "lin", lineage=True, images=False)
    assert not (lin / "dataset.json").exists()
    ds = OfflineDataset(lin)
    assert ds.family.name == "ithor"
    assert ds.split("test") == ["FloorPlan226", "FloorPlan26"] and ds.split("val") == [
        "FloorPlan21"
    ]
    assert ds.room_type("FloorPlan226") == "LivingRoom"
    ours = OfflineDataset(root).scene("FloorPlan1")
    sc = ds.scene("FloorPlan1")
    np.testing.assert_array_equal(sc.transitions, ours.transitions)  # actions inferred from keys
    np.testing.assert_array_equal(sc.distances(), ours.distances())
    assert validate(lin, require=("world", "resnet18", "detr")).ok
    (lin / "FloorPlan21" / "grid.json").unlink()
    (err,) = validate(lin, raise_on_error=False).errors
    assert (err.scene, err.file) == ("FloorPlan21", "grid.json") and "lineage" in err.message


# -- validator --------------------------------------------------------------------------------
def test_valid_dataset_passes(root: Path) -> None:
    rep = validate(root, require=("world", "resnet18", "detr", "images"), images="all")
    assert rep.ok, [str(e) for e in rep.errors]
    assert [s.name for s in rep.scenes] == OfflineDataset(root).scenes
    assert all(s.views == 176 for s in rep.scenes)


def _errors(root: Path, **kw: object) -> list[DatasetError]:
    rep = validate(root, raise_on_error=False, **kw)  # type: ignore[arg-type]
    assert not rep.ok
    return rep.errors


def test_missing_file_names_scene_file_and_fix(small: Path) -> None:
    (small / "FloorPlan201" / "visible_object_map_1.5.json").unlink()
    errs = _errors(small)
    e = next(e for e in errs if e.file == "visible_object_map_1.5.json")
    assert e.scene == "FloorPlan201"
    assert "cogrnav bake --out" in e.message and "--scenes FloorPlan201" in e.message
    assert str(small / "FloorPlan201" / ".stages") in e.message  # the bake resumes per marker
    with pytest.raises(DatasetError) as exc:
        validate(small)
    assert exc.value.scene == "FloorPlan201"


def test_malformed_json(small: Path) -> None:
    p = small / "FloorPlan1" / "graph.json"
    p.write_text(p.read_text()[:-50])
    e = next(e for e in _errors(small) if e.file == "graph.json")
    assert e.scene == "FloorPlan1" and e.key.startswith("line ") and "malformed JSON" in e.message
    assert "FloorPlan1/graph.json [line" in str(e)


def test_missing_hdf5_key_and_wrong_shape(small: Path) -> None:
    sc = OfflineDataset(small).scene("FloorPlan1")
    gone, bad = sc.keys[3], sc.keys[5]
    with h5py.File(small / "FloorPlan1" / "resnet18_featuremap.hdf5", "a") as f:
        del f[gone]
    with h5py.File(small / "FloorPlan201" / "resnet18_featuremap.hdf5", "a") as f:
        del f[bad]
        f.create_dataset(bad, data=np.zeros((1, 512, 7, 6), np.float16))
    with h5py.File(small / "FloorPlan201" / "detr_features_22cls.hdf5", "a") as f:
        del f[bad]["bboxes"]
        f[bad].create_dataset("bboxes", data=np.zeros((f[bad]["scores"].shape[0], 5), np.float32))
    errs = _errors(small, require=("world", "resnet18", "detr"))
    e1 = next(e for e in errs if e.scene == "FloorPlan1" and e.file == "resnet18_featuremap.hdf5")
    assert e1.key == gone and "no entry" in e1.message and "resnet18.done" in e1.message
    e2 = next(e for e in errs if e.scene == "FloorPlan201" and e.file == "resnet18_featuremap.hdf5")
    assert e2.key == bad and "(1, 512, 7, 6)" in e2.message
    e3 = next(e for e in errs if e.file == "detr_features_22cls.hdf5")
    assert e3.key == f"{bad}/bboxes" and "expected shape" in e3.message and ", 5)" in e3.message
    with pytest.raises(DatasetError, match="no feature map"):
        OfflineDataset(small).scene("FloorPlan1").resnet()


def test_bad_edges_nodes_visibility_and_optimal(small: Path) -> None:
    p = small / "FloorPlan1" / "graph.json"
    data = json.loads(p.read_text())
    data["links"][0]["action"] = (data["links"][0]["action"] + 1) % 5  # breaks the action rules
    data["nodes"] = data["nodes"][:-1]  # one viewpoint of grid x headings x horizons missing
    data["links"] = [e for e in data["links"] if e["target"] in {n["id"] for n in data["nodes"]}]
    p.write_text(json.dumps(data))
    v = small / "FloorPlan201" / "visible_object_map_1.5.json"
    vis = json.loads(v.read_text())
    vis[next(iter(vis))].append("9.00|9.00|0|0")
    v.write_text(json.dumps(vis))
    o = small / "FloorPlan201" / "optimal_action.json"
    opt = json.loads(o.read_text())
    k = next(k for k, d in opt.items() if d and 5 not in d.values())
    t = next(iter(opt[k]))
    opt[k][t] = 5  # Done where the target is not visible: not optimal
    o.write_text(json.dumps(opt))
    errs = _errors(small)
    msgs = {(e.scene, e.file): e for e in errs}
    assert any("break the action rules" in e.message for e in errs if e.file == "graph.json")
    assert any("are not graph nodes" in e.message for e in errs if e.file == "graph.json")
    assert msgs[("FloorPlan201", "visible_object_map_1.5.json")].message.count("9.00|9.00|0|0") == 1
    eo = msgs[("FloorPlan201", "optimal_action.json")]
    assert eo.key == k and "not optimal" in eo.message


def test_missing_scene_folder_and_image_corruption(small: Path) -> None:
    shutil.rmtree(small / "FloorPlan201")
    sc = OfflineDataset(small).scene("FloorPlan1")
    with h5py.File(small / "FloorPlan1" / "images.hdf5", "a") as f:
        del f[sc.keys[0]]
        f.create_dataset(sc.keys[0], data=np.frombuffer(b"not an image", np.uint8))
    errs = _errors(small, images="all")
    assert any(e.scene == "FloorPlan201" and "folder missing" in e.message for e in errs)
    e = next(e for e in errs if e.file == "images.hdf5")
    assert e.key == sc.keys[0] and "decode" in e.message


def test_dataset_json_fields(small: Path) -> None:
    p = small / "dataset.json"
    meta = json.loads(p.read_text())
    del meta["image_size"]
    meta["family"] = "habitat"
    p.write_text(json.dumps(meta))
    errs = [e for e in _errors(small) if e.file == "dataset.json"]
    assert {e.key for e in errs} >= {"image_size", "family"}


def test_validate_cli_exit_codes(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert validate_main([str(small)]) == 0
    (small / "FloorPlan1" / "grid.json").write_text("[{")
    assert validate_main([str(small), "--scenes", "FloorPlan1"]) == 1
    out = capsys.readouterr().out
    assert "FloorPlan1/grid.json" in out and "cogrnav bake --out" in out
