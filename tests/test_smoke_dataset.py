"""Integration tests on the REAL smoke dataset (scene generator -> renderer -> bake -> perception).

The dataset is baked once per session by the ``smoke_root`` fixture (tests/conftest.py).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cogrnav.categories import ITHOR_TARGETS
from cogrnav.envs import EnvConfig, ObjectNavEnv
from cogrnav.evaluate.agents import OracleAgent, RandomAgent
from cogrnav.evaluate.metrics import summarize
from cogrnav.evaluate.runner import evaluate
from cogrnav.offline.reader import OfflineDataset
from cogrnav.offline.validate import validate


def test_smoke_dataset_validates(smoke_root: Path) -> None:
    report = validate(smoke_root, require=("world", "resnet18", "detr", "images"), images="sample")
    assert report.ok, report.errors[:3]
    meta = json.loads((smoke_root / "dataset.json").read_text())
    assert meta["format"] == "cogrnav-offline/1"
    assert set(meta["stages"]) >= {"world", "resnet18", "detr"}
    assert meta["stages"]["detr"].get("detector") == "oracle" or "oracle" in json.dumps(
        meta["stages"]["detr"]
    )


def test_every_target_in_a_scene_is_reachable_and_visible(smoke_root: Path) -> None:
    ds = OfflineDataset(smoke_root)
    for name in ds.scenes:
        scene = json.loads((smoke_root / name / "scene.json").read_text())
        present = {o["type"] for o in scene["objects"]} & set(ITHOR_TARGETS)
        assert present, name
        sc = ds.scene(name)
        for t in present:
            ti = ds.family.target_index(t)
            assert sc.visible_targets[:, ti].any(), f"{name}: {t} is never visible"
            d = sc.distance(ti)
            # from every view the target can be reached (the reachable grid is connected)
            assert (d >= 0).all(), f"{name}: {t} unreachable from some view"


def test_graph_matches_reachable_grid(smoke_root: Path) -> None:
    for name in ("FloorPlan1", "FloorPlan426"):
        graph = json.loads((smoke_root / name / "graph.json").read_text())
        grid = json.loads((smoke_root / name / "grid.json").read_text())
        assert len(graph["nodes"]) == len(grid) * 8 * 2
        cells = {(round(p["x"] / 0.25), round(p["z"] / 0.25)) for p in grid}
        for e in graph["links"]:
            x, z = (float(v) for v in e["target"].split("|")[:2])
            assert (round(x / 0.25), round(z / 0.25)) in cells


def test_oracle_is_perfect_and_random_is_poor(smoke_root: Path) -> None:
    cfg = EnvConfig.for_eval("test")
    cfg = type(cfg)(**{**cfg.__dict__, "obs_features": False})
    oracle = summarize(evaluate(smoke_root, "test", OracleAgent(), progress=False, config=cfg))
    assert oracle["overall"]["all"]["sr"] == 1.0
    assert oracle["overall"]["all"]["spl"] == pytest.approx(1.0)
    rnd = summarize(evaluate(smoke_root, "test", RandomAgent(seed=0), progress=False, config=cfg))
    n = rnd["overall"]["all"]["n"]
    assert n == oracle["overall"]["all"]["n"] >= 100
    # Random calls Done on 1/6 of its steps: it rarely happens to be looking at the target.
    assert 0.0 <= rnd["overall"]["all"]["sr"] <= 0.25
    assert rnd["overall"]["all"]["spl"] < oracle["overall"]["all"]["spl"]


def test_check_env_on_real_data(smoke_root: Path) -> None:
    from gymnasium.utils.env_checker import check_env

    env = ObjectNavEnv(smoke_root, EnvConfig(split="train"))
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs["visual"].shape == (512, 7, 7) and obs["visual"].dtype == np.float32
    # smoke features are real: the ResNet map is not all zeros and some slot holds a detection
    assert np.abs(obs["visual"]).sum() > 0
    seen = 0.0
    for _ in range(20):
        obs, *_ = env.step(np.int64(1))
        seen += float(obs["det_mask"].sum())
    assert seen > 0


def test_killed_bake_resumes(smoke_root: Path, tmp_path: Path, monkeypatch: Any) -> None:
    """A scene whose stage did not finish is redone; finished scenes are not touched."""
    from cogrnav.sources import synthetic
    from cogrnav.sources.bake import BakeConfig, bake

    root = tmp_path / "data"
    shutil.copytree(smoke_root, root)
    # Simulate a bake killed in the middle of FloorPlan426's world stage: no marker, junk file.
    (root / "FloorPlan426" / ".stages" / "world.done").unlink()
    (root / "FloorPlan426" / "graph.json").write_text("{half a file")
    done_before = (root / "FloorPlan1" / ".stages" / "world.done").read_text()
    calls: list[str] = []
    real = synthetic.bake_world_scene

    def spy(scene: Any, scene_dir: Path, cfg: Any) -> Any:
        calls.append(scene.name)
        return real(scene, scene_dir, cfg)

    monkeypatch.setattr(synthetic, "bake_world_scene", spy)
    bake(
        BakeConfig(
            out=root, preset="smoke", progress=False, workers=1, perception=False, episodes=False
        )
    )
    assert calls == ["FloorPlan426"]
    assert (root / "FloorPlan1" / ".stages" / "world.done").read_text() == done_before
    validate(root, scenes=["FloorPlan426"], require=("world",))


def test_crash_inside_a_stage_leaves_no_done_marker(tmp_path: Path, monkeypatch: Any) -> None:
    from cogrnav.sources import synthetic
    from cogrnav.sources.bake import BakeConfig, bake

    def boom(scene: Any, scene_dir: Path, cfg: Any) -> Any:
        (scene_dir / "graph.json").parent.mkdir(parents=True, exist_ok=True)
        raise RuntimeError("killed")

    monkeypatch.setattr(synthetic, "bake_world_scene", boom)
    cfg = BakeConfig(out=tmp_path / "d", preset="smoke", scenes=["FloorPlan401"], progress=False,
                     workers=1, perception=False, episodes=False)  # fmt: skip
    with pytest.raises(RuntimeError, match="killed"):
        bake(cfg)
    assert not (tmp_path / "d" / "FloorPlan401" / ".stages" / "world.done").exists()


def test_parallel_perception_redoes_scenes_in_worker_processes(
    smoke_root: Path, tmp_path: Path
) -> None:
    """``--parallel-perception``: the ResNet-18 / detection stages run scenes in a process pool
    and write the same maps as the one-process bake (up to thread-count rounding)."""
    import h5py

    from cogrnav.sources.bake import BakeConfig, bake, make_stages
    from cogrnav.sources.synthetic import WorldConfig

    cfg = BakeConfig(out=tmp_path / "data", preset="smoke", progress=False, workers=2,
                     episodes=False, parallel_perception=True)  # fmt: skip
    stages = make_stages(cfg, 64, WorldConfig())
    assert [getattr(s, "parallel", None) for s in stages[1:]] == [True, True]
    root = tmp_path / "data"
    shutil.copytree(smoke_root, root)
    redo = ["FloorPlan421", "FloorPlan426"]  # the two smallest scenes (1,072 and 1,120 views)
    before = {}
    for s in redo:
        with h5py.File(root / s / "resnet18_featuremap.hdf5") as f:
            before[s] = {k: f[k][()] for k in list(f)[:5]}
        (root / s / ".stages" / "resnet18.done").unlink()
        (root / s / "resnet18_featuremap.hdf5").unlink()
    bake(cfg)
    for s in redo:
        assert (root / s / ".stages" / "resnet18.done").is_file()
        with h5py.File(root / s / "resnet18_featuremap.hdf5") as f:
            for k, v in before[s].items():
                np.testing.assert_allclose(f[k][()].astype(np.float32), v.astype(np.float32),
                                           rtol=0.05, atol=0.05)  # fmt: skip
    validate(root, scenes=redo)
