"""Closed-loop evaluation off the grid: the online agent drives the embedded renderer.

Poses are continuous ``(x, z, heading, horizon)``. Actions have the paper's magnitudes (MoveAhead
0.25 m, Rotate 45°, Look 30°) plus optional Gaussian actuation noise: MoveAhead moves
``0.25 + N(0, σ_t)`` m forward and ``N(0, σ_t)`` m sideways and turns by ``N(0, σ_r)``°; a
rotation turns ``±45 + N(0, σ_r)``°; the camera tilt is exact, clamped to the dataset's horizons.
A move that would bring the agent's disc (radius 0.2 m, as the scene generator's reachable grid
uses) closer to a wall or a floor object than the grid allows fails and leaves the pose
unchanged, as a failed MoveAhead does in AI2-THOR. The camera height is configurable (1.0 m on
the paper's TurtleBot4; the dataset's by default).

Success is the offline rule: Done while an instance of the target covers
``visibility_min_pixels`` pixels of the id buffer and lies within ``visibility_distance`` (1.5 m)
of the camera. SPL uses the episode's grid optimal length (an approximation off the grid).

Frames go through the bake's image encoding (JPEG quality 90 by default) before the agent sees
them, so with no noise at grid poses the agent sees exactly the stored features.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cogrnav.deploy.agent import ACTION_NAMES, DONE, OnlineAgent
from cogrnav.scenes.model import Scene

AGENT_RADIUS = 0.2  # cogrnav.scenes.generator.AGENT_RADIUS: the reachable grid's clearance
MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, LOOK_UP, LOOK_DOWN = range(5)


@dataclass(frozen=True)
class Actuation:
    """Action magnitudes and Gaussian actuation noise (standard deviations)."""

    move: float = 0.25
    """MoveAhead distance (m)"""
    rotate: float = 45.0
    """RotateLeft/Right angle (degrees)"""
    look: float = 30.0
    """LookUp/Down camera tilt (degrees)"""
    translation_noise: float = 0.0
    """std of the forward and sideways error of a MoveAhead (m)"""
    rotation_noise: float = 0.0
    """std of the heading error of every move and rotation (degrees)"""


@dataclass
class Pose:
    x: float
    z: float
    heading: float  # degrees, 0 faces +z, 90 faces +x
    horizon: float  # degrees down


class Collider:
    """Free-space test of the agent's disc against a scene's walls and floor furniture."""

    def __init__(self, scene: Scene, radius: float = AGENT_RADIUS) -> None:
        self.radius = radius
        self.walls = np.array([[w.x0, w.z0, w.x1, w.z1] for w in scene.walls], np.float64)
        self.half_t = np.array([w.thickness / 2 for w in scene.walls], np.float64)
        self.blockers = [
            o for o in scene.objects if o.on_floor and o.parent is None and not o.on_wall
        ]

    def free(self, x: float, z: float) -> bool:
        from cogrnav.scenes.geometry import EPS, box_distance

        p = np.array([[x, z]], np.float64)
        if len(self.walls):
            a = self.walls[:, :2]
            ab = self.walls[:, 2:] - a
            ap = p - a
            t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), EPS), 0.0, 1.0)
            d = np.hypot(*(ap - t[:, None] * ab).T)
            if (d < self.half_t + self.radius - EPS).any():
                return False
        return all(float(box_distance(p, o)[0]) >= self.radius - EPS for o in self.blockers)

    def path_free(self, x0: float, z0: float, x1: float, z1: float, substeps: int = 5) -> bool:
        return all(
            self.free(x0 + (x1 - x0) * k / substeps, z0 + (z1 - z0) * k / substeps)
            for k in range(1, substeps + 1)
        )


class ContinuousSim:
    """One scene in continuous space: :meth:`step` moves the pose, :meth:`render` shows it."""

    def __init__(
        self,
        scene: Scene,
        renderer: Any,
        actuation: Actuation,
        camera_height: float,
        horizons: tuple[float, float] = (0.0, 30.0),
        rng: np.random.Generator | None = None,
    ) -> None:
        self.scene = scene
        self.renderer = renderer
        self.act = actuation
        self.camera_height = float(camera_height)
        self.horizons = (float(min(horizons)), float(max(horizons)))
        self.rng = rng or np.random.default_rng(0)
        self.collider = Collider(scene)
        self.pose = Pose(0.0, 0.0, 0.0, 0.0)
        renderer.load(scene)

    def reset(self, pose: Pose) -> None:
        self.pose = Pose(pose.x, pose.z, pose.heading, pose.horizon)

    def _noise(self, std: float) -> float:
        return float(self.rng.normal(0.0, std)) if std > 0 else 0.0

    def step(self, action: int) -> bool:
        """Apply one action; returns False when a MoveAhead collided (pose unchanged)."""
        p, a = self.pose, self.act
        if action == MOVE_AHEAD:
            fwd = a.move + self._noise(a.translation_noise)
            side = self._noise(a.translation_noise)
            h = math.radians(p.heading)
            # forward = (sin h, cos h); right = (cos h, -sin h) in (x, z)
            nx = p.x + fwd * math.sin(h) + side * math.cos(h)
            nz = p.z + fwd * math.cos(h) - side * math.sin(h)
            turn = self._noise(a.rotation_noise)
            if not self.collider.path_free(p.x, p.z, nx, nz):
                return False
            self.pose = Pose(nx, nz, (p.heading + turn) % 360.0, p.horizon)
        elif action in (ROTATE_LEFT, ROTATE_RIGHT):
            sign = -1.0 if action == ROTATE_LEFT else 1.0
            turn = sign * a.rotate + self._noise(a.rotation_noise)
            self.pose = Pose(p.x, p.z, (p.heading + turn) % 360.0, p.horizon)
        elif action in (LOOK_UP, LOOK_DOWN):
            d = -a.look if action == LOOK_UP else a.look
            lo, hi = self.horizons
            self.pose = Pose(p.x, p.z, p.heading, min(hi, max(lo, p.horizon + d)))
        return True

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        p = self.pose
        rgb, ids = self.renderer.render(p.x, p.z, p.heading, p.horizon, camera_y=self.camera_height)
        return rgb, ids

    def visible_types(self, ids: np.ndarray, min_pixels: int, distance: float) -> set[str]:
        """Object types visible by the offline rule (pixels and distance from the camera)."""
        from cogrnav.render.annotate import annotate

        p = self.pose
        ann = annotate(self.scene, ids, p.x, p.z, p.heading, p.horizon, self.camera_height)
        return {
            self.scene.objects[a["index"]].type
            for a in ann
            if a["pixels"] >= min_pixels and a["distance"] <= distance
        }


def encode_like_bake(rgb: np.ndarray, fmt: str = "jpeg", quality: int = 90) -> np.ndarray:
    """The frame as the bake stored it (encode + decode), so features match the dataset's."""
    from PIL import Image

    if fmt not in ("jpeg", "png"):
        return rgb
    if fmt == "png":
        return rgb  # lossless
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    with Image.open(io.BytesIO(buf.getvalue())) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


@dataclass
class EpisodeResult:
    record: dict[str, Any]
    frames: list[np.ndarray] = field(default_factory=list)
    rows: list[dict[str, np.ndarray]] = field(default_factory=list)
    path: list[tuple[float, float, float]] = field(default_factory=list)


def run_episode(
    agent: OnlineAgent,
    sim: ContinuousSim,
    episode: Any,
    max_steps: int,
    min_pixels: int,
    visibility_distance: float = 1.5,
    image_format: str = "jpeg",
    keep_frames: bool = False,
) -> EpisodeResult:
    """Drive one episode (an :class:`~cogrnav.envs.episodes.Episode`) to Done or ``max_steps``."""
    from cogrnav.evaluate.metrics import episode_spl
    from cogrnav.scenes.model import parse_viewpoint_key

    x, z, rot, hor = parse_viewpoint_key(episode.start)
    sim.reset(Pose(x, z, float(rot), float(hor)))
    agent.reset()
    agent.target = None
    oracle = getattr(agent.detector, "set_scene", None)
    if callable(oracle):
        oracle(sim.scene)
    res = EpisodeResult({})
    actions: list[int] = []
    collisions = 0
    success = False
    latency: list[float] = []
    for _ in range(max_steps):
        rgb, ids = sim.render()
        frame = encode_like_bake(rgb, image_format)
        step = agent.step(frame, episode.target, ids)
        latency.append(sum(step.seconds.values()))
        actions.append(step.action)
        res.path.append((sim.pose.x, sim.pose.z, sim.pose.heading))
        if keep_frames:
            res.frames.append(frame)
            res.rows.append(step.rows)
        if step.action == DONE:
            success = episode.target in sim.visible_types(ids, min_pixels, visibility_distance)
            break
        if not sim.step(step.action):
            collisions += 1
    length = len(actions)
    res.record = {
        "id": episode.id,
        "scene": episode.scene,
        "room_type": episode.room_type,
        "target": episode.target,
        "start": episode.start,
        "success": bool(success),
        "length": length,
        "optimal_length": int(episode.optimal_length),
        "spl": episode_spl(success, int(episode.optimal_length), length),
        "collisions": collisions,
        "actions": [ACTION_NAMES[a] for a in actions],
        "end": [round(sim.pose.x, 3), round(sim.pose.z, 3), round(sim.pose.heading, 1)],
        "step_seconds_mean": float(np.mean(latency)) if latency else 0.0,
    }
    return res


def evaluate_continuous(
    agent: OnlineAgent,
    ds: Any,
    episodes: list[Any],
    actuation: Actuation,
    camera_height: float | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    split: str = "test",
    video_dir: Path | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run ``episodes`` of an :class:`~cogrnav.offline.reader.OfflineDataset` in continuous space.

    One renderer at the dataset's image size and field of view; scenes come from each scene
    folder's ``scene.json``. Writes ``video_dir/ep{id}.gif`` per episode when given.
    """
    from cogrnav.envs.core import EnvConfig
    from cogrnav.perception.data import min_pixels_of
    from cogrnav.render import Renderer

    meta = ds.meta
    w, h = (meta.get("image_size") or [300, 300])[:2]
    renderer = Renderer(width=int(w), height=int(h), fov=float(meta.get("fov", 90.0)))
    caps = EnvConfig.for_eval(split)
    min_px = min_pixels_of(meta)
    vis_d = float(meta.get("visibility_distance", 1.5))
    fmt = str(meta.get("stages", {}).get("world", {}).get("image_format", "jpeg"))
    rng = np.random.default_rng(seed)
    records: list[dict[str, Any]] = []
    sims: dict[str, ContinuousSim] = {}
    try:
        for i, ep in enumerate(episodes):
            if ep.scene not in sims:
                sims.clear()  # one scene loaded at a time
                scene = Scene.load(ds.root / ep.scene / "scene.json")
                cam = scene.camera_height if camera_height is None else camera_height
                sims[ep.scene] = ContinuousSim(scene, renderer, actuation, cam, (0.0, 30.0), rng)
            sim = sims[ep.scene]
            cap = int(max_steps) if max_steps is not None else caps.max_steps_for(ep.room_type)
            res = run_episode(
                agent, sim, ep, cap, min_px, vis_d, fmt, keep_frames=video_dir is not None
            )
            if video_dir is not None:
                from cogrnav.deploy.video import episode_gif

                episode_gif(
                    Path(video_dir) / f"ep{ep.id:04d}_{ep.scene}_{ep.target}.gif",
                    sim.scene,
                    ep.target,
                    res.frames,
                    res.rows,
                    res.path,
                    agent.family.categories,
                    res.record["actions"],
                )
            records.append(res.record)
            if progress:
                r = res.record
                print(
                    f"  [{i + 1}/{len(episodes)}] {ep.scene} {ep.target}: "
                    f"{'success' if r['success'] else 'fail'} in {r['length']} steps",
                    flush=True,
                )
    finally:
        renderer.close()
    return records
