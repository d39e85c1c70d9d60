"""The perception bake stages: ``resnet18`` (feature maps) and ``detr`` (detections).

Both implement :class:`cogrnav.sources.stage.Stage`. ``prepare`` runs once per dataset and uses
TRAIN-split scenes only (backbone self-pretraining, DETR training); its provenance goes to
``dataset.json["stages"][name]`` and next to the weights in ``ROOT/weights/``. ``run_scene`` writes
one scene's file through ``atomic_path``, so a killed bake never leaves a half-written file and the
orchestrator's ``.stages/{name}.done`` markers make the bake resumable.

Outputs per scene (docs/perception.md):

* ``resnet18_featuremap.hdf5``: one dataset per viewpoint key, (1, 512, 7, 7) float16 -- layer4
  of ResNet-18 on the 224 x 224-resized RGB (ImageNet normalisation).
* ``detr_features_22cls.hdf5``: one group per key with ``features (K,256) f16``, ``scores (K,)
  f32``, ``labels (K,) i64`` (index into dataset.json categories), ``bboxes (K,4) f32`` (xyxy,
  pixels of the stored image). File attr ``detector`` = ``oracle-detection`` or ``detr``.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from cogrnav.offline.io import atomic_path, write_json_atomic
from cogrnav.offline.reader import DETR, RESNET
from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.data import (
    SceneImages,
    apply_threads,
    min_pixels_of,
    resolve_device,
    split_scenes,
)
from cogrnav.perception.detr import DETR_WEIGHTS
from cogrnav.perception.oracle import ORACLE_LABEL, oracle_detections
from cogrnav.perception.resnet import (
    ResNet18,
    extract_features,
    extract_layer3,
    load_state_dict_file,
    pretrain_resnet,
    resnet_from_state_dict,
    sha256_of,
)

RESNET_FILE = RESNET  # the reader's name for the file, so writer and reader agree
DETECTION_FILE = DETR
RESNET_WEIGHTS = "weights/resnet18.pt"
RESNET_PROVENANCE = "weights/resnet18.json"
DETECTION_COLUMNS = (
    "features (K,256) float16: detector feature (DETR decoder output / oracle: layer3 box mean); "
    "scores (K,) float32: class probability (oracle: 1.0); labels (K,) int64: index into "
    "dataset.json categories; bboxes (K,4) float32: x0,y0,x1,y1 in pixels of the stored image"
)

__all__ = [
    "DETECTION_FILE",
    "RESNET_FILE",
    "DetectionStage",
    "PerceptionConfig",
    "ResNetStage",
    "load_resnet",
    "make_stages",
]


log = logging.getLogger(__name__)


def _log(msg: str) -> None:
    log.info(msg)


def _progress(total: int, desc: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, leave=False, disable=not enabled, unit="view")


def _save_state_dict(sd: dict[str, torch.Tensor], path: Path) -> None:
    """torch.save through memory: the bytes (and so the sha256) depend only on the weights, not on
    the temporary file name torch.save would otherwise embed in the archive."""
    import io

    buf = io.BytesIO()
    torch.save(sd, buf)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())


def load_resnet(root: Path, device: torch.device) -> tuple[ResNet18, dict[str, Any]]:
    """The dataset's ResNet-18 (``ROOT/weights/resnet18.pt``, eval mode) and its provenance."""
    import json

    pt = Path(root) / RESNET_WEIGHTS
    pj = Path(root) / RESNET_PROVENANCE
    if not pt.exists() or not pj.exists():
        raise FileNotFoundError(
            f"{pt}: missing; the resnet18 bake stage writes it (run `cogrnav bake` with perception "
            "enabled, or delete the scenes' .stages/resnet18.done markers to redo that stage)"
        )
    model = resnet_from_state_dict(torch.load(pt, map_location="cpu", weights_only=True))
    return model.to(device).eval(), json.loads(pj.read_text())


class _CachedModels:
    """Per-process model cache; dropped when a stage is pickled into a worker process."""

    def __init__(self) -> None:
        self._cache: dict[str, Any] = {}

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_cache"] = {}
        return d


class ResNetStage(_CachedModels):
    """Stage ``resnet18``: per-view (1, 512, 7, 7) float16 ResNet-18 maps."""

    name = "resnet18"
    outputs: tuple[str, ...] = (RESNET_FILE,)
    bytes_per_view = 512 * 7 * 7 * 2
    """The float16 map alone, a lower bound for the bake's disk check (HDF5's per-key overhead
    makes it ~62 KB a view on disk)."""

    def __init__(self, cfg: PerceptionConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.parallel = cfg.parallel
        self.one_pass: Any = None
        if cfg.features == "detector":
            from cogrnav.perception.onepass import OnePass

            self.one_pass = OnePass(cfg)

    def _request(self, train: list[str], meta: dict[str, Any]) -> dict[str, Any]:
        """What determines the self-pretrained weights (reused only if all of it matches)."""
        c = self.cfg
        request: dict[str, Any] = {
            "scenes": train,
            "categories": list(meta["categories"]),
            "steps": c.pretrain_steps,
            "batch_size": c.pretrain_batch,
            "lr": c.pretrain_lr,
            "image_size": c.pretrain_image_size,
            "seed": c.seed,
        }
        # Only a non-default task is written, so weights baked before the field existed (always
        # "presence") are still reused; any change of task still changes the request.
        if c.pretrain_task != "presence":
            request["pretrain_task"] = c.pretrain_task
        return request

    def prepare(self, root: Path, meta: dict[str, Any], scene_names: list[str]) -> dict[str, Any]:
        """Load the user's weights or self-pretrain on the TRAIN scenes; save ROOT/weights/resnet18.pt."""
        import json

        if self.one_pass is not None:  # the trunk of the learned detector (features=detector)
            return self.one_pass.prepare(root, meta, scene_names)
        root = Path(root)
        apply_threads(self.cfg.torch_threads)
        pt, pj = root / RESNET_WEIGHTS, root / RESNET_PROVENANCE
        device = resolve_device(self.cfg.device)
        prov: dict[str, Any]
        if self.cfg.resnet_weights is not None:
            src = Path(self.cfg.resnet_weights).resolve()
            sd = load_state_dict_file(src)
            resnet_from_state_dict(sd)  # validates the layout (strict keys and shapes)
            prov = {"source": "user file", "path": str(src), "sha256": sha256_of(src)}
            _save_state_dict(sd, pt)
        else:
            train = split_scenes(meta, "train", scene_names)
            request = self._request(train, meta)
            old = json.loads(pj.read_text()) if pj.exists() else None
            if old is not None and pt.exists() and old.get("request") == request:
                _log(f"resnet18: reusing {pt} (same training request)")
                return dict(old)
            _log(
                f"resnet18: no weights file given; self-pretraining on {len(train)} training "
                f"scenes for {self.cfg.pretrain_steps} steps"
            )
            args = (
                [root / s for s in train],
                list(meta["categories"]),
                min_pixels_of(meta),
                self.cfg.pretrain_steps,
                self.cfg.pretrain_batch,
                self.cfg.pretrain_lr,
                self.cfg.pretrain_image_size,
                self.cfg.seed,
                device,
            )
            if self.cfg.pretrain_task == "centers":
                from cogrnav.perception.centers import pretrain_centers

                model, prov = pretrain_centers(*args, log=_log, bf16=self.cfg.use_bf16(device))
            else:
                model, prov = pretrain_resnet(*args, log=_log, task=self.cfg.pretrain_task)
            prov["request"] = request
            _save_state_dict(model.cpu().state_dict(), pt)
        prov["weights_file"] = RESNET_WEIGHTS
        prov["weights_sha256"] = sha256_of(pt)
        prov["feature"] = "layer4 of ResNet-18 on the 224x224-resized RGB, (1,512,7,7) float16"
        write_json_atomic(pj, prov, indent=1)
        return prov

    def _model(self, root: Path) -> tuple[ResNet18, str]:
        key = str(root)
        if key not in self._cache:
            model, prov = load_resnet(root, resolve_device(self.cfg.device))
            self._cache[key] = (model, str(prov.get("weights_sha256", "")))
        return self._cache[key]  # type: ignore[no-any-return]

    def run_scene(self, scene_dir: Path, meta: dict[str, Any]) -> dict[str, Any]:
        """Write ``resnet18_featuremap.hdf5`` for one scene: (1, 512, 7, 7) float16 per key."""
        if self.one_pass is not None:  # and the detection file, from the same forward
            return self.one_pass.run_scene(scene_dir, meta)
        scene_dir = Path(scene_dir)
        t0 = time.perf_counter()
        apply_threads(self.cfg.torch_threads)
        model, sha = self._model(scene_dir.parent)
        device = resolve_device(self.cfg.device)
        bs = max(1, self.cfg.batch_size)
        fuse = self.cfg.detector == "oracle" and self.cfg.fuse_oracle
        categories = list(meta["categories"])
        min_px = min_pixels_of(meta)
        n_det = 0
        with (
            SceneImages(scene_dir) as s,
            atomic_path(scene_dir / RESNET_FILE) as tmp,
            h5py.File(tmp, "w") as f,
            contextlib.ExitStack() as stack,
            _progress(len(s.keys), f"resnet18 {scene_dir.name}", self.cfg.progress) as bar,
        ):
            f.attrs["weights_sha256"] = sha
            f.attrs["layout"] = "per key (1,512,7,7) float16, ResNet-18 layer4 at 224x224"
            det = None
            if fuse:  # the oracle detections from this pass's layer3 (see fuse_oracle)
                det = stack.enter_context(
                    h5py.File(stack.enter_context(atomic_path(scene_dir / DETECTION_FILE)), "w")
                )
                _detection_attrs(det, ORACLE_LABEL, categories)
                det.attrs["resnet_weights_sha256"] = sha
            for i in range(0, len(s.keys), bs):
                keys = s.keys[i : i + bs]
                imgs = [s.image(k) for k in keys]
                c3, c4 = extract_features(model, imgs, device, self.cfg.use_bf16(device))
                maps = c4.numpy().astype(np.float16)  # (B, 512, 7, 7)
                for j, k in enumerate(keys):
                    f.create_dataset(k, data=maps[j : j + 1])
                if det is not None:
                    rows = _oracle_rows(s, keys, imgs, c3, categories, min_px)
                    n_det += _write_rows(det, keys, rows)
                bar.update(len(keys))
            n = len(s.keys)
        info: dict[str, Any] = {"views": n, "seconds": round(time.perf_counter() - t0, 3)}
        if fuse:
            info["oracle_detections"] = n_det
        return info


class DetectionStage(_CachedModels):
    """Stage ``detr``: per-view detections, from the ground truth (oracle) or a trained DETR."""

    name = "detr"
    outputs: tuple[str, ...] = (DETECTION_FILE,)

    def __init__(self, cfg: PerceptionConfig) -> None:
        super().__init__()
        if cfg.detector not in ("oracle", "detr"):
            raise ValueError(
                f"PerceptionConfig.detector must be 'oracle' or 'detr', not {cfg.detector!r}"
            )
        self.cfg = cfg
        self.parallel = cfg.parallel

    @property
    def label(self) -> str:
        return ORACLE_LABEL if self.cfg.detector == "oracle" else "detr"

    def prepare(self, root: Path, meta: dict[str, Any], scene_names: list[str]) -> dict[str, Any]:
        """Oracle: record provenance. DETR: train on the TRAIN scenes (or reuse), evaluate held-out."""
        root = Path(root)
        apply_threads(self.cfg.torch_threads)
        device = resolve_device(self.cfg.device)
        resnet, rprov = load_resnet(root, device)
        base = {
            "detector": self.cfg.detector,
            "label": self.label,
            "columns": DETECTION_COLUMNS,
            "resnet_weights_sha256": rprov.get("weights_sha256"),
        }
        if self.cfg.detector == "oracle":
            return {
                **base,
                "boxes": "ground truth from the object-id buffer (gt_boxes.json), pixels >= "
                f"visibility_min_pixels ({min_pixels_of(meta)}), any distance; score 1.0",
                "feature": "ResNet-18 layer3 (256 ch) of the 224x224 image, area-averaged in the box",
            }
        from cogrnav.perception.detr import export_thresholds, train_or_reuse

        prov = train_or_reuse(root, meta, scene_names, self.cfg, resnet.state_dict(), log=_log)
        _, how = export_thresholds(prov, list(meta["categories"]), self.cfg.detr.score_threshold)
        return {
            **base,
            **{k: v for k, v in prov.items() if k != "loss_curve"},
            "export_threshold": how,
        }

    def _models(self, root: Path) -> dict[str, Any]:
        key = str(root)
        if key not in self._cache:
            device = resolve_device(self.cfg.device)
            entry: dict[str, Any] = {}
            if self.cfg.detector == "oracle":
                entry["resnet"], rprov = load_resnet(root, device)
                entry["resnet_sha256"] = str(rprov.get("weights_sha256", ""))
            else:
                from cogrnav.perception.detr import export_thresholds, inputs_of, load_detr

                entry["detr"], prov = load_detr(root / DETR_WEIGHTS, device)
                entry["thresholds"], _ = export_thresholds(
                    prov, list(prov["categories"]), self.cfg.detr.score_threshold
                )
                entry["image_size"] = int(prov["config"]["image_size"])
                entry["inputs"] = inputs_of(prov)
                entry["bf16"] = bool(prov.get("train_bf16", False))
            self._cache[key] = entry
        return self._cache[key]  # type: ignore[no-any-return]

    def run_scene(self, scene_dir: Path, meta: dict[str, Any]) -> dict[str, Any]:
        """Write ``detr_features_22cls.hdf5`` for one scene (a group per key, see module doc)."""
        scene_dir = Path(scene_dir)
        t0 = time.perf_counter()
        # A resumed bake skips prepare when dataset.json already has this stage: never mix
        # detectors within one dataset.
        recorded = meta.get("stages", {}).get(self.name, {}).get("detector")
        if recorded is not None and recorded != self.cfg.detector:
            raise RuntimeError(
                f"{scene_dir.parent / 'dataset.json'}: stages.detr.detector is {recorded!r} but "
                f"this bake asks for {self.cfg.detector!r}; pass --detector {recorded} (or, for "
                "DETR, `cogrnav detector export`) so every scene uses the same detector"
            )
        if self.cfg.features == "detector":  # the resnet18 stage wrote it (onepass)
            import json

            from cogrnav.perception.onepass import files_done

            pj = scene_dir.parent / RESNET_PROVENANCE
            sha = json.loads(pj.read_text()).get("weights_sha256", "") if pj.is_file() else ""
            done = files_done(scene_dir, str(sha))
            if done is not None:
                return {**done, "one_pass": True, "seconds": round(time.perf_counter() - t0, 3)}
        models = self._models(scene_dir.parent)
        if self.cfg.detector == "oracle" and self.cfg.fuse_oracle:
            done = _fused_oracle_file(scene_dir, models["resnet_sha256"])
            if done is not None:
                return {**done, "fused": True, "seconds": round(time.perf_counter() - t0, 3)}
        return write_detections(scene_dir, meta, self.cfg, models, self.label, t0)


def _fused_oracle_file(scene_dir: Path, sha: str) -> dict[str, Any] | None:
    """``{views, detections}`` of the oracle file the ``resnet18`` stage wrote for ``scene_dir``
    with weights ``sha`` (``fuse_oracle``), or None when there is none to reuse (a dataset
    baked before fusion, other weights, or another detector's file)."""
    path = Path(scene_dir) / DETECTION_FILE
    if not path.is_file() or not sha:
        return None
    with h5py.File(path, "r") as f:
        if f.attrs.get("detector") != ORACLE_LABEL or f.attrs.get("resnet_weights_sha256") != sha:
            return None
        with SceneImages(Path(scene_dir)) as s:
            if set(f.keys()) != set(s.keys):
                return None
            n = len(s.keys)
        return {"views": n, "detections": int(sum(len(f[k]["labels"]) for k in f))}


def _detection_attrs(f: Any, label: str, categories: list[str]) -> None:
    f.attrs["detector"] = label
    f.attrs["columns"] = DETECTION_COLUMNS
    f.attrs["categories"] = ",".join(categories)


def _oracle_rows(
    s: SceneImages,
    keys: list[str],
    imgs: list[np.ndarray],
    c3: torch.Tensor,
    categories: list[str],
    min_px: int,
) -> list[dict[str, np.ndarray]]:
    """Oracle rows of a batch from its layer3 maps ``c3`` (B, 256, 14, 14)."""
    return [
        oracle_detections(  # width, height of the stored image
            s.boxes(k, categories, min_px), c3[j], img.shape[1], img.shape[0]
        )
        for j, (k, img) in enumerate(zip(keys, imgs, strict=True))
    ]


def _write_rows(f: Any, keys: list[str], rows: list[dict[str, np.ndarray]]) -> int:
    """One group per key; returns the number of detections written."""
    n = 0
    for k, r in zip(keys, rows, strict=True):
        g = f.create_group(k)
        for name, arr in r.items():
            g.create_dataset(name, data=arr)
        n += len(r["labels"])
    return n


def write_detections(
    scene_dir: Path,
    meta: dict[str, Any],
    cfg: PerceptionConfig,
    models: dict[str, Any],
    label: str,
    t0: float | None = None,
) -> dict[str, Any]:
    """Detect in every view of ``scene_dir`` and write its detection file atomically.

    ``models`` holds ``resnet`` (oracle) or ``detr`` + ``image_size`` (DETR), and optionally
    ``thresholds`` (a float or (C,), :func:`~cogrnav.perception.detr.export_thresholds`; default
    ``cfg.detr.score_threshold``).
    """
    from cogrnav.perception.config import DEFAULT_SCORE_THRESHOLD
    from cogrnav.perception.detr import export_rows, scene_outputs, uses_sigmoid

    t0 = time.perf_counter() if t0 is None else t0
    apply_threads(cfg.torch_threads)
    device = resolve_device(cfg.device)
    categories = list(meta["categories"])
    min_px = min_pixels_of(meta)
    bs = max(1, cfg.batch_size)
    n_det = 0
    with (
        SceneImages(scene_dir) as s,
        atomic_path(scene_dir / DETECTION_FILE) as tmp,
        h5py.File(tmp, "w") as f,
        _progress(len(s.keys), f"detr {scene_dir.name}", cfg.progress) as bar,
    ):
        _detection_attrs(f, label, categories)
        if "resnet" in models:
            f.attrs["resnet_weights_sha256"] = models.get("resnet_sha256", "")

        def batches() -> Iterator[tuple[list[str], list[dict[str, np.ndarray]]]]:
            if "resnet" in models:
                for i in range(0, len(s.keys), bs):
                    keys = s.keys[i : i + bs]
                    imgs = [s.image(k) for k in keys]
                    c3 = extract_layer3(models["resnet"], imgs, device, cfg.use_bf16(device))
                    yield keys, _oracle_rows(s, keys, imgs, c3, categories, min_px)
                return
            w, h = s.image_size()
            sig = uses_sigmoid(models["detr"])
            # Per-class thresholds chosen on val when the detector has them (export_thresholds).
            thresholds = models.get("thresholds", cfg.detr.score_threshold)
            if thresholds is None:
                thresholds = DEFAULT_SCORE_THRESHOLD
            for keys, out in scene_outputs(
                models["detr"], s, models.get("inputs", "pixels"), models["image_size"], device, bs,
                bool(models.get("bf16", False)),
            ):  # fmt: skip
                yield (
                    keys,
                    [
                        export_rows(
                            out.logits[j],
                            out.pred_boxes[j],
                            out.last_hidden_state[j],
                            w,
                            h,
                            thresholds,
                            sig,
                        )
                        for j in range(len(keys))
                    ],
                )

        for keys, rows in batches():
            n_det += _write_rows(f, keys, rows)
            bar.update(len(keys))
        n = len(s.keys)
    return {"views": n, "detections": n_det, "seconds": round(time.perf_counter() - t0, 3)}


def make_stages(cfg: PerceptionConfig) -> list[Any]:
    """The perception stages in bake order: ``resnet18`` then ``detr``."""
    return [ResNetStage(cfg), DetectionStage(cfg)]
