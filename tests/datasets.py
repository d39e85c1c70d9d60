"""A tiny, hand-made but format-complete offline dataset for tests (docs/dataset-format.md).

Independent of the bake: the graph, the visibility map and the optimal actions are computed here
by small, separate code (networkx for the shortest paths), so the reader's vectorised BFS and
transition table are checked against an independent implementation.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import networkx as nx
import numpy as np

from cogrnav.categories import ITHOR, make_object_id
from cogrnav.offline.images import encode
from cogrnav.scenes.model import Room, Scene, SceneObject, viewpoint_key

ROTATIONS = tuple(range(0, 360, 45))
HORIZONS = (0, 30)
IMAGE_SIZE = (64, 48)  # (width, height); deliberately not square to catch W/H mix-ups
G = 0.25


@dataclass
class TinyObject:
    type: str
    x: float
    z: float
    low: bool = False  # only visible when looking down (horizon 30)

    @property
    def object_id(self) -> str:
        return make_object_id(self.type, self.x, 0.5, self.z)


@dataclass
class TinyScene:
    name: str
    room_type: str
    split: str
    grid: list[tuple[float, float]]
    objects: list[TinyObject]
    visible: dict[str, list[str]] | None = None  # override of the visibility map
    extra: dict[str, Any] = field(default_factory=dict)


def rect_grid(
    nx_: int, nz: int, missing: tuple[tuple[int, int], ...] = ()
) -> list[tuple[float, float]]:
    return [(i * G, j * G) for i in range(nx_) for j in range(nz) if (i, j) not in missing]


def default_scenes() -> list[TinyScene]:
    """Five 4x3 rooms (one grid cell blocked), two room types, every split."""
    grid = rect_grid(4, 3, missing=((2, 1),))
    kitchen = [
        TinyObject("Fridge", 2.0, 0.25),
        TinyObject("Sink", -0.9, 0.5),
        TinyObject("Toaster", 0.5, 1.3, low=True),
        TinyObject("Microwave", 0.4, -1.2),
        TinyObject("Bowl", 1.0, -0.4, low=True),
    ]
    living = [
        TinyObject("Television", 0.4, 1.6),
        TinyObject("Laptop", 1.6, -0.6, low=True),
        TinyObject("RemoteControl", -0.6, -0.3, low=True),
        TinyObject("FloorLamp", -1.0, 1.0),
    ]
    shifted = [TinyObject(o.type, o.x + 0.1, o.z - 0.1, o.low) for o in kitchen]
    return [
        TinyScene("FloorPlan1", "Kitchen", "train", grid, kitchen),
        TinyScene("FloorPlan201", "LivingRoom", "train", grid, living),
        TinyScene("FloorPlan21", "Kitchen", "val", grid, shifted),
        TinyScene("FloorPlan26", "Kitchen", "test", grid, shifted[::-1]),
        TinyScene("FloorPlan226", "LivingRoom", "test", grid, living[1:]),
    ]


def corridor_scene() -> TinyScene:
    """Three points on a line; the Fridge is visible only from ``0.50|0.00|90|0``.

    Hand-checked distances: from ``0.00|0.00|0|0`` RotateRight x2 + MoveAhead x2 = 4;
    from ``0.00|0.00|0|30`` one more (LookUp) = 5; from ``0.50|0.00|270|0`` four rotations = 4.
    """
    grid = [(0.0, 0.0), (0.25, 0.0), (0.5, 0.0)]
    fridge = TinyObject("Fridge", 1.5, 0.0)
    return TinyScene(
        "FloorPlan2",
        "Kitchen",
        "train",
        grid,
        [fridge],
        visible={fridge.object_id: ["0.50|0.00|90|0"]},
    )


def build_graph(grid: list[tuple[float, float]]) -> nx.DiGraph:
    """Viewpoint graph by the dataset-format rules (no corner cutting on diagonals)."""
    cells = {(round(x / G), round(z / G)) for x, z in grid}
    g = nx.DiGraph()
    for i, j in sorted(cells):
        for r in ROTATIONS:
            for h in HORIZONS:
                g.add_node(viewpoint_key(i * G, j * G, r, h))
    for i, j in sorted(cells):
        for r in ROTATIONS:
            for h in HORIZONS:
                u = viewpoint_key(i * G, j * G, r, h)
                g.add_edge(u, viewpoint_key(i * G, j * G, (r - 45) % 360, h), action=1)
                g.add_edge(u, viewpoint_key(i * G, j * G, (r + 45) % 360, h), action=2)
                if h - 30 in HORIZONS:
                    g.add_edge(u, viewpoint_key(i * G, j * G, r, h - 30), action=3)
                if h + 30 in HORIZONS:
                    g.add_edge(u, viewpoint_key(i * G, j * G, r, h + 30), action=4)
                di, dj = round(math.sin(math.radians(r))), round(math.cos(math.radians(r)))
                ok = (i + di, j + dj) in cells
                if di and dj:
                    ok = ok and (i + di, j) in cells and (i, j + dj) in cells
                if ok:
                    g.add_edge(u, viewpoint_key((i + di) * G, (j + dj) * G, r, h), action=0)
    return g


def visibility(scene: TinyScene, keys: list[str]) -> dict[str, list[str]]:
    """objectId -> keys: within 1.5 m and inside the 90-degree horizontal field of view."""
    if scene.visible is not None:
        return scene.visible
    out: dict[str, list[str]] = {}
    for o in scene.objects:
        seen = []
        for k in keys:
            x, z, r, h = (float(v) for v in k.split("|"))
            dx, dz = o.x - x, o.z - z
            if math.hypot(dx, dz) > 1.5:
                continue
            ang = math.degrees(math.atan2(dx, dz)) % 360  # heading convention: 0 = +z, 90 = +x
            if min(abs(ang - r), 360 - abs(ang - r)) > 45:
                continue
            if o.low and h != 30:
                continue
            seen.append(k)
        if seen:
            out[o.object_id] = seen
    return out


def shortest_distances(g: nx.DiGraph, sources: list[str]) -> dict[str, int]:
    """Actions to reach any source, by networkx on the reversed graph (independent of the reader)."""
    if not sources:
        return {}
    rev = g.reverse(copy=True)
    rev.add_node("__src__")
    for s in sources:
        rev.add_edge("__src__", s)
    d = nx.single_source_shortest_path_length(rev, "__src__")
    return {k: v - 1 for k, v in d.items() if k != "__src__"}


def optimal_actions(g: nx.DiGraph, vis: dict[str, list[str]]) -> dict[str, dict[str, int]]:
    by_type: dict[str, list[str]] = {}
    for oid, ks in vis.items():
        by_type.setdefault(oid.split("|")[0], []).extend(ks)
    out: dict[str, dict[str, int]] = {k: {} for k in g.nodes}
    for t, srcs in by_type.items():
        d = shortest_distances(g, srcs)
        for k in g.nodes:
            if k not in d:
                continue
            if d[k] == 0:
                out[k][t] = 5
                continue
            for _, v, a in sorted(g.out_edges(k, data="action"), key=lambda e: e[2]):
                if d.get(v, -9) == d[k] - 1:
                    out[k][t] = int(a)
                    break
    return out


def write_scene(
    root: Path,
    sc: TinyScene,
    *,
    lineage: bool = False,
    features: bool = True,
    images: bool = True,
    seed: int = 0,
) -> None:
    d = root / sc.name
    d.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    g = build_graph(sc.grid)
    keys = sorted(g.nodes)
    vis = visibility(sc, keys)
    data = nx.node_link_data(g, edges="links")
    if lineage:
        for e in data["links"]:
            e.pop("action", None)
    (d / "graph.json").write_text(json.dumps(data))
    (d / "grid.json").write_text(json.dumps([{"x": x, "y": 0.9, "z": z} for x, z in sc.grid]))
    (d / "visible_object_map_1.5.json").write_text(json.dumps(vis))
    (d / "optimal_action.json").write_text(json.dumps(optimal_actions(g, vis)))
    cats = list(ITHOR.categories)
    W, H = IMAGE_SIZE
    visible_at: dict[str, list[str]] = {k: [] for k in keys}
    for oid, ks in vis.items():
        for k in ks:
            visible_at[k].append(oid)
    if not lineage:
        scene = Scene(
            name=sc.name, family="ithor", room_type=sc.room_type, split=sc.split, seed=seed,
            rooms=[Room("room", sc.room_type, -1.5, -1.5, 2.5, 2.0)],
            objects=[
                SceneObject(o.object_id, o.type, (o.x, 0.5, o.z), (0.3, 0.3, 0.3), on_floor=not o.low)
                for o in sc.objects
            ],
            reachable=list(sc.grid),
        )  # fmt: skip
        (d / "scene.json").write_text(json.dumps(scene.to_json()))
        gt = {k: [[oid, 10, 5, 30, 25, 400, 1.0] for oid in visible_at[k]] for k in keys}
        (d / "gt_boxes.json").write_text(json.dumps(gt))
        (d / ".stages").mkdir(exist_ok=True)
        (d / ".stages" / "world.done").write_text("")
    if images:
        with h5py.File(d / "images.hdf5", "w") as f:
            f.attrs.update({"format": "png", "width": W, "height": H})
            for n, k in enumerate(keys):
                img = np.zeros((H, W, 3), np.uint8)
                img[..., 0] = n % 256
                img[: H // 2, :, 1] = 200
                f.create_dataset(k, data=encode(img, "png"))
    if features:
        with h5py.File(d / "resnet18_featuremap.hdf5", "w") as f:
            for k in keys:
                f.create_dataset(
                    k, data=rng.random((1, 512, 7, 7), dtype=np.float32).astype(np.float16)
                )
        with h5py.File(d / "detr_features_22cls.hdf5", "w") as f:
            for k in keys:
                labels, scores, boxes = [], [], []
                for oid in visible_at[k]:
                    c = cats.index(oid.split("|")[0])
                    # A strong detection and a weaker duplicate: the reader must keep the strong one.
                    labels += [c, c]
                    scores += [0.9, 0.4]
                    boxes += [[6.4, 4.8, 32.0, 24.0], [0.0, 0.0, 64.0, 48.0]]
                labels.append(int(rng.integers(len(cats))))  # one weak false positive per view
                scores.append(0.05)
                boxes.append([0.0, 0.0, 1.0, 1.0])
                grp = f.create_group(k)
                K = len(labels)
                grp.create_dataset(
                    "features", data=rng.standard_normal((K, 256)).astype(np.float16)
                )
                grp.create_dataset("scores", data=np.asarray(scores, np.float32))
                grp.create_dataset("labels", data=np.asarray(labels, np.int64))
                grp.create_dataset("bboxes", data=np.asarray(boxes, np.float32))
        if not lineage:
            (d / ".stages" / "resnet18.done").write_text("")
            (d / ".stages" / "detr.done").write_text("")


def write_dataset(
    root: str | Path,
    scenes: list[TinyScene] | None = None,
    *,
    lineage: bool = False,
    features: bool = True,
    images: bool = True,
    seed: int = 0,
) -> Path:
    """Write the tiny dataset under ``root`` and return ``root``.

    ``lineage=True`` mimics the lineage's real AI2-Thor offline data: no dataset.json, no
    scene.json/gt_boxes.json, and graph edges without the ``action`` attribute.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    scenes = default_scenes() if scenes is None else scenes
    for n, sc in enumerate(scenes):
        write_scene(root, sc, lineage=lineage, features=features, images=images, seed=seed + n)
    if not lineage:
        splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
        for sc in scenes:
            splits[sc.split].append(sc.name)
        meta = {
            "format": "cogrnav-offline/1", "family": "ithor", "generator": "tests", "seed": seed,
            "preset": "tiny", "image_size": list(IMAGE_SIZE), "fov": 90, "camera_height": 1.5,
            "visibility_distance": 1.5, "visibility_min_pixels": 1,
            "targets": list(ITHOR.targets), "categories": list(ITHOR.categories), "splits": splits,
            "scene_room_types": {sc.name: sc.room_type for sc in scenes},
            "stages": {"world": {}, "resnet18": {}, "detr": {}}, "created": "2026-12-12T00:00:00Z",
        }  # fmt: skip
        (root / "dataset.json").write_text(json.dumps(meta, indent=1))
    return root
