"""Read the offline scene dataset (docs/dataset-format.md) into dense per-scene arrays.

Every consumer (env, trainer, evaluator, figures) goes through :class:`OfflineDataset`; it opens
both our baked format (``dataset.json`` at the root) and a folder of the lineage's real AI2-Thor
offline data (same per-scene file names, no ``dataset.json``/``scene.json``; splits then come from
the scene names and the family is inferred from them).

Viewpoints of a scene are indexed 0..V-1 in sorted key order; all arrays below use that index.
"""

from __future__ import annotations

import difflib
import json
import re
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cogrnav.categories import (
    FAMILIES,
    ITHOR,
    Family,
    ithor_room_of,
    ithor_split_of,
    object_type,
    robothor_split_of,
)
from cogrnav.offline import images as _images
from cogrnav.offline.actions import (
    LOOK_DOWN,
    LOOK_UP,
    NUM_MOVES,
    ROTATE_LEFT,
    ROTATE_RIGHT,
    ROTATION_STEP,
    expected_target,
    infer_action,
)
from cogrnav.offline.errors import DatasetError
from cogrnav.scenes.model import Scene, parse_viewpoint_key

DATASET_JSON = "dataset.json"
GRAPH = "graph.json"
GRID = "grid.json"
VISIBLE = "visible_object_map_1.5.json"
VISIBLE_LEGACY = "visible_object_map.json"  # SAVN-era name, accepted when the 1.5 m map is absent
METADATA = "metadata.json"  # SAVN's raw per-view AI2-THOR metadata, the last visibility fallback
# Where a lineage scene's visibility may come from, in order of preference.
VISIBILITY_FILES = (VISIBLE, VISIBLE_LEGACY, METADATA)
OPTIMAL = "optimal_action.json"
SCENE_JSON = "scene.json"
GT_BOXES = "gt_boxes.json"
IMAGES = "images.hdf5"
RESNET = "resnet18_featuremap.hdf5"
DETR = "detr_features_22cls.hdf5"
FORMAT = "cogrnav-offline/1"
DEFAULT_IMAGE_SIZE = (300, 300)  # (width, height) of the lineage's AI2-Thor offline images
FEATURE_DIM = 256  # DETR decoder feature width
# Shapes of one view's ResNet map (ours store (1, 512, 7, 7); the lineage's may drop the batch).
RESNET_SHAPES: tuple[tuple[int, ...], ...] = ((1, 512, 7, 7), (512, 7, 7))


def rebake_hint(
    root: Path | str, scene: str, stage: str | None = None, lineage: bool = False
) -> str:
    """The fix we print for a broken scene file.

    The bake resumes per stage (it skips a scene whose ``.stages/{stage}.done`` exists), so the
    marker must go before re-running: the stage's marker for a perception file, the whole
    ``.stages`` folder (every stage) for a world file.
    """
    cmd = f"re-run `cogrnav bake --out {root} --scenes {scene}`"
    if lineage:
        if stage == "resnet18":
            return (
                f"{root} is the lineage's AI2-Thor offline data (no dataset.json): derive the "
                f"ResNet-18 maps from its images.hdf5 with `cogrnav bake --source lineage --from "
                f"{root} --out NEW_DIR --resnet-weights FILE` (the originals are not touched; see "
                "docs/real-data.md)"
            )
        if stage == "detr":
            return (
                f"{root} is the lineage's AI2-Thor offline data (no dataset.json): the DETR "
                f"detections come with the VTNet/HOZ/DOA release (Scene_Data); copy its {DETR} "
                f"into {Path(root) / scene}, or into a copy made with `cogrnav bake --source lineage "
                f"--from {root} --out NEW_DIR` (see docs/real-data.md)"
            )
        return (
            f"{root} is the lineage's AI2-Thor offline data (no dataset.json): restore {scene} from "
            f"the original download, or bake it with `cogrnav bake --source ai2thor --out DIR --scenes {scene}`"
        )
    marker = Path(root) / scene / ".stages"
    if not marker.exists():
        return cmd
    if stage and stage != "world":
        return f"delete {marker / (stage + '.done')} and {cmd}"
    return f"delete {marker} and {cmd}"


# The VTNet/HOZ/DOA release's detr_features_22cls.hdf5 stores one (K, 264) float array per view
# instead of our group: columns 0-255 the DETR decoder feature, 256 the score, 257 the label
# (1 + index into the 22 categories; 0 and 23 are padding rows), 258-259 unused, 260-263 the box
# in pixels of the 300 x 300 image (VTNet divides it by 300).
PACKED_SCORE, PACKED_LABEL, PACKED_BOX = 256, 257, 260
PACKED_MIN_WIDTH = PACKED_BOX + 4


def unpack_rows(arr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(labels, scores, features, bboxes)`` of one view's packed VTNet rows; labels become
    0-based category indices (padding rows get -1 or C and are ignored by the readers)."""
    a = np.asarray(arr, dtype=np.float32)
    lab = np.rint(a[:, PACKED_LABEL]).astype(np.int64) - 1
    return (
        lab,
        a[:, PACKED_SCORE].copy(),
        a[:, :FEATURE_DIM].astype(np.float16),
        a[:, PACKED_BOX : PACKED_BOX + 4].copy(),
    )


@dataclass(frozen=True)
class Slots:
    """Per-class best detection of every viewpoint (the lineage's ``22cls`` layout).

    Slot ``c`` holds the highest-scoring detection whose label is category ``c``; empty slots are
    zeros with ``mask`` False.
    """

    features: np.ndarray  # (V, C, 256) float16  DETR decoder feature
    boxes: np.ndarray  # (V, C, 4) float32  xyxy divided by the image width / height, in [0, 1]
    scores: np.ndarray  # (V, C) float32
    mask: np.ndarray  # (V, C) bool  True = the slot holds a detection


def _load_json(path: Path, scene: str, root: Path, lineage: bool = False) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(
            scene, path.name, "", f"file missing; {rebake_hint(root, scene, lineage=lineage)}"
        ) from None
    except json.JSONDecodeError as e:
        raise DatasetError(
            scene,
            path.name,
            f"line {e.lineno}",
            f"malformed JSON ({e.msg}); {rebake_hint(root, scene, lineage=lineage)}",
        ) from None
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(
            scene,
            path.name,
            "",
            f"cannot be read ({getattr(e, 'strerror', None) or e}); check its permissions, or "
            f"{rebake_hint(root, scene, lineage=lineage)}",
        ) from None


def visible_map_from_metadata(meta: Any) -> dict[str, list[str]]:
    """objectId -> [viewpoint key, ...] from SAVN's ``metadata.json`` (viewpoint key -> the raw
    AI2-THOR event metadata, whose ``objects[i].visible`` is AI2-THOR's own visibility flag)."""
    out: dict[str, list[str]] = {}
    if not isinstance(meta, dict):
        return out
    for key, md in meta.items():
        for o in (md or {}).get("objects", []) if isinstance(md, dict) else []:
            if isinstance(o, dict) and o.get("visible") and "objectId" in o:
                out.setdefault(str(o["objectId"]), []).append(str(key))
    return out


def parse_graph(data: Any) -> tuple[list[str], list[tuple[str, str, int | None]]]:
    """Nodes and ``(source, target, action or None)`` edges of a node-link graph.json.

    Parsed by hand instead of ``networkx.node_link_graph`` so that both the ``"links"`` (old
    networkx, the lineage) and ``"edges"`` spellings load, and edges without ``action`` survive.
    """
    if not isinstance(data, dict) or "nodes" not in data:
        raise ValueError("not a node-link graph (no 'nodes')")
    nodes = [str(n["id"]) for n in data["nodes"]]
    links = data.get("links", data.get("edges")) or []
    edges: list[tuple[str, str, int | None]] = []
    for e in links:
        a = e.get("action")
        edges.append((str(e["source"]), str(e["target"]), None if a is None else int(a)))
    return nodes, edges


def rotation_step_of(keys: list[str]) -> int:
    """Smallest heading difference among the keys (45 for our data, 90 for SAVN-era data)."""
    rots = sorted({parse_viewpoint_key(k)[2] % 360 for k in keys})
    if len(rots) < 2:
        return ROTATION_STEP
    diffs = [b - a for a, b in zip(rots, rots[1:], strict=False)] + [360 - rots[-1] + rots[0]]
    return min(d for d in diffs if d > 0)


def bfs_distance(transitions: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Fewest moves from each view into ``goal``: multi-source BFS on the reversed transition
    graph, vectorised over views per level.

    ``transitions`` (V, 5) next view per move; ``goal`` (V,) or (V, K) bool (K goal sets at
    once). Returns int32 of ``goal``'s shape, 0 on the goal, -1 where unreachable."""
    dist = np.full(goal.shape, -1, dtype=np.int32)
    frontier = goal.copy()
    dist[frontier] = 0
    level = 0
    while frontier.any():
        level += 1
        # u joins the next level if one of its moves lands in the current frontier: (V, 5[, K]).
        frontier = frontier[transitions].any(axis=1) & (dist < 0)
        dist[frontier] = level
    return dist


class OfflineScene:
    """One scene folder as dense arrays indexed by viewpoint (see module docstring).

    Cheap parts (graph, visibility) load in the constructor; features load on first use and stay
    cached on this object (the dataset's LRU decides how many scenes stay in memory).
    """

    def __init__(
        self,
        path: Path,
        family: Family,
        meta: dict[str, Any],
        room_type: str,
        lineage: bool = False,
    ) -> None:
        self.path = Path(path)
        self.name = self.path.name
        self.family = family
        self.meta = meta
        self.room_type = room_type
        self.lineage = lineage
        root = self.path.parent
        try:
            nodes, edges = parse_graph(_load_json(self.path / GRAPH, self.name, root, lineage))
        except (ValueError, KeyError, TypeError) as e:
            raise DatasetError(
                self.name,
                GRAPH,
                "",
                f"not a node-link graph ({e}); {rebake_hint(root, self.name, lineage=lineage)}",
            ) from None
        self.keys: list[str] = sorted(set(nodes))
        self.index: dict[str, int] = {k: i for i, k in enumerate(self.keys)}
        self.rotation_step = rotation_step_of(self.keys) if lineage else ROTATION_STEP
        self.transitions = self._build_transitions(edges)  # (V, 5) int32
        vis_path = self.path / VISIBLE
        if lineage and not vis_path.exists():
            vis_path = next(
                (self.path / f for f in VISIBILITY_FILES if (self.path / f).exists()), vis_path
            )
        self.visibility_file = vis_path.name
        vis = _load_json(vis_path, self.name, root, lineage)
        if vis_path.name == METADATA:
            vis = visible_map_from_metadata(vis)
        if not isinstance(vis, dict):
            raise DatasetError(
                self.name, vis_path.name, "",
                f"expected an object {{objectId: [viewpoint key, ...]}}; {rebake_hint(root, self.name, lineage=lineage)}",
            )  # fmt: skip
        self.visible_objects: dict[str, list[str]] = {str(k): list(v) for k, v in vis.items()}
        self.visible_targets = self._build_visible()  # (V, T) bool
        self._distance: dict[int, np.ndarray] = {}
        # Free-form per-scene cache for derived task tables (e.g. valid start views per target).
        self.task_cache: dict[Any, Any] = {}
        self._resnet: np.ndarray | None = None
        self._detections: dict[float, Slots] = {}

    # -- graph -------------------------------------------------------------------------------
    def _build_transitions(self, edges: list[tuple[str, str, int | None]]) -> np.ndarray:
        V = len(self.keys)
        trans = np.tile(np.arange(V, dtype=np.int32)[:, None], (1, NUM_MOVES))  # fail -> self
        for u, v, a in edges:
            if u not in self.index or v not in self.index:
                continue
            if a is None:
                # The lineage's graph.json has no action attribute: infer it from the two keys;
                # edges no single action explains (e.g. backwards moves) are not transitions.
                a = infer_action(u, v, self.rotation_step)
                if a is None:
                    continue
            if 0 <= a < NUM_MOVES:
                trans[self.index[u], a] = self.index[v]
        if self.lineage:
            # Rotations and looks always succeed in AI2-THOR; the lineage's graphs sometimes only
            # store moves, so fill the ones whose target viewpoint exists.
            for k, i in self.index.items():
                for a in (ROTATE_LEFT, ROTATE_RIGHT, LOOK_UP, LOOK_DOWN):
                    if trans[i, a] == i:
                        j = self.index.get(expected_target(k, a, self.rotation_step))
                        if j is not None:
                            trans[i, a] = j
        return trans

    def _build_visible(self) -> np.ndarray:
        return self.visible_types(self.family.targets)

    def visible_types(self, types: Sequence[str]) -> np.ndarray:
        """(V, K) bool: an instance of ``types[k]`` is visible from view ``v`` (within the
        visibility distance, ``visible_object_map``)."""
        out = np.zeros((len(self.keys), len(types)), dtype=bool)
        col = {t: i for i, t in enumerate(types)}
        for obj_id, keys in self.visible_objects.items():
            c = col.get(object_type(obj_id))
            if c is None:
                continue
            rows = [self.index[k] for k in keys if k in self.index]
            out[rows, c] = True
        return out

    @property
    def num_views(self) -> int:
        return len(self.keys)

    def distance(self, target: int) -> np.ndarray:
        """(V,) int32: fewest actions from each view to a view where target ``target`` (index
        into ``family.targets``) is visible, not counting Done; -1 when unreachable.

        Multi-source BFS on the reversed transition graph, vectorised over views per BFS level.
        """
        if target not in self._distance:
            self._distance[target] = bfs_distance(self.transitions, self.visible_targets[:, target])
        return self._distance[target]

    def distances(self) -> np.ndarray:
        """(V, T) int32: :meth:`distance` for every target."""
        T = len(self.family.targets)
        return (
            np.stack([self.distance(t) for t in range(T)], axis=1)
            if T
            else np.zeros((len(self.keys), 0), np.int32)
        )

    def targets_present(self) -> list[int]:
        """Target indices visible from at least one view of this scene."""
        return [int(t) for t in np.flatnonzero(self.visible_targets.any(axis=0))]

    @cached_property
    def horizons(self) -> np.ndarray:
        """(V,) int32 camera horizon of every view."""
        return np.array([parse_viewpoint_key(k)[3] for k in self.keys], dtype=np.int32)

    def view_pose(self, i: int) -> tuple[float, float, int, int]:
        """(x, z, rotation, horizon) of view ``i``."""
        return parse_viewpoint_key(self.keys[i])

    # -- features ----------------------------------------------------------------------------
    def _h5(self, fname: str) -> h5py.File:
        p = self.path / fname
        if not p.exists():
            stage = {RESNET: "resnet18", DETR: "detr", IMAGES: "world"}.get(fname)
            hint = rebake_hint(self.path.parent, self.name, stage, self.lineage)
            if self.meta.get("generator") == "lineage":  # derived by `bake --source lineage`
                src, root = self.meta.get("source", "SRC"), self.path.parent
                again = f"`cogrnav bake --source lineage --from {src} --out {root}"
                hint = (
                    f"this dataset was derived from the lineage's release {src}; "
                    + (
                        f"re-run {again} --resnet-weights FILE` to compute it from images.hdf5"
                        if stage == "resnet18"
                        else f"copy the release's {DETR} into its scene folders and re-run {again}`, "
                        f"or run a trained detector: `cogrnav detector export --data {root} "
                        "--weights DETR_DIR`"
                    )
                    + " (docs/real-data.md)"
                )
            raise DatasetError(self.name, fname, "", f"file missing; {hint}")
        try:
            return h5py.File(p, "r")
        except OSError as e:
            stage = {RESNET: "resnet18", DETR: "detr", IMAGES: "world"}.get(fname)
            raise DatasetError(
                self.name,
                fname,
                "",
                f"not a readable HDF5 file ({e}); "
                f"{rebake_hint(self.path.parent, self.name, stage, self.lineage)}",
            ) from None

    def _bad_feature(self, fname: str, key: str, what: str) -> DatasetError:
        stage = {RESNET: "resnet18", DETR: "detr"}.get(fname)
        return DatasetError(
            self.name,
            fname,
            key,
            f"{what}; {rebake_hint(self.path.parent, self.name, stage, self.lineage)}",
        )

    def resnet(self) -> np.ndarray:
        """(V, 512, 7, 7) float16 ResNet-18 feature maps (loaded once, then cached)."""
        if self._resnet is None:
            out = np.empty((len(self.keys), 512, 7, 7), dtype=np.float16)
            with self._h5(RESNET) as f:
                for i, k in enumerate(self.keys):
                    if k not in f:
                        raise DatasetError(
                            self.name, RESNET, k,
                            f"no feature map for this view; {rebake_hint(self.path.parent, self.name, 'resnet18', self.lineage)}",
                        )  # fmt: skip
                    d = f[k]
                    shape = tuple(getattr(d, "shape", ()))
                    if shape not in RESNET_SHAPES:
                        raise self._bad_feature(
                            RESNET, k,
                            f"feature map has shape {shape}, expected (1, 512, 7, 7) channels-first"
                            + (" (this one is channels-last)" if shape[-1:] == (512,) else ""),
                        )  # fmt: skip
                    out[i] = np.asarray(d[()]).reshape(512, 7, 7)
            bad = ~np.isfinite(out).all(axis=(1, 2, 3))
            if bad.any():
                first = self.keys[int(np.flatnonzero(bad)[0])]
                raise self._bad_feature(
                    RESNET, first, f"{int(bad.sum())} of {len(self.keys)} feature maps hold NaN/inf"
                )
            self._resnet = out
        return self._resnet

    def drop_feature_cache(self) -> None:
        """Forget the cached ResNet maps and detection slots (a resident store holds a copy)."""
        self._resnet = None
        self._detections = {}

    def detections(self, min_score: float = 0.0) -> Slots:
        """Per-class best detections (see :class:`Slots`); rows scoring below ``min_score`` are
        dropped first. Labels outside ``family.categories`` are ignored."""
        if min_score in self._detections:
            return self._detections[min_score]
        V, C = len(self.keys), len(self.family.categories)
        W, H = (self.meta.get("image_size") or DEFAULT_IMAGE_SIZE)[:2]
        scale = np.array([W, H, W, H], dtype=np.float32)
        feats = np.zeros((V, C, FEATURE_DIM), dtype=np.float16)
        boxes = np.zeros((V, C, 4), dtype=np.float32)
        scores = np.zeros((V, C), dtype=np.float32)
        mask = np.zeros((V, C), dtype=bool)
        with self._h5(DETR) as f:
            for i, k in enumerate(self.keys):
                if k not in f:
                    raise DatasetError(
                        self.name, DETR, k,
                        f"no detections for this view; {rebake_hint(self.path.parent, self.name, 'detr', self.lineage)}",
                    )  # fmt: skip
                lab, sc, fv, bb = self._detection_rows(f[k], k)
                if lab.size == 0:
                    continue
                keep = (lab >= 0) & (lab < C) & (sc >= min_score)
                if not keep.any():
                    continue
                rows = np.flatnonzero(keep)
                # Best row per label: sort by (label, -score) and take each label's first row.
                order = rows[np.lexsort((-sc[rows], lab[rows]))]
                labs, first = np.unique(lab[order], return_index=True)
                best = order[first]
                if fv.ndim != 2 or fv.shape[1] != FEATURE_DIM or fv.shape[0] != lab.size:
                    raise self._bad_feature(
                        DETR, f"{k}/features",
                        f"shape {fv.shape}, expected ({lab.size}, {FEATURE_DIM}) (one row per label)",
                    )  # fmt: skip
                if not (np.isfinite(fv[best]).all() and np.isfinite(sc[best]).all()):
                    raise self._bad_feature(DETR, f"{k}/features", "detections hold NaN/inf")
                feats[i, labs] = fv[best]
                boxes[i, labs] = bb[best] / scale
                scores[i, labs] = sc[best]
                mask[i, labs] = True
        np.clip(boxes, 0.0, 1.0, out=boxes)
        slots = Slots(feats, boxes, scores, mask)
        self._detections[min_score] = slots
        return slots

    def _detection_rows(
        self, entry: Any, key: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(labels, scores, features, bboxes)`` of one view's detections, from either layout:
        ours (a group with ``labels``/``scores``/``features``/``bboxes``, labels index
        ``categories``) or the VTNet/HOZ/DOA release's packed rows (see :func:`unpack_rows`)."""
        if isinstance(entry, h5py.Dataset):
            arr = np.asarray(entry[()])
            if arr.ndim != 2 or arr.shape[1] < PACKED_MIN_WIDTH:
                raise self._bad_feature(
                    DETR, key,
                    f"packed detection rows have shape {arr.shape}, expected (K, >= {PACKED_MIN_WIDTH}) "
                    "(VTNet layout: 256 features, score, label, 2 unused, 4 box)",
                )  # fmt: skip
            return unpack_rows(arr)
        lab = np.asarray(entry["labels"][()]).astype(np.int64).reshape(-1)
        sc = np.asarray(entry["scores"][()], dtype=np.float32).reshape(-1)
        fv = np.asarray(entry["features"][()])
        bb = np.asarray(entry["bboxes"][()], dtype=np.float32)
        return lab, sc, fv, bb

    def has_file(self, fname: str) -> bool:
        return (self.path / fname).exists()

    def image(self, key: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB of one view from images.hdf5 (encoded bytes, or the lineage's raw
        arrays)."""
        with self._h5(IMAGES) as f:
            if key not in f:
                raise DatasetError(self.name, IMAGES, key, "no image for this view")
            data = np.asarray(f[key][()])
        if data.ndim == 3:
            return data.astype(np.uint8)
        return _images.decode(data)

    # -- optional JSON files -----------------------------------------------------------------
    @cached_property
    def gt_boxes(self) -> dict[str, list[list[Any]]] | None:
        """gt_boxes.json (ours): key -> [[objectId, x0, y0, x1, y1, pixels, distance], ...]."""
        p = self.path / GT_BOXES
        return _load_json(p, self.name, self.path.parent, self.lineage) if p.exists() else None

    @cached_property
    def optimal_action(self) -> dict[str, dict[str, int]] | None:
        """optimal_action.json: key -> target type -> action index, when present."""
        p = self.path / OPTIMAL
        return _load_json(p, self.name, self.path.parent, self.lineage) if p.exists() else None

    @cached_property
    def grid(self) -> list[dict[str, float]]:
        """grid.json: reachable points ``{x, y, z}``."""
        return list(_load_json(self.path / GRID, self.name, self.path.parent, self.lineage))

    def scene_model(self) -> Scene | None:
        """scene.json (ours) as a :class:`cogrnav.scenes.model.Scene`, None when absent."""
        p = self.path / SCENE_JSON
        return (
            Scene.from_json(_load_json(p, self.name, self.path.parent, self.lineage))
            if p.exists()
            else None
        )

    def __repr__(self) -> str:
        return f"OfflineScene({self.name!r}, views={len(self.keys)}, room={self.room_type})"


def is_safe_scene_name(name: Any) -> bool:
    """A scene name is one plain folder name: it cannot leave the dataset root (``../x``,
    ``/abs``, ``a/b``, ``.``, ``..``)."""
    return (
        isinstance(name, str)
        and name not in ("", ".", "..")
        and "/" not in name
        and "\\" not in name
        and "\0" not in name
        and not Path(name).is_absolute()
    )


def _room_type_from_name(scene: str) -> str:
    if re.fullmatch(r"FloorPlan\d+", scene):
        return ithor_room_of(scene)[0]
    return "Apartment"


def _split_from_name(scene: str) -> str | None:
    try:
        if scene.startswith("FloorPlan"):
            return ithor_split_of(ithor_room_of(scene)[1])
        return robothor_split_of(scene)
    except ValueError:
        return None


def image_size_of(path: Path) -> list[int] | None:
    """[width, height] of a scene's images.hdf5 (its attrs, else its first image); None when it
    holds no image or cannot be read."""
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("width") and f.attrs.get("height"):
                return [int(f.attrs["width"]), int(f.attrs["height"])]
            for k in f:
                a = np.asarray(f[k][()])
                img = a if a.ndim == 3 else _images.decode(a)
                return [int(img.shape[1]), int(img.shape[0])]
    except (OSError, ValueError):
        return None
    return None


def lineage_meta(root: Path) -> dict[str, Any]:
    """A dataset.json for a folder of the lineage's real offline data, from its scene names (and
    the image size from the first images.hdf5, 300 x 300 when none has one)."""
    scenes = sorted(p.name for p in root.iterdir() if p.is_dir() and (p / GRAPH).exists())
    size = next(
        (
            sz
            for s in scenes
            if (root / s / IMAGES).exists() and (sz := image_size_of(root / s / IMAGES))
        ),
        None,
    )
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for s in scenes:
        sp = _split_from_name(s)
        if sp is not None:
            splits[sp].append(s)
    family = ITHOR if all(s.startswith("FloorPlan") for s in scenes) else FAMILIES["robothor"]
    return {
        "format": "ai2thor-offline (lineage)",
        "family": family.name,
        "generator": "ai2thor",
        "image_size": size or list(DEFAULT_IMAGE_SIZE),
        "visibility_distance": 1.5,
        "targets": list(family.targets),
        "categories": list(family.categories),
        "splits": splits,
        "scene_room_types": {s: _room_type_from_name(s) for s in scenes},
    }


class OfflineDataset:
    """A dataset root. ``scene(name)`` objects are LRU-cached (``cache_size`` scenes, each with
    whatever features were loaded), so the paper preset need not hold every scene in RAM."""

    def __init__(self, root: str | Path, cache_size: int = 8, strict: bool = True) -> None:
        """Open ``root``. With ``strict`` (every consumer but the validator, which reports these
        itself) an unknown ``format`` version, an unknown ``family`` or a scene name that leaves
        the root raise :class:`DatasetError` here."""
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(
                "",
                str(self.root),
                "",
                "dataset root is not a folder; bake one with `cogrnav bake --out ROOT`",
            )
        p = self.root / DATASET_JSON
        self.lineage = not p.exists()
        if self.lineage:
            self.meta: dict[str, Any] = lineage_meta(self.root)
            if strict and not self.meta["scene_room_types"]:  # no folder with a graph.json
                # Neither ours nor the lineage's: without this an empty or mistyped folder was
                # taken for lineage data and every later error blamed a "missing scene".
                raise DatasetError(
                    "",
                    str(self.root),
                    "",
                    f"not a dataset: no {DATASET_JSON} and no scene folders with a {GRAPH} "
                    "(the lineage's layout); bake one with `cogrnav bake --out "
                    f"{self.root}`, or pass the folder that holds the scenes",
                )
        else:
            try:
                self.meta = json.loads(p.read_text())
            except json.JSONDecodeError as e:
                raise DatasetError(
                    "",
                    DATASET_JSON,
                    f"line {e.lineno}",
                    f"malformed JSON ({e.msg}); re-run `cogrnav bake --out {self.root}`",
                ) from None
            except (OSError, UnicodeDecodeError) as e:
                raise DatasetError(
                    "",
                    DATASET_JSON,
                    "",
                    f"cannot be read ({getattr(e, 'strerror', None) or e}); check its permissions",
                ) from None
            if not isinstance(self.meta, dict):
                raise DatasetError(
                    "",
                    DATASET_JSON,
                    "",
                    f"expected a JSON object, found {type(self.meta).__name__}; "
                    f"re-run `cogrnav bake --out {self.root}`",
                )
            if strict:
                self._check_meta()
        self.cache_size = max(1, int(cache_size))
        self._cache: OrderedDict[str, OfflineScene] = OrderedDict()

    def _check_meta(self) -> None:
        """The dataset.json fields every reader relies on: format version, family, scene names."""
        fmt = self.meta.get("format", FORMAT)  # absent in hand-written test metas: assume ours
        if fmt != FORMAT:
            raise DatasetError(
                "",
                DATASET_JSON,
                "format",
                f"unknown format version {fmt!r}; this cogrnav reads {FORMAT!r}. Re-bake it with "
                f"`cogrnav bake --out NEW_DIR`, or use the cogrnav version that wrote it",
            )
        fam = self.meta.get("family", "ithor")
        if fam not in FAMILIES:
            raise DatasetError(
                "",
                DATASET_JSON,
                "family",
                f"unknown dataset family {fam!r}; expected one of {sorted(FAMILIES)} "
                f"(fix the field or re-bake with `cogrnav bake --family ...`)",
            )
        splits = self.meta.get("splits", {})
        if not isinstance(splits, dict) or not all(isinstance(v, list) for v in splits.values()):
            raise DatasetError(
                "", DATASET_JSON, "splits", "expected {split: [scene, ...]}; re-run the bake"
            )
        for split, names in splits.items():
            for n in names:
                if not is_safe_scene_name(n):
                    raise DatasetError(
                        "",
                        DATASET_JSON,
                        f"splits.{split}",
                        f"scene name {n!r} is not a plain folder name inside the dataset root "
                        f"(no '/', '\\', '..' or absolute paths); fix dataset.json",
                    )

    @cached_property
    def family(self) -> Family:
        """The family named by dataset.json ``family`` (ithor when absent; an unknown name is a
        :class:`DatasetError`, never a silent iTHOR); when dataset.json lists
        ``targets``/``categories`` those win, so a dataset may use a subset or reorder."""
        fam = str(self.meta.get("family", "ithor"))
        if fam not in FAMILIES:
            raise DatasetError(
                "",
                DATASET_JSON,
                "family",
                f"unknown dataset family {fam!r}; expected one of {sorted(FAMILIES)}",
            )
        base = FAMILIES[fam]
        targets = tuple(self.meta.get("targets") or base.targets)
        categories = tuple(self.meta.get("categories") or base.categories)
        if (targets, categories) == (base.targets, base.categories):
            return base
        return Family(base.name, targets, categories)

    def split(self, name: str) -> list[str]:
        """Scene names of a split (``train``, ``val``, ``test``)."""
        splits = self.meta.get("splits", {})
        if name not in splits:
            raise DatasetError(
                "",
                DATASET_JSON,
                f"splits.{name}",
                f"no split {name!r}; the dataset has {sorted(splits)}",
            )
        return list(splits[name])

    @property
    def scenes(self) -> list[str]:
        """Every scene of every split, in split order."""
        out: list[str] = []
        for names in self.meta.get("splits", {}).values():
            out += [n for n in names if n not in out]
        return out

    def room_type(self, scene: str) -> str:
        rt = self.meta.get("scene_room_types", {}).get(scene)
        return str(rt) if rt else _room_type_from_name(scene)

    def scene(self, name: str) -> OfflineScene:
        """The scene ``name`` (LRU-cached)."""
        if name in self._cache:
            self._cache.move_to_end(name)
            return self._cache[name]
        if not is_safe_scene_name(name):
            raise DatasetError(
                str(name),
                "",
                "",
                f"not a scene name: scenes are plain folders inside {self.root} (no '/', '\\', "
                f"'..' or absolute paths)",
            )
        path = self.root / name
        known = self.scenes
        if not path.is_dir() and known and name not in known:
            # a typo: re-baking a name the dataset never had would not help
            near = difflib.get_close_matches(name, known, n=3)
            raise DatasetError(
                name,
                "",
                "",
                f"not a scene of the dataset {self.root} ({len(known)} scenes in "
                f"{DATASET_JSON}: {', '.join(known[:4])}{', ...' if len(known) > 4 else ''})"
                + (f"; did you mean {' or '.join(near)}?" if near else ""),
            )
        if not path.is_dir():
            raise DatasetError(
                name,
                "",
                "",
                f"scene folder missing under {self.root}; {rebake_hint(self.root, name, lineage=self.lineage)}",
            )
        sc = OfflineScene(path, self.family, self.meta, self.room_type(name), lineage=self.lineage)
        self._cache[name] = sc
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return sc

    def __repr__(self) -> str:
        return f"OfflineDataset({str(self.root)!r}, family={self.family.name}, scenes={len(self.scenes)})"


__all__ = ["DatasetError", "OfflineDataset", "OfflineScene", "Slots", "parse_graph", "rebake_hint"]
