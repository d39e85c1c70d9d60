"""More training rooms for the detector: random views of the lineage's other training rooms.

A navigation dataset such as ``quick`` holds few training rooms (2 per room type) but every
view of each. A detector trained on them learns those rooms: on run 3 of docs/perception.md the
mAP on its own training rooms was 0.47 against 0.28 on unseen ones. The embedded world can
render any room of the lineage's training split in seconds, so the detector can instead see a
few hundred random views of each of many training rooms (``DetrTrainConfig.rooms_per_type``,
``room_views``), at the same number of views and the same cost per step. Val and test rooms are
never rendered here: the rooms are taken from the training split only, and a room that is in
the dataset's val or test split is refused.

Layout (``ROOT/detector_rooms/NAME/``, read by :class:`cogrnav.perception.data.SceneImages`):
``images.hdf5`` (the sampled views, encoded as the world stage encodes them) and
``gt_boxes.json`` (the world stage's rows), plus ``views.json`` (what made them, for reuse).
A room is rendered with the dataset's generator seed, image size, field of view and room
scale, so its views are exactly the views the world stage would have baked.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import numpy as np

from cogrnav.categories import (
    DEFAULT_SPLIT_SCHEME,
    ROOM_OFFSETS,
    ithor_scene_names,
    ithor_split_of,
    robothor_scene_names,
)
from cogrnav.errors import DataError

ROOMS_DIR = "detector_rooms"
"""Folder under the dataset root that holds the rendered detector rooms."""
VIEWS_FILE = "views.json"


def detector_room_names(meta: dict[str, Any], per_type: int) -> list[str]:
    """The dataset's training scenes plus the first ``per_type`` training rooms of each room type
    of the lineage split (the apartments are one type), in that order, without repeats.

    Raises DataError when a chosen room is in the dataset's val or test split (it never is under
    the dataset's own split scheme; the check guards against a hand-edited dataset.json)."""
    if per_type < 1:
        raise ValueError(f"rooms_per_type={per_type}: must be >= 1")
    family = meta.get("family", "ithor")
    scheme = str(meta.get("split_scheme", DEFAULT_SPLIT_SCHEME))
    names = list(meta.get("splits", {}).get("train", []))
    if family == "ithor":
        for room in ROOM_OFFSETS:
            picked = [
                s
                for i, s in enumerate(ithor_scene_names(room), 1)
                if ithor_split_of(i, scheme) == "train"
            ]
            names += picked[:per_type]
    elif family == "robothor":
        names += robothor_scene_names("train")[:per_type]
    else:
        raise DataError(f"dataset.json family={family!r}: expected 'ithor' or 'robothor'")
    held_out = set(meta["splits"].get("val", [])) | set(meta["splits"].get("test", []))
    bad = sorted(set(names) & held_out)
    if bad:
        raise DataError(
            f"detector rooms {bad} are val/test scenes of this dataset (dataset.json splits): "
            "the detector must never train on held-out rooms"
        )
    return list(dict.fromkeys(names))


def _request(meta: dict[str, Any], name: str, views: int, seed: int) -> dict[str, Any]:
    world = meta.get("stages", {}).get("world", {})
    return {
        "scene": name,
        "views": views,
        "seed": seed,
        "generator_seed": int(world.get("seed", meta.get("seed", 0))),
        "room_scale": float(world.get("room_scale", 1.0)),
        "image_size": list(meta["image_size"]),
        "fov": float(meta.get("fov", 90.0)),
        "image_format": str(world.get("image_format", "jpeg")),
    }


def _render_room(job: tuple[str, dict[str, Any]]) -> tuple[str, int, float]:
    """Worker: render ``request["views"]`` random views of one room into ``out_dir``."""
    out, req = job
    import h5py

    from cogrnav.offline.io import atomic_path, write_json_atomic
    from cogrnav.render.annotate import annotate
    from cogrnav.scenes import generate
    from cogrnav.scenes.model import parse_viewpoint_key
    from cogrnav.sources.synthetic import WorldConfig, _encode, _renderer, build_graph, gt_row

    t0 = time.perf_counter()
    out_dir = Path(out)
    cfg = WorldConfig(
        image_size=(int(req["image_size"][0]), int(req["image_size"][1])),
        fov=req["fov"],
        image_format=req["image_format"],
    )
    scene = generate(req["scene"], seed=req["generator_seed"], room_scale=req["room_scale"])
    keys = sorted(build_graph(scene.reachable, cfg.horizons).nodes)
    # Per room its own stream (seed, room name): adding a room never changes another's views.
    rng = np.random.default_rng([req["seed"], *req["scene"].encode()])
    pick = sorted(rng.choice(len(keys), size=min(req["views"], len(keys)), replace=False))
    r = _renderer(cfg)
    r.load(scene)
    out_dir.mkdir(parents=True, exist_ok=True)
    gt: dict[str, list[list[Any]]] = {}
    with atomic_path(out_dir / "images.hdf5") as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = cfg.image_format
        f.attrs["width"], f.attrs["height"] = cfg.image_size
        for i in pick:
            key = keys[int(i)]
            x, z, rot, hor = parse_viewpoint_key(key)
            rgb, ids = r.render(x, z, rot, hor)
            f.create_dataset(key, data=_encode(rgb, cfg.image_format, cfg.jpeg_quality))
            gt[key] = [gt_row(a) for a in annotate(scene, ids, x, z, rot, hor, scene.camera_height)]
    write_json_atomic(out_dir / "gt_boxes.json", gt)
    seconds = time.perf_counter() - t0
    write_json_atomic(out_dir / VIEWS_FILE, {**req, "rendered": len(pick), "seconds": seconds})
    return req["scene"], len(pick), seconds


def ensure_detector_rooms(
    root: Path,
    meta: dict[str, Any],
    per_type: int,
    views: int,
    seed: int,
    workers: int = 2,
    log: Any = None,
) -> tuple[list[Path], dict[str, Any]]:
    """Render (or reuse) ``views`` random views of each detector room into ROOT/detector_rooms.

    Returns the rooms' folders and a provenance record (rooms, views, render seconds). Only the
    embedded world can render rooms: a dataset from real AI2-THOR or the lineage's release gets
    a DataError that says to train on its own rooms (``rooms_per_type = 0``)."""
    if meta.get("generator", "synthetic") != "synthetic":
        raise DataError(
            f"{root / 'dataset.json'}: generator={meta.get('generator')!r}; extra detector rooms "
            "are rendered by the embedded world only. Train on the dataset's own rooms "
            "(--rooms-per-type 0)."
        )
    if views < 1:
        raise ValueError(f"room_views={views}: must be >= 1")
    names = detector_room_names(meta, per_type)
    base = Path(root) / ROOMS_DIR
    todo: list[tuple[str, dict[str, Any]]] = []
    for name in names:
        req = _request(meta, name, views, seed)
        marker = base / name / VIEWS_FILE
        try:
            old = json.loads(marker.read_text())
        except (OSError, ValueError):
            old = None
        if old is None or {k: old.get(k) for k in req} != req:
            todo.append((str(base / name), req))
    t0 = time.perf_counter()
    if todo:
        if log is not None:
            log(f"detector rooms: rendering {views} views of each of {len(todo)} training rooms")
        from tqdm import tqdm

        from cogrnav.sources.bake import _pool_init

        with tqdm(total=len(todo), desc="det rooms", unit="room", disable=log is None) as bar:
            if workers > 1 and len(todo) > 1:
                ctx = mp.get_context("spawn")  # fresh EGL state per worker
                with ctx.Pool(min(workers, len(todo)), initializer=_pool_init) as pool:
                    for _ in pool.imap_unordered(_render_room, todo):
                        bar.update(1)
            else:
                for job in todo:
                    _render_room(job)
                    bar.update(1)
    seconds = time.perf_counter() - t0
    total = sum(int(json.loads((base / n / VIEWS_FILE).read_text())["rendered"]) for n in names)
    prov = {
        "rooms": names,
        "rooms_per_type": per_type,
        "room_views": views,
        "views": total,
        "rendered_now": len(todo),
        "render_seconds": round(seconds, 1),
    }
    return [base / n for n in names], prov
