"""The ``world`` bake stage for the embedded simulator: scene -> rendered views -> offline files.

For every reachable grid point x 8 headings x 2 horizons it renders RGB + object ids once, derives
ground-truth boxes and AI2-THOR-style visibility from the id buffer, and writes the lineage's
per-scene files (graph.json, grid.json, visible_object_map_1.5.json, optimal_action.json) plus ours
(scene.json, gt_boxes.json, images.hdf5). Everything the env needs later is a table look-up.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import networkx as nx
import numpy as np

from cogrnav.categories import object_type
from cogrnav.offline.io import atomic_path, write_json_atomic
from cogrnav.scenes.model import GRID_SIZE, Scene, parse_viewpoint_key, viewpoint_key

ROTATIONS: tuple[int, ...] = (0, 45, 90, 135, 180, 225, 270, 315)
HORIZONS: tuple[int, ...] = (0, 30)
MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, LOOK_UP, LOOK_DOWN, DONE = range(6)
ACTION_NAMES = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Done")

# Unit grid step per heading; diagonals move one cell in both x and z (DESIGN §3).
_STEP: dict[int, tuple[int, int]] = {
    0: (0, 1), 45: (1, 1), 90: (1, 0), 135: (1, -1),
    180: (0, -1), 225: (-1, -1), 270: (-1, 0), 315: (-1, 1),
}  # fmt: skip


def _cell(x: float, z: float) -> tuple[int, int]:
    return round(x / GRID_SIZE), round(z / GRID_SIZE)


def build_graph(
    reachable: list[tuple[float, float]], horizons: tuple[int, ...] = HORIZONS
) -> nx.DiGraph:
    """The viewpoint graph: nodes = keys, edge u->v with ``action`` when that action takes u to v.

    A diagonal MoveAhead also needs both orthogonal neighbours free, so the agent never squeezes
    between two obstacles that touch at a corner.
    """
    cells = {_cell(x, z): (x, z) for x, z in reachable}
    g = nx.DiGraph()
    for x, z in cells.values():
        for r in ROTATIONS:
            for h in horizons:
                g.add_node(viewpoint_key(x, z, r, h))
    hs = sorted(horizons)
    for (cx, cz), (x, z) in cells.items():
        for r in ROTATIONS:
            for hi, h in enumerate(hs):
                u = viewpoint_key(x, z, r, h)
                dx, dz = _STEP[r]
                dest = (cx + dx, cz + dz)
                ok = dest in cells
                if ok and dx != 0 and dz != 0:
                    ok = (cx + dx, cz) in cells and (cx, cz + dz) in cells
                if ok:
                    nx_, nz_ = cells[dest]
                    g.add_edge(u, viewpoint_key(nx_, nz_, r, h), action=MOVE_AHEAD)
                g.add_edge(u, viewpoint_key(x, z, (r - 45) % 360, h), action=ROTATE_LEFT)
                g.add_edge(u, viewpoint_key(x, z, (r + 45) % 360, h), action=ROTATE_RIGHT)
                if hi > 0:  # LookUp decreases the horizon (30 = looking down)
                    g.add_edge(u, viewpoint_key(x, z, r, hs[hi - 1]), action=LOOK_UP)
                if hi + 1 < len(hs):
                    g.add_edge(u, viewpoint_key(x, z, r, hs[hi + 1]), action=LOOK_DOWN)
    return g


def bfs_to_goals(g: nx.DiGraph, goals: set[str]) -> dict[str, int]:
    """Actions needed from each view to reach any goal view (multi-source BFS on reversed edges)."""
    dist = {k: 0 for k in goals}
    q = deque(goals)
    while q:
        v = q.popleft()
        for u in g.predecessors(v):
            if u not in dist:
                dist[u] = dist[v] + 1
                q.append(u)
    return dist


def optimal_actions(
    g: nx.DiGraph, visible_by_type: dict[str, set[str]]
) -> dict[str, dict[str, int]]:
    """viewpoint -> target type -> optimal action (Done where the target is visible).

    Ties between equally short actions are broken by the action index, so the table is deterministic.
    """
    out: dict[str, dict[str, int]] = {k: {} for k in g.nodes}
    for t, goals in sorted(visible_by_type.items()):
        if not goals:
            continue
        dist = bfs_to_goals(g, goals)
        for u, d in dist.items():
            if d == 0:
                out[u][t] = DONE
                continue
            best = min(
                (
                    a["action"]
                    for _, v, a in g.out_edges(u, data=True)
                    if dist.get(v, 10**9) == d - 1
                ),
            )
            out[u][t] = int(best)
    return out


@dataclass
class WorldConfig:
    """Settings of the synthetic world stage."""

    image_size: tuple[int, int] = (300, 300)
    """Rendered image (width, height); the lineage uses 300x300."""
    fov: float = 90.0
    """Vertical field of view in degrees (AI2-THOR's default)."""
    image_format: str = "jpeg"
    """Encoding of images.hdf5 entries: jpeg (compact, default) or png (lossless)."""
    jpeg_quality: int = 90
    """JPEG quality when image_format == jpeg."""
    visibility_distance: float = 1.5
    """AI2-THOR's visibilityDistance: objects farther than this (m) are not visible."""
    min_pixels_at_300: int = 20
    """Pixels an object needs in the id buffer to count as visible, at 300x300 (scaled by area)."""
    horizons: tuple[int, ...] = HORIZONS
    """Camera horizons (degrees down) of the viewpoint grid."""

    def min_pixels(self) -> int:
        w, h = self.image_size
        return max(1, round(self.min_pixels_at_300 * (w * h) / (300 * 300)))


def gt_row(a: dict[str, Any]) -> list[Any]:
    """One ``gt_boxes.json`` row of an annotation: [object_id, x0, y0, x1, y1, pixels, distance]."""
    return [
        a["object_id"],
        *[int(v) for v in a["box"]],
        int(a["pixels"]),
        round(float(a["distance"]), 3),
    ]


def _encode(rgb: np.ndarray, fmt: str, quality: int) -> np.ndarray:
    import io

    from PIL import Image

    buf = io.BytesIO()
    if fmt == "jpeg":
        Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    elif fmt == "png":
        Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    else:
        raise ValueError(f"image_format must be 'jpeg' or 'png', not {fmt!r}")
    return np.frombuffer(buf.getvalue(), dtype=np.uint8)


_RENDERER: Any = None  # one per worker process: an EGL context cannot cross a fork


def _renderer(cfg: WorldConfig) -> Any:
    global _RENDERER
    from cogrnav.render import Renderer

    size = (cfg.image_size[0], cfg.image_size[1], cfg.fov)
    if _RENDERER is None or _RENDERER[0] != size:
        if _RENDERER is not None:
            _RENDERER[1].close()
        _RENDERER = (size, Renderer(width=size[0], height=size[1], fov=size[2]))
    return _RENDERER[1]


# One view's annotations: dicts with object_id, box (x0, y0, x1, y1), pixels, distance.
Annotations = list[dict[str, Any]]
ViewFn = Callable[[float, float, int, int], tuple[np.ndarray, Annotations]]


def write_world(
    scene_dir: Path,
    reachable: list[tuple[float, float]],
    agent_y: float,
    view: ViewFn,
    cfg: WorldConfig,
    scene_dict: dict[str, Any],
    scene_types: set[str],
) -> dict[str, Any]:
    """Visit every viewpoint with ``view`` and write a scene's world files into ``scene_dir``.

    Shared by every source (the embedded renderer, real AI2-THOR): ``view(x, z, rotation, horizon)``
    returns the RGB frame and the objects in it. Returns a summary for the bake log.
    """
    t0 = time.perf_counter()
    scene_dir.mkdir(parents=True, exist_ok=True)
    g = build_graph(reachable, cfg.horizons)
    keys = sorted(g.nodes)
    min_px = cfg.min_pixels()
    gt: dict[str, list[list[Any]]] = {}
    visible: dict[str, list[str]] = {}
    with atomic_path(scene_dir / "images.hdf5") as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = cfg.image_format
        f.attrs["width"], f.attrs["height"] = cfg.image_size
        for key in keys:
            x, z, rot, hor = parse_viewpoint_key(key)
            rgb, annotations = view(x, z, rot, hor)
            f.create_dataset(key, data=_encode(rgb, cfg.image_format, cfg.jpeg_quality))
            rows = []
            for a in annotations:
                rows.append(gt_row(a))
                # A source with its own visibility rule (AI2-THOR's `visible`) overrides ours.
                vis = a.get("visible")
                if vis is None:
                    vis = a["pixels"] >= min_px and a["distance"] <= cfg.visibility_distance
                if vis:
                    visible.setdefault(a["object_id"], []).append(key)
            gt[key] = rows
    visible_by_type: dict[str, set[str]] = {}
    for oid, ks in visible.items():
        visible_by_type.setdefault(object_type(oid), set()).update(ks)
    opt = optimal_actions(g, visible_by_type)
    write_json_atomic(scene_dir / "gt_boxes.json", gt)
    write_json_atomic(
        scene_dir / "visible_object_map_1.5.json",
        {k: sorted(v) for k, v in sorted(visible.items())},
    )
    write_json_atomic(scene_dir / "optimal_action.json", opt)
    write_json_atomic(scene_dir / "graph.json", nx.node_link_data(g, edges="links"))
    write_json_atomic(
        scene_dir / "grid.json", [{"x": x, "y": agent_y, "z": z} for x, z in reachable]
    )
    missing = sorted(scene_types - set(visible_by_type))
    d = dict(scene_dict)
    d["meta"] = {
        **d.get("meta", {}),
        "visible_types": sorted(visible_by_type),
        "never_visible_types": missing,
    }
    write_json_atomic(scene_dir / "scene.json", d)
    return {
        "views": len(keys),
        "visible_types": sorted(visible_by_type),
        "never_visible_types": missing,
        "seconds": round(time.perf_counter() - t0, 2),
    }


def bake_world_scene(scene: Scene, scene_dir: Path, cfg: WorldConfig) -> dict[str, Any]:
    """Render every viewpoint of an embedded ``scene`` and write its world files."""
    from cogrnav.render.annotate import annotate

    r = _renderer(cfg)
    r.load(scene)

    def view(x: float, z: float, rot: int, hor: int) -> tuple[np.ndarray, Annotations]:
        rgb, ids = r.render(x, z, rot, hor)
        return rgb, annotate(scene, ids, x, z, rot, hor, scene.camera_height)

    return write_world(
        scene_dir, scene.reachable, scene.agent_y, view, cfg, scene.to_json(), scene.types()
    )


class WorldStage:
    """Stage ``world``: generate the scene from its name and bake its views (see module doc)."""

    name = "world"
    outputs: tuple[str, ...] = (
        "graph.json",
        "grid.json",
        "visible_object_map_1.5.json",
        "optimal_action.json",
        "scene.json",
        "gt_boxes.json",
        "images.hdf5",
    )

    def __init__(
        self, cfg: WorldConfig, seed: int = 0, shift: str | None = None, room_scale: float = 1.0
    ) -> None:
        self.cfg = cfg
        self.seed = seed
        self.shift = shift
        self.room_scale = room_scale

    def prepare(self, root: Path, meta: dict[str, Any], scene_names: list[str]) -> dict[str, Any]:
        return {
            "generator": "cogrnav.scenes (procedural, ProcTHOR-derived placement)",
            "renderer": "cogrnav.render (moderngl, EGL)",
            "seed": self.seed,
            "shift": self.shift,
            **({"room_scale": self.room_scale} if self.room_scale != 1.0 else {}),
            "image_format": self.cfg.image_format,
        }

    def run_scene(self, scene_dir: Path, meta: dict[str, Any]) -> dict[str, Any]:
        from cogrnav.scenes import generate

        name = scene_dir.name
        split = next((s for s, names in meta["splits"].items() if name in names), None)
        shift = self.shift if split == "test" else None
        scene = generate(name, seed=self.seed, shift=shift, room_scale=self.room_scale)
        return bake_world_scene(scene, scene_dir, self.cfg)
