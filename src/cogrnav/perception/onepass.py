"""One forward pass writes both per-view files (``PerceptionConfig.features = "detector"``).

The two-pass bake (``features = "resnet18"``) runs the ResNet-18 over every view for the agent's
maps, then the learned detector over the val and test views (its mAP and export thresholds),
then over every view again for the detections. The dense detectors
(:mod:`cogrnav.perception.centernet`) are a ResNet-18 trunk with heads, so here their trunk *is*
the agent's backbone, one forward gives both files, and the held-out scoring reads the same
outputs:

1. the ``resnet18`` stage's ``prepare`` trains (or reuses) the detector, without its held-out
   passes, and saves its trunk as ``weights/resnet18.pt`` (``fc`` untrained: the agent reads
   layer4 only), so the robot runtime computes the same features;
2. it runs the detector once over the val and test scenes: the layer4 maps are written at
   once, the mAP and the export slots are accumulated as
   :func:`~cogrnav.perception.detr.evaluate_with_slots` does, and every view's per-class best
   query is kept until the thresholds are chosen on val
   (:func:`~cogrnav.perception.detr._add_thresholds`); then their detection files are written
   and the detector's provenance gets ``eval``, ``thresholds`` and ``one_pass``;
3. ``run_scene`` writes both files of every other scene from one forward;
4. the ``detr`` stage reuses the detector (same training request) and only checks the files
   (their ``resnet_weights_sha256`` attribute names the trunk that made them).

The files have the two-pass layout; the detections are exactly those the ``detr`` stage would
export with the same detector and thresholds (tested). The maps differ from the two-pass
bake's because the backbone does (a trunk trained on boxes instead of the self-pretrained one).

Shapes: images (B, S, S, 3) uint8 -> layer4 (B, 512, 7, 7) float16 per view (224-px input; a
detector at another size runs its trunk a second time on the 224-px image for the maps), and
detection rows as :func:`~cogrnav.perception.detr.export_rows`.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from cogrnav.offline.io import atomic_path, write_json_atomic
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.data import (
    SceneImages,
    apply_threads,
    min_pixels_of,
    resolve_device,
    split_scenes,
    to_tensor,
)
from cogrnav.perception.resnet import FEATURE_SIZE, sha256_of

log = logging.getLogger(__name__)

Rows = dict[str, np.ndarray]
FEATURE_LAYOUT = "per key (1,512,7,7) float16, ResNet-18 layer4 at 224x224"
ONE_PASS_NOTE = "features and detections from one forward of the detector (trunk = resnet18.pt)"


def _log(msg: str) -> None:
    log.info(msg)


def _trunk_file_state(model: Any) -> dict[str, torch.Tensor]:
    # Contiguous CPU tensors: the file's bytes (so its sha256) depend on the weights only.
    return {k: v.detach().cpu().contiguous() for k, v in model.resnet.state_dict().items()}


@torch.no_grad()
def forward_views(
    model: Any, images: list[np.ndarray], image_size: int, device: torch.device, bf16: bool
) -> tuple[Any, torch.Tensor]:
    """The detector's output on ``images`` (float32 fields) and the trunk's layer4 maps
    (B, 512, 7, 7) float32 on CPU at the agent's 224-px input."""
    from cogrnav.perception.detr import forward_detr

    x = to_tensor(images, image_size).to(device)
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
        out = forward_detr(model, x, "pixels")
        c4 = out.layer4 if image_size == FEATURE_SIZE else None
        if c4 is None:  # another input size: the maps need the 224-px image
            x224 = to_tensor(images, FEATURE_SIZE).to(device)
            c4 = model.resnet.features(x224.contiguous(memory_format=torch.channels_last))[1]
    for name in ("logits", "pred_boxes", "last_hidden_state"):
        out[name] = out[name].float()
    return out, c4.float().cpu()


def scene_pass(
    scene_dir: Path,
    model: Any,
    categories: list[str],
    image_size: int,
    device: torch.device,
    batch_size: int,
    bf16: bool,
    trunk_sha: str,
    score: Any = None,
    progress: bool = False,
) -> dict[str, Rows]:
    """Write ``scene_dir``'s ResNet-18 map file from the detector's trunk and return every
    view's unthresholded export rows (the best query of every class); ``score``
    (:class:`~cogrnav.perception.detr.HeldOutScore`) also scores the outputs."""
    from cogrnav.perception.detr import export_rows, uses_sigmoid
    from cogrnav.perception.stages import RESNET_FILE, _progress

    sig = uses_sigmoid(model)
    rows: dict[str, Rows] = {}
    with (
        SceneImages(scene_dir) as s,
        atomic_path(Path(scene_dir) / RESNET_FILE) as tmp,
        h5py.File(tmp, "w") as f,
        _progress(len(s.keys), f"one pass {Path(scene_dir).name}", progress) as bar,
    ):
        f.attrs["weights_sha256"] = trunk_sha
        f.attrs["layout"] = FEATURE_LAYOUT
        f.attrs["one_pass"] = ONE_PASS_NOTE
        w, h = s.image_size()
        for i in range(0, len(s.keys), batch_size):
            keys = s.keys[i : i + batch_size]
            out, c4 = forward_views(model, [s.image(k) for k in keys], image_size, device, bf16)
            maps = c4.numpy().astype(np.float16)  # (B, 512, 7, 7)
            for j, k in enumerate(keys):
                f.create_dataset(k, data=maps[j : j + 1])
                rows[k] = export_rows(
                    out.logits[j], out.pred_boxes[j], out.last_hidden_state[j], w, h,
                    float("-inf"), sig,
                )  # fmt: skip
            if score is not None:
                score.add(s, keys, out)
            bar.update(len(keys))
    return rows


def keep_rows(rows: Rows, thresholds: float | np.ndarray) -> Rows:
    """``rows`` (one per class, class order) whose score reaches its class's threshold: what
    :func:`~cogrnav.perception.detr.export_rows` writes with ``thresholds``."""
    thr = np.asarray(thresholds, dtype=np.float32)  # float32, as export_rows compares
    keep = rows["scores"] >= (thr if thr.ndim == 0 else thr[rows["labels"]])
    return {k: v[keep] for k, v in rows.items()}


def write_detection_file(
    scene_dir: Path,
    categories: list[str],
    rows: dict[str, Rows],
    thresholds: float | np.ndarray,
    trunk_sha: str,
) -> int:
    """Write ``scene_dir``'s detection file from the kept ``rows``; returns the detections."""
    from cogrnav.perception.stages import DETECTION_FILE, _detection_attrs, _write_rows

    with atomic_path(Path(scene_dir) / DETECTION_FILE) as tmp, h5py.File(tmp, "w") as f:
        _detection_attrs(f, "detr", categories)
        f.attrs["resnet_weights_sha256"] = trunk_sha
        f.attrs["one_pass"] = ONE_PASS_NOTE
        keys = list(rows)
        return _write_rows(f, keys, [keep_rows(rows[k], thresholds) for k in keys])


def files_done(scene_dir: Path, trunk_sha: str) -> dict[str, Any] | None:
    """``{views, detections}`` when both of ``scene_dir``'s files were written by one pass with
    the trunk ``trunk_sha`` and cover every view; None otherwise."""
    from cogrnav.perception.stages import DETECTION_FILE, RESNET_FILE

    scene_dir = Path(scene_dir)
    fpath, dpath = scene_dir / RESNET_FILE, scene_dir / DETECTION_FILE
    if not trunk_sha or not fpath.is_file() or not dpath.is_file():
        return None
    with h5py.File(fpath, "r") as fm, h5py.File(dpath, "r") as fd:
        for f in (fm, fd):
            if "one_pass" not in f.attrs:
                return None
        if fm.attrs.get("weights_sha256") != trunk_sha:
            return None
        if fd.attrs.get("resnet_weights_sha256") != trunk_sha or fd.attrs.get("detector") != "detr":
            return None
        with SceneImages(scene_dir) as s:
            if set(fm.keys()) != set(s.keys) or set(fd.keys()) != set(s.keys):
                return None
            n = len(s.keys)
        return {"views": n, "detections": int(sum(len(fd[k]["labels"]) for k in fd))}


class OnePass:
    """The ``resnet18`` stage's work when ``PerceptionConfig.features = "detector"``."""

    def __init__(self, cfg: PerceptionConfig) -> None:
        cfg.check_features()
        self.cfg = cfg
        self._cache: dict[str, Any] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_cache": {}}

    def _detector(self, root: Path) -> dict[str, Any]:
        """Per-process: the saved detector, its thresholds and the trunk's sha256."""
        key = str(root)
        if key not in self._cache:
            from cogrnav.perception.detr import DETR_WEIGHTS, export_thresholds, load_detr
            from cogrnav.perception.stages import load_resnet

            device = resolve_device(self.cfg.device)
            model, prov = load_detr(Path(root) / DETR_WEIGHTS, device)
            thr, _ = export_thresholds(
                prov, list(prov["categories"]), self.cfg.detr.score_threshold
            )
            _, rprov = load_resnet(Path(root), torch.device("cpu"))
            self._cache[key] = {
                "model": model, "prov": prov, "thresholds": thr,
                "trunk_sha": str(rprov.get("weights_sha256", "")),
            }  # fmt: skip
        return self._cache[key]  # type: ignore[no-any-return]

    def prepare(self, root: Path, meta: dict[str, Any], scene_names: list[str]) -> dict[str, Any]:
        """Train or reuse the detector, save its trunk, score and write the held-out scenes;
        returns the ``resnet18`` stage's provenance."""
        from cogrnav.perception.detr import (
            DETR_WEIGHTS,
            PROVENANCE_FILE,
            HeldOutScore,
            _add_thresholds,
            export_thresholds,
            load_detr,
            train_or_reuse,
            uses_sigmoid,
        )
        from cogrnav.perception.stages import (
            RESNET_PROVENANCE,
            RESNET_WEIGHTS,
            _save_state_dict,
        )

        cfg, root = self.cfg, Path(root)
        apply_threads(cfg.torch_threads)
        device = resolve_device(cfg.device)
        categories = list(meta["categories"])
        _log(
            f"resnet18: the agent's features come from the trunk of the learned "
            f"{cfg.detr.arch} detector (features=detector): one pass writes both files"
        )
        train_or_reuse(root, meta, scene_names, cfg, None, log=_log, evaluate=False)
        model, prov = load_detr(root / DETR_WEIGHTS, device)
        pt, pj = root / RESNET_WEIGHTS, root / RESNET_PROVENANCE
        _save_state_dict(_trunk_file_state(model), pt)
        sha = sha256_of(pt)
        rprov: dict[str, Any] = {
            "source": f"trunk of the learned {cfg.detr.arch} detector ({DETR_WEIGHTS})",
            "detector_request": prov.get("request"),
            "weights_file": RESNET_WEIGHTS,
            "weights_sha256": sha,
            "feature": "layer4 of ResNet-18 on the 224x224-resized RGB, (1,512,7,7) float16",
            "one_pass": ONE_PASS_NOTE,
        }
        write_json_atomic(pj, rprov, indent=1)
        done = prov.get("one_pass", {})
        if done.get("trunk_sha256") == sha and "eval" in prov and prov["eval"]:
            _log("resnet18: the detector's held-out scores are from an earlier one pass: reusing")
            return rprov
        bf16 = bool(prov.get("train_bf16", False))
        image_size = int(prov["config"]["image_size"])
        splits = list(cfg.detr.eval_splits)
        if cfg.detr.picks_thresholds and "val" not in splits:
            splits.append("val")
        t0 = time.perf_counter()
        rows: dict[str, dict[str, Rows]] = {}
        slots: dict[str, Any] = {}
        prov["eval"] = {}
        for split in splits:
            scenes = split_scenes(meta, split, scene_names)
            if not scenes:
                continue
            score = HeldOutScore(categories, min_pixels_of(meta), uses_sigmoid(model))
            for name in scenes:
                rows[name] = scene_pass(
                    root / name, model, categories, image_size, device, cfg.batch_size, bf16,
                    sha, score, cfg.progress,
                )  # fmt: skip
            res, slots[split] = score.result()
            if split in cfg.detr.eval_splits:
                prov["eval"][split] = res
                _log(f"detr: {split} mAP@0.5 = {res['mAP@0.5']} on {res['views']} views (one pass)")
        if cfg.detr.picks_thresholds:
            _add_thresholds(prov, slots, categories, _log)
        thresholds, how = export_thresholds(prov, categories, cfg.detr.score_threshold)
        n_det = sum(
            write_detection_file(root / name, categories, r, thresholds, sha)
            for name, r in rows.items()
        )
        prov["one_pass"] = {
            "trunk_sha256": sha,
            "held_out_scenes": list(rows),
            "held_out_views": sum(len(r) for r in rows.values()),
            "held_out_detections": n_det,
            "seconds": round(time.perf_counter() - t0, 2),
            "export_threshold": how,
        }
        write_json_atomic(root / DETR_WEIGHTS / PROVENANCE_FILE, prov, indent=1)
        self._cache.pop(str(root), None)
        rprov["held_out_pass_seconds"] = prov["one_pass"]["seconds"]
        write_json_atomic(pj, rprov, indent=1)
        return rprov

    def run_scene(self, scene_dir: Path, meta: dict[str, Any]) -> dict[str, Any]:
        """Both files of one scene from one forward (or a check of the ones ``prepare`` wrote)."""
        scene_dir = Path(scene_dir)
        t0 = time.perf_counter()
        apply_threads(self.cfg.torch_threads)
        d = self._detector(scene_dir.parent)
        done = files_done(scene_dir, d["trunk_sha"])
        if done is not None:
            return {**done, "one_pass": True, "seconds": round(time.perf_counter() - t0, 3)}
        categories = list(meta["categories"])
        prov = d["prov"]
        rows = scene_pass(
            scene_dir, d["model"], categories, int(prov["config"]["image_size"]),
            resolve_device(self.cfg.device), self.cfg.batch_size,
            bool(prov.get("train_bf16", False)), d["trunk_sha"], None, self.cfg.progress,
        )  # fmt: skip
        n_det = write_detection_file(scene_dir, categories, rows, d["thresholds"], d["trunk_sha"])
        return {
            "views": len(rows),
            "detections": n_det,
            "one_pass": True,
            "seconds": round(time.perf_counter() - t0, 3),
        }


__all__ = [
    "OnePass",
    "files_done",
    "forward_views",
    "keep_rows",
    "scene_pass",
    "write_detection_file",
]
