"""The deployment runtime (issue 14): online agent, continuous sim, ROS 2 bags, motion control."""

from __future__ import annotations

import copy
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from cogrnav.errors import DataError, DatasetError, UsageError

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def run_dir(smoke_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny gal_tvd run (no prior needed) on the smoke dataset."""
    from cogrnav.train.config import preset
    from cogrnav.train.launch import train

    out = tmp_path_factory.mktemp("deploy") / "run"
    train(preset("smoke", data=smoke_root, variant="gal_tvd", out=out, progress=False), echo=False)
    return out


@pytest.fixture(scope="module")
def coco_detr(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny randomly initialised transformers DETR with COCO label names, saved locally."""
    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.detr import build_detr

    labels = ["person", "tv", "refrigerator", "chair", "sink", "toaster", "laptop", "book"]
    model = build_detr(PerceptionConfig.preset("smoke").detr, labels)
    out = tmp_path_factory.mktemp("coco_detr")
    model.save_pretrained(out)
    return out


def _jpeg(rgb: np.ndarray) -> np.ndarray:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=90)
    return np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))


def test_online_features_equal_baked(smoke_root: Path, run_dir: Path) -> None:
    """A frame rendered at a grid view gives the baked features of that view (float16)."""
    from cogrnav.deploy import load_online_agent
    from cogrnav.offline.reader import OfflineDataset
    from cogrnav.render import Renderer
    from cogrnav.scenes.model import Scene, parse_viewpoint_key

    agent = load_online_agent(run_dir, smoke_root)
    assert agent.provenance["detector"] == "oracle"
    ds = OfflineDataset(smoke_root)
    name = ds.split("train")[0]
    sc = ds.scene(name)
    scene = Scene.load(sc.path / "scene.json")
    w, h = ds.meta["image_size"]
    slots, maps = sc.detections(), sc.resnet()
    r = Renderer(width=w, height=h, fov=ds.meta["fov"])
    r.load(scene)
    agent.detector.set_scene(scene)
    checked = 0
    try:
        for i in np.linspace(0, len(sc.keys) - 1, 6).astype(int):
            x, z, rot, hor = parse_viewpoint_key(sc.keys[i])
            rgb, ids = r.render(x, z, rot, hor)
            frame = _jpeg(rgb)  # the bake stores JPEG (quality 90)
            np.testing.assert_array_equal(frame, sc.image(sc.keys[i]))
            obs = agent.observe(frame, "Fridge", ids)
            tol = {"rtol": 1e-3, "atol": 2e-3}  # float16 rounding of the stored numbers
            np.testing.assert_allclose(obs["visual"], maps[i].astype(np.float32), **tol)
            np.testing.assert_array_equal(obs["det_mask"], slots.mask[i].astype(np.float32))
            np.testing.assert_allclose(
                obs["det_features"], slots.features[i].astype(np.float32), **tol
            )
            np.testing.assert_allclose(obs["det_boxes"], slots.boxes[i], atol=1e-6)
            np.testing.assert_allclose(obs["det_scores"], slots.scores[i])
            checked += int(slots.mask[i].sum())
    finally:
        r.close()
    assert checked > 0  # some views had detections to compare


def test_agent_steps_and_refuses(smoke_root: Path, run_dir: Path, coco_detr: Path) -> None:
    from cogrnav.deploy import load_online_agent
    from cogrnav.deploy.agent import check_compatible
    from cogrnav.offline.reader import OfflineDataset
    from cogrnav.train.policy import load_agent

    agent = load_online_agent(run_dir, smoke_root, detector="none", allow_detector_mismatch=True)
    frame = np.zeros((90, 120, 3), np.uint8)
    s1 = agent.step(frame, "Television")
    assert 0 <= s1.action < 6 and s1.logits.shape == (6,)
    assert agent.policy.hidden is not None
    with pytest.raises(UsageError, match="not a target"):
        agent.step(frame, "Banana")
    # Detector other than the training one: refused unless allowed.
    with pytest.raises(UsageError, match="allow-detector-mismatch"):
        load_online_agent(run_dir, smoke_root, detector="none")
    # COCO DETR: a target COCO lacks is refused with a message.
    coco = load_online_agent(
        run_dir, smoke_root, detector=f"hf:{coco_detr}", allow_detector_mismatch=True
    )
    assert coco.detector.info["coco_mapping"]["tv"] == "Television"
    assert coco.step(frame, "Television").action in range(6)
    with pytest.raises(UsageError, match="no COCO class"):
        coco.step(frame, "LightSwitch")
    # Oracle detector off the simulator.
    oracle = load_online_agent(run_dir, smoke_root)
    with pytest.raises(UsageError, match="id buffer"):
        oracle.step(frame, "Television")
    # The prior: the checkpoint's own (zeros for gal_tvd) passes, another one is refused.
    from cogrnav.commonsense.prior import save_prior, uniform_prior

    fam = OfflineDataset(smoke_root).family
    zeros = uniform_prior(list(fam.targets), list(fam.categories))
    save_prior(zeros, run_dir.parent / "zeros.json")
    load_online_agent(run_dir, smoke_root, prior=run_dir.parent / "zeros.json")
    zeros.matrix[0, 0] = 0.5
    save_prior(zeros, run_dir.parent / "other.json")
    with pytest.raises(DataError, match="not the one"):
        load_online_agent(run_dir, smoke_root, prior=run_dir.parent / "other.json")
    # Family / perception mismatches.
    _, info = load_agent(run_dir)
    ds = OfflineDataset(smoke_root)
    ds.meta = copy.deepcopy(ds.meta)
    bad = {**info, "model_build": {**info["model_build"], "family": "robothor"}}
    with pytest.raises(DataError, match="family"):
        check_compatible(bad, ds, "oracle", False)
    ds.meta["stages"]["resnet18"]["weights_sha256"] = "0" * 64  # as if baked with other weights
    with pytest.raises(DataError, match="ResNet-18 weights"):
        check_compatible(info, ds, "oracle", False)
    with pytest.raises((DataError, DatasetError)):
        load_online_agent(run_dir, smoke_root / "nope")


def test_collider_matches_reachable_grid(smoke_root: Path) -> None:
    from cogrnav.deploy.sim import Collider
    from cogrnav.scenes.model import Scene

    scene = Scene.load(smoke_root / "FloorPlan1" / "scene.json")
    col = Collider(scene)
    assert all(col.free(x, z) for x, z in scene.reachable)
    w = scene.walls[0]
    assert not col.free((w.x0 + w.x1) / 2, (w.z0 + w.z1) / 2)
    furniture = [o for o in col.blockers]
    assert furniture and not col.free(furniture[0].center[0], furniture[0].center[2])


def test_continuous_sim_motion(smoke_root: Path) -> None:
    from cogrnav.deploy.sim import Actuation, ContinuousSim, Pose
    from cogrnav.render import Renderer
    from cogrnav.scenes.model import Scene

    scene = Scene.load(smoke_root / "FloorPlan1" / "scene.json")
    r = Renderer(width=32, height=32)
    try:
        sim = ContinuousSim(scene, r, Actuation(), 1.0)
        x, z = scene.reachable[0]
        sim.reset(Pose(x, z, 0.0, 0.0))
        sim.step(2)  # RotateRight 45
        assert sim.pose.heading == pytest.approx(45.0)
        sim.step(4)
        sim.step(4)  # LookDown twice: clamped at 30
        assert sim.pose.horizon == 30.0
        # Walk straight until blocked: every accepted move is exactly 0.25 m, collisions keep the pose.
        sim.reset(Pose(x, z, 180.0, 0.0))
        moves = [sim.step(0) for _ in range(60)]
        assert not all(moves)
        assert sim.collider.free(sim.pose.x, sim.pose.z)
        n = sum(moves)
        assert math.hypot(sim.pose.x - x, sim.pose.z - z) == pytest.approx(0.25 * n, abs=1e-9)
        rgb, ids = sim.render()
        assert rgb.shape == (32, 32, 3) and ids.shape == (32, 32)
        noisy = ContinuousSim(scene, r, Actuation(translation_noise=0.05, rotation_noise=5.0), 1.0)
        noisy.reset(Pose(x, z, 90.0, 0.0))
        noisy.step(1)
        assert noisy.pose.heading != pytest.approx(45.0)
    finally:
        r.close()


def test_deploy_sim_gap_table(smoke_root: Path, run_dir: Path, tmp_path: Path) -> None:
    from cogrnav.deploy.cli import SimConfig, run_sim

    out = tmp_path / "sim"
    cfg = SimConfig(
        checkpoint=run_dir,
        data=smoke_root,
        max_episodes=2,
        max_steps=12,
        out=out,
        compare_detector="none",
    )
    res = run_sim(cfg, echo=False)
    names = [r["setting"] for r in res["rows"]]
    assert names[0] == "grid (offline)" and names[1] == "continuous"
    assert names[2].startswith("continuous + noise")
    assert [r["detector"] for r in res["rows"]] == [
        "oracle (baked)",
        *["oracle"] * 2,
        *["none"] * 2,
    ]
    assert "| grid (offline) |" in res["table"]
    assert len(list((out / "videos").glob("*.gif"))) == 2
    grid = [json.loads(line) for line in (out / "grid.jsonl").read_text().splitlines()]
    cont = [json.loads(line) for line in (out / "continuous.jsonl").read_text().splitlines()]
    from cogrnav.deploy.agent import ACTION_NAMES

    for g, c in zip(grid, cont, strict=True):
        ga = [ACTION_NAMES[a] if isinstance(a, int) else a for a in g["actions"]]
        # Until the first MoveAhead the continuous poses are grid poses: same frames, same actions.
        k = next((i for i, a in enumerate(ga) if a == "MoveAhead"), len(ga) - 1)
        assert c["actions"][: k + 1] == ga[: k + 1]
    gap = json.loads((out / "gap.json").read_text())
    assert gap["rows"][1]["summary"]["overall"]["all"]["n"] == 2


def _frames(smoke_root: Path, n: int) -> list[np.ndarray]:
    from cogrnav.offline.reader import OfflineDataset

    sc = OfflineDataset(smoke_root).scene("FloorPlan1")
    return [sc.image(k) for k in sc.keys[:n]]


@pytest.mark.parametrize(("storage", "compressed"), [("mcap", False), ("sqlite3", True)])
def test_deploy_bag(
    smoke_root: Path, run_dir: Path, coco_detr: Path, tmp_path: Path, storage: str, compressed: bool
) -> None:
    pytest.importorskip("rosbags")
    from cogrnav.cli import main
    from cogrnav.deploy.bag import CMD_VEL, read_frames, read_twists, write_image_bag

    frames = _frames(smoke_root, 4)
    bag_in = write_image_bag(tmp_path / "in", frames, storage=storage, compressed=compressed)
    topic, back = read_frames(bag_in)
    assert topic == "/oakd/rgb/preview/image_raw" and len(back) == 4
    if not compressed:
        np.testing.assert_array_equal(back[0][1], frames[0])
    out = tmp_path / "out"
    rc = main(
        ["deploy", "bag", "--checkpoint", str(run_dir), "--data", str(smoke_root),
         "--in", str(bag_in), "--out", str(out), "--target", "Television",
         "--detector", f"hf:{coco_detr}", "--allow-detector-mismatch", "--storage", storage]
    )  # fmt: skip
    assert rc == 0
    twists = read_twists(out)
    assert 1 <= len(twists) <= 4
    assert [t for t, _, _ in twists] == [t for t, _ in back][: len(twists)]
    for _, v, w in twists:
        assert 0.0 <= v <= 0.2 + 1e-9 and abs(w) <= 0.6 + 1e-9
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types[CMD_VEL] == "geometry_msgs/msg/Twist"
    # A bad detector name is a usage error (exit 2), a missing bag a data error (exit 1).
    args = ["deploy", "bag", "--checkpoint", str(run_dir), "--data", str(smoke_root),
            "--out", str(tmp_path / "o2"), "--target", "Television"]  # fmt: skip
    assert main([*args, "--in", str(bag_in), "--detector", "yolo"]) == 2
    assert main([*args, "--in", str(tmp_path / "none"), "--detector", "none",
                 "--allow-detector-mismatch"]) == 1  # fmt: skip


def _simulate(ex: Any, pose: tuple[float, float, float], dt: float = 0.05) -> tuple[Any, int]:
    """Integrate unicycle kinematics under the executor's commands until it finishes."""
    x, y, yaw = pose
    t, n = 0.0, 0
    while True:
        v, w, done = ex.update((x, y, yaw), t)
        assert v <= ex.p.linear_speed + 1e-9 and abs(w) <= ex.p.angular_speed + 1e-9
        if done:
            return (x, y, yaw), n
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
        t += dt
        n += 1


def test_motion_executor() -> None:
    from cogrnav.deploy.motion import ActionExecutor, MotionParams, open_loop

    p = MotionParams()
    ex = ActionExecutor(p)
    ex.start(0, (1.0, 2.0, math.pi / 2), 0.0)
    (x, y, yaw), _ = _simulate(ex, (1.0, 2.0, math.pi / 2))
    assert math.hypot(x - 1.0, y - 2.0) == pytest.approx(0.25, abs=0.02)
    ex.start(1, (0.0, 0.0, 0.0), 0.0)  # RotateLeft: counter-clockwise
    (_, _, yaw), _ = _simulate(ex, (0.0, 0.0, 0.0))
    assert math.degrees(yaw) == pytest.approx(45.0, abs=2.5)
    ex.start(3, (0.0, 0.0, 0.0), 0.0)  # LookUp: no motion on a TurtleBot4
    assert ex.update((0.0, 0.0, 0.0), 0.0) == (0.0, 0.0, True)
    ex.start(0, (0.0, 0.0, 0.0), 0.0)  # blocked: times out and stops
    assert ex.update((0.0, 0.0, 0.0), p.timeout + 1)[2] and ex.timed_out
    v, w, secs = open_loop(2, p)
    assert v == 0 and w == -p.angular_speed and secs == pytest.approx(math.radians(45) / 0.6)


def test_ros_node_imports_without_ros() -> None:
    import cogrnav.deploy.ros_node as node

    if node.rclpy is None:
        assert node.main([]) == 2
