"""More training rooms for the detector (``DetrTrainConfig.rooms_per_type``): random views of the
lineage's other training rooms, rendered by the real embedded world (``cogrnav.perception.rooms``)."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from cogrnav.errors import DataError
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.rooms import ROOMS_DIR, detector_room_names, ensure_detector_rooms

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _meta(root: Path) -> dict:
    return json.loads((root / "dataset.json").read_text())


def test_the_rooms_are_the_dataset_rooms_then_the_training_split_of_each_type(
    smoke_root: Path,
) -> None:
    meta = _meta(smoke_root)  # smoke trains on FloorPlan1 (kitchen) and FloorPlan401 (bathroom)
    assert detector_room_names(meta, 1) == ["FloorPlan1", "FloorPlan401", "FloorPlan201",
                                            "FloorPlan301"]  # fmt: skip
    names = detector_room_names(meta, 20)
    assert len(names) == 80 and names[:2] == ["FloorPlan1", "FloorPlan401"]
    assert {"FloorPlan20", "FloorPlan220", "FloorPlan320", "FloorPlan420"} <= set(names)
    assert not {"FloorPlan21", "FloorPlan421", "FloorPlan426"} & set(names)  # val, test
    with pytest.raises(ValueError, match="must be >= 1"):
        detector_room_names(meta, 0)


def test_a_held_out_room_is_refused(smoke_root: Path) -> None:
    meta = copy.deepcopy(_meta(smoke_root))
    meta["splits"]["val"].append("FloorPlan201")  # a hand-edited dataset.json
    with pytest.raises(DataError, match=r"FloorPlan201.*val/test scenes"):
        detector_room_names(meta, 1)


def test_only_the_embedded_world_renders_rooms(smoke_root: Path, tmp_path: Path) -> None:
    meta = {**_meta(smoke_root), "generator": "ai2thor"}
    with pytest.raises(DataError, match="--rooms-per-type 0"):
        ensure_detector_rooms(tmp_path, meta, 1, 2, 0, workers=1)


def test_rendered_rooms_hold_exactly_the_world_stages_views_and_are_reused(
    smoke_root: Path, tmp_path: Path
) -> None:
    meta = _meta(smoke_root)
    # Written under tmp_path, so the session's smoke dataset stays untouched.
    dirs, prov = ensure_detector_rooms(tmp_path, meta, 1, 3, seed=0, workers=1)
    assert [d.name for d in dirs] == prov["rooms"] == detector_room_names(meta, 1)
    assert all(d.parent == tmp_path / ROOMS_DIR for d in dirs)
    assert prov["views"] == 12 and prov["rendered_now"] == 4
    for name in ("FloorPlan1", "FloorPlan401"):  # rooms the world stage baked too
        mine = json.loads((tmp_path / ROOMS_DIR / name / "gt_boxes.json").read_text())
        baked = json.loads((smoke_root / name / "gt_boxes.json").read_text())
        assert len(mine) == 3 and all(mine[k] == baked[k] for k in mine)
        with (
            h5py.File(tmp_path / ROOMS_DIR / name / "images.hdf5") as a,
            h5py.File(smoke_root / name / "images.hdf5") as b,
        ):
            assert sorted(a) == sorted(mine)
            for k in a:
                np.testing.assert_array_equal(a[k][()], b[k][()])  # the same JPEG bytes
    _, again = ensure_detector_rooms(tmp_path, meta, 1, 3, seed=0, workers=1)
    assert again["rendered_now"] == 0 and again["views"] == 12
    _, more = ensure_detector_rooms(tmp_path, meta, 1, 4, seed=0, workers=1)
    assert more["rendered_now"] == 4 and more["views"] == 16


def test_detector_train_rooms_flag_trains_on_the_rooms_and_records_them(
    smoke_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cogrnav.cli import main as cogrnav_main
    from cogrnav.perception.detr import _request

    root = tmp_path / "data"
    shutil.copytree(smoke_root, root)
    args = ["detector", "train", "--data", str(root), "--preset", "smoke", "--steps", "2",
            "--rooms-per-type", "1", "--room-views", "2", "--threads", "1", "--quiet"]  # fmt: skip
    assert cogrnav_main(args) == 0
    prov = json.loads((root / "weights" / "detr" / "provenance.json").read_text())
    rooms = prov["detector_rooms"]
    assert prov["scenes"] == rooms["rooms"] == detector_room_names(_meta(root), 1)
    assert prov["views"] == rooms["views"] == 8
    assert prov["seconds_with_rooms"] >= prov["seconds"]
    assert prov["request"]["config"]["rooms_per_type"] == 1
    assert prov["request"]["config"]["room_views"] == 2
    # Without the flag the request is the one detectors were saved with before it existed.
    plain = _request(PerceptionConfig.preset("smoke"), ["FloorPlan1"], _meta(root))
    assert "rooms_per_type" not in plain["config"] and "room_views" not in plain["config"]
    bad = ["detector", "train", "--data", str(root), "--preset", "smoke", "--rooms-per-type", "-1"]
    assert cogrnav_main(bad) == 2
    assert "--rooms-per-type must be >= 0" in capsys.readouterr().err


def test_a_dataset_the_world_did_not_make_trains_on_its_own_rooms(tmp_path: Path) -> None:
    """A preset that asks for more rooms still trains on a dataset from real AI2-THOR or the
    lineage's release (here the perception toy, generator "perception-toy"): on its own rooms,
    and the provenance says the rooms were ignored."""
    import dataclasses

    from cogrnav.perception.detr import train_or_reuse
    from cogrnav.perception.toy import make_toy_dataset

    root = tmp_path / "data"
    make_toy_dataset(root, {"train": ["FloorPlan1"], "val": ["FloorPlan21"], "test": []},
                     views_per_scene=3)  # fmt: skip
    cfg = PerceptionConfig.preset("smoke")
    cfg.detector = "detr"
    cfg.detr = dataclasses.replace(cfg.detr, steps=2, rooms_per_type=1, room_views=2)
    lines: list[str] = []
    prov = train_or_reuse(root, _meta(root), None, cfg, None, log=lines.append)
    assert prov["scenes"] == ["FloorPlan1"] and "detector_rooms" not in prov
    assert "cannot render" in prov["detector_rooms_ignored"]
    assert any("rooms_per_type ignored" in ln for ln in lines)
    assert not (root / ROOMS_DIR).exists()


def test_rooms_need_the_pixel_detector(smoke_root: Path) -> None:
    """Rendered rooms have no stored ResNet-18 maps: refused before anything is written."""
    import dataclasses

    from cogrnav.perception.detr import train_or_reuse

    cfg = PerceptionConfig.preset("quick")
    cfg.with_arch("quick", "detr")  # DETR on the stored maps
    cfg.detr = dataclasses.replace(cfg.detr, rooms_per_type=1)
    assert cfg.detr.inputs == "resnet18_maps"
    with pytest.raises(ValueError, match="needs inputs='pixels'"):
        train_or_reuse(smoke_root, _meta(smoke_root), None, cfg, None, force=True)
    assert not (smoke_root / ROOMS_DIR).exists()
