"""``cogrnav bake --source lineage --from DIR --out DIR2``: a cogrnav dataset from the lineage's
real AI2-Thor offline data (docs/real-data.md), deriving what the release lacks.

``DIR`` is a folder of scene folders as one of the releases ships them: SAVN's
``thor_offline_data`` (``graph.json``, ``grid.json``, ``visible_object_map.json`` or
``metadata.json``, ``images.hdf5``, optionally ``resnet18_featuremap.hdf5``) or the
ECCV-VN/VTNet/HOZ/DOA ``Scene_Data`` (``visible_object_map_1.5.json``, ``optimal_action.json``,
``resnet18_featuremap.hdf5``, ``detr_features_22cls.hdf5``). Nothing under ``DIR`` is written:
every output goes to ``DIR2``, through ``atomic_path``, and a scene counts as done only once its
``.stages/{stage}.done`` marker exists (so a killed run resumes).

Per scene, ``DIR2`` gets

* ``graph.json`` with an ``action`` on every edge (the release's edges carry none; the reader
  infers them from the two keys, as it does when it opens ``DIR`` directly), ``grid.json``;
* ``visible_object_map_1.5.json`` (copied, or from SAVN's name / raw metadata);
* ``optimal_action.json``: copied, or derived by BFS on the graph (key -> target -> action,
  5 = Done where the target is visible);
* ``images.hdf5`` (copied), ``resnet18_featuremap.hdf5`` (copied as ``(1, 512, 7, 7)`` float16,
  or computed from ``images.hdf5`` with the project's ResNet-18 stage and ``--resnet-weights``),
  ``detr_features_22cls.hdf5`` (VTNet's packed rows converted to our groups);

then ``dataset.json`` (``generator: "lineage"``, the source folder, the splits from the scene
names) and the fixed evaluation episode lists.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from cogrnav.offline import reader as R
from cogrnav.offline.actions import DONE, NUM_MOVES
from cogrnav.offline.io import atomic_path, write_json_atomic

GENERATOR = "lineage"
# Stage markers this source writes (the perception ones only where the features exist).
WORLD_FILES = (R.GRAPH, R.GRID, R.VISIBLE, R.OPTIMAL)


log = logging.getLogger(__name__)


def _log(msg: str) -> None:
    log.info(msg)


def _marker(scene_dir: Path, stage: str) -> Path:
    return scene_dir / ".stages" / f"{stage}.done"


def _mark(scene_dir: Path, stage: str, **info: Any) -> None:
    write_json_atomic(_marker(scene_dir, stage), {"stage": stage, "time": time.time(), **info})


def graph_data(sc: R.OfflineScene) -> dict[str, Any]:
    """Node-link graph.json of ``sc``'s transition table: one edge per successful move, with its
    ``action`` (what our format requires and the lineage's graphs lack)."""
    links = [
        {"source": u, "target": sc.keys[int(sc.transitions[i, a])], "action": a}
        for i, u in enumerate(sc.keys)
        for a in range(NUM_MOVES)
        if int(sc.transitions[i, a]) != i
    ]
    return {
        "directed": True,
        "multigraph": False,
        "graph": {},
        "nodes": [{"id": k} for k in sc.keys],
        "links": links,
    }


def optimal_actions(sc: R.OfflineScene) -> dict[str, dict[str, int]]:
    """viewpoint key -> target type -> an optimal action (the lowest-numbered move that lowers the
    BFS distance; 5 Done where the target is visible); targets unreachable from a view are absent,
    as in the lineage's optimal_action.json."""
    out: dict[str, dict[str, int]] = {k: {} for k in sc.keys}
    for t in sc.targets_present():
        name = sc.family.targets[t]
        d = sc.distance(t)
        nxt = d[sc.transitions]  # (V, 5) distance after each move
        for i, k in enumerate(sc.keys):
            if d[i] < 0:
                continue
            if d[i] == 0:
                out[k][name] = DONE
                continue
            a = int(np.flatnonzero(nxt[i] == d[i] - 1)[0])
            out[k][name] = a
    return out


def _copy(src: Path, dst: Path) -> None:
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def _write_resnet(src: Path, dst: Path, keys: list[str], scene: str) -> None:
    """Copy a release's ResNet maps as (1, 512, 7, 7) float16 (the lineage's may drop the batch)."""
    with h5py.File(src, "r") as fi, atomic_path(dst) as tmp, h5py.File(tmp, "w") as fo:
        fo.attrs["layout"] = "per key (1,512,7,7) float16, copied from the lineage's release"
        for k in keys:
            if k not in fi:
                raise R.DatasetError(scene, R.RESNET, k, f"no feature map for this view in {src}")
            a = np.asarray(fi[k][()])
            if tuple(a.shape) not in R.RESNET_SHAPES:
                raise R.DatasetError(
                    scene, R.RESNET, k, f"feature map has shape {a.shape}, expected (1, 512, 7, 7)"
                )
            fo.create_dataset(k, data=a.reshape(1, 512, 7, 7).astype(np.float16))


def _write_detections(sc: R.OfflineScene, src: Path, dst: Path, categories: int) -> int:
    """Our per-key groups from a release's detection file (either layout); returns the rows."""
    n = 0
    with h5py.File(src, "r") as fi, atomic_path(dst) as tmp, h5py.File(tmp, "w") as fo:
        fo.attrs["detector"] = str(fi.attrs.get("detector", "lineage release (DETR)"))
        fo.attrs["source"] = str(src)
        for k in sc.keys:
            if k not in fi:
                raise R.DatasetError(sc.name, R.DETR, k, f"no detections for this view in {src}")
            lab, score, feat, box = sc._detection_rows(fi[k], k)
            keep = (lab >= 0) & (lab < categories)
            g = fo.create_group(k)
            g.create_dataset("features", data=np.asarray(feat[keep], np.float16).reshape(-1, 256))
            g.create_dataset("scores", data=np.asarray(score[keep], np.float32))
            g.create_dataset("labels", data=np.asarray(lab[keep], np.int64))
            g.create_dataset("bboxes", data=np.asarray(box[keep], np.float32).reshape(-1, 4))
            n += int(keep.sum())
    return n


def bake_scene(sc: R.OfflineScene, src_dir: Path, out_dir: Path, categories: int) -> list[str]:
    """Write one scene's derived folder; returns what was derived (not copied)."""
    derived: list[str] = []
    out_dir.mkdir(parents=True, exist_ok=True)
    if not _marker(out_dir, "world").exists():
        write_json_atomic(out_dir / R.GRAPH, graph_data(sc))
        _copy(src_dir / R.GRID, out_dir / R.GRID)
        if sc.visibility_file == R.VISIBLE:
            _copy(src_dir / R.VISIBLE, out_dir / R.VISIBLE)
        else:
            write_json_atomic(out_dir / R.VISIBLE, sc.visible_objects)
            derived.append(f"{R.VISIBLE} (from {sc.visibility_file})")
        if (src_dir / R.OPTIMAL).exists():
            _copy(src_dir / R.OPTIMAL, out_dir / R.OPTIMAL)
        else:
            write_json_atomic(out_dir / R.OPTIMAL, optimal_actions(sc))
            derived.append(R.OPTIMAL)
        if (src_dir / R.IMAGES).exists():
            _copy(src_dir / R.IMAGES, out_dir / R.IMAGES)
        _mark(out_dir, "world", source=str(src_dir), derived=derived)
    if (src_dir / R.RESNET).exists() and not _marker(out_dir, "resnet18").exists():
        _write_resnet(src_dir / R.RESNET, out_dir / R.RESNET, sc.keys, sc.name)
        _mark(out_dir, "resnet18", source=str(src_dir / R.RESNET))
    if (src_dir / R.DETR).exists() and not _marker(out_dir, "detr").exists():
        rows = _write_detections(sc, src_dir / R.DETR, out_dir / R.DETR, categories)
        _mark(out_dir, "detr", source=str(src_dir / R.DETR), detections=rows)
    return derived


def _inside(a: Path, b: Path) -> bool:
    return a == b or b in a.parents


def bake_lineage(
    src: Path,
    out: Path,
    *,
    scenes: list[str] | None = None,
    resnet_weights: Path | None = None,
    device: str = "auto",
    seed: int = 0,
    force: bool = False,
    episodes: bool = True,
    progress: bool = True,
) -> Path:
    """Derive a cogrnav dataset at ``out`` from the lineage's release at ``src`` (module doc)."""
    from cogrnav.errors import UsageError, check_out_dir

    src, out = Path(src).resolve(), Path(out).resolve()
    if not src.is_dir():
        raise UsageError(f"--from {src} is not a folder (the lineage's offline data)")
    if _inside(out, src) or _inside(src, out):
        raise UsageError(
            f"--out {out} and --from {src} overlap; the originals are never written, so --out "
            "must be a folder outside --from (and not contain it)"
        )
    if (src / R.DATASET_JSON).exists():
        raise UsageError(
            f"--from {src} holds a dataset.json, so it is a cogrnav dataset already; "
            "--source lineage reads the lineage's releases (scene folders without dataset.json)"
        )
    src_ds = R.OfflineDataset(src)
    have = src_ds.scenes
    if not have:
        raise R.DatasetError(
            "", str(src), "", "no scene folders with graph.json (see docs/real-data.md for layouts)"
        )
    names = have if not scenes else list(scenes)
    unknown = [s for s in names if s not in have]
    if unknown:
        raise UsageError(f"--scenes {unknown} are not scenes of {src} (it has {len(have)})")
    ours = (out / R.DATASET_JSON).is_file()
    check_out_dir(out, force, ours)
    old: dict[str, Any] | None = None
    if ours:
        old = json.loads((out / R.DATASET_JSON).read_text())
        if (
            not isinstance(old, dict)
            or old.get("generator") != GENERATOR
            or old.get("source") != str(src)
        ):
            raise UsageError(
                f"{out / R.DATASET_JSON} was not derived from {src} by --source lineage; "
                "choose a new --out folder"
            )
    out.mkdir(parents=True, exist_ok=True)
    from cogrnav.sources.bake import sweep_tmp

    sweep_tmp(out)
    meta = R.lineage_meta(src)
    keep = set(names)
    meta["splits"] = {k: [s for s in v if s in keep] for k, v in meta["splits"].items()}
    meta["scene_room_types"] = {s: r for s, r in meta["scene_room_types"].items() if s in keep}
    meta.update(
        format=R.FORMAT,
        generator=GENERATOR,
        source=str(src),
        seed=seed,
        stages={
            "world": {"source": str(src), "note": "the lineage's release, see docs/real-data.md"}
        },
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    if old is not None:  # resuming: keep the recorded provenance, add any new scenes
        for split, have_names in meta["splits"].items():
            known = old.setdefault("splits", {}).setdefault(split, [])
            known += [n for n in have_names if n not in known]
        old.setdefault("scene_room_types", {}).update(meta["scene_room_types"])
        meta = old
    C = len(src_ds.family.categories)
    t0 = time.perf_counter()
    for name in names:
        derived = bake_scene(src_ds.scene(name), src / name, out / name, C)
        if derived:
            _log(f"lineage {name}: derived {', '.join(derived)}")
    if any(_marker(out / s, "detr").exists() for s in names):
        meta["stages"].setdefault("detr", {"detector": "detr", "label": "detr", "source": str(src)})
    if meta != old:
        write_json_atomic(out / R.DATASET_JSON, meta, indent=1)
    _resnet_from_images(out, meta, names, resnet_weights, device, progress)
    if episodes:
        from cogrnav.envs.episodes import write_episode_lists

        write_episode_lists(out, seed=seed)
    _report_missing(out, names)
    log.info(f"derived {len(names)} scenes of {src} into {out} in {time.perf_counter() - t0:.1f} s")
    return out


def _resnet_from_images(
    out: Path,
    meta: dict[str, Any],
    names: list[str],
    weights: Path | None,
    device: str,
    progress: bool,
) -> None:
    """ResNet-18 maps from images.hdf5 for the scenes whose release had none."""
    todo = [
        s
        for s in names
        if not _marker(out / s, "resnet18").exists() and (out / s / R.IMAGES).exists()
    ]
    if not todo:
        return
    if weights is None:
        log.warning(
            f"resnet18: {len(todo)} scenes have images.hdf5 but no {R.RESNET}; pass --resnet-weights "
            "FILE (a torchvision ResNet-18 ImageNet state dict, what the lineage used) to compute "
            "them (self-pretraining needs gt boxes, which the releases do not ship)"
        )
        return
    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.stages import ResNetStage
    from cogrnav.sources.bake import run_stage

    pcfg = PerceptionConfig.preset("smoke")
    pcfg.resnet_weights = Path(weights)
    pcfg.fuse_oracle = False  # the release's own detections stay; there are no gt boxes anyway
    pcfg.device = device  # type: ignore[assignment]
    pcfg.progress = progress
    run_stage(ResNetStage(pcfg), out, meta, todo, workers=1, progress=progress)


def _report_missing(out: Path, names: list[str]) -> None:
    """Say which scenes still lack a file training needs, and how to make it."""
    for fname, stage in ((R.RESNET, "resnet18"), (R.DETR, "detr")):
        lack = [s for s in names if not (out / s / fname).exists()]
        if not lack:
            continue
        how = (
            "re-run with --resnet-weights FILE (needs images.hdf5)"
            if stage == "resnet18"
            else "copy the release's detr_features_22cls.hdf5 (VTNet/HOZ/DOA Scene_Data) into the "
            f"scene folders of --from and re-run, or run a trained detector on the images: "
            f"`cogrnav detector export --data {out} --weights DETR_DIR`"
        )
        log.warning(
            f"{len(lack)} of {len(names)} scenes have no {fname} ({', '.join(lack[:3])}"
            f"{' ...' if len(lack) > 3 else ''}): `cogrnav eval --agent oracle|random` works, "
            f"training needs it: {how}"
        )


__all__ = ["bake_lineage", "bake_scene", "graph_data", "optimal_actions"]
