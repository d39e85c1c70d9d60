"""Online detectors: one frame -> rows in the ``detr_features_22cls.hdf5`` layout.

Every detector returns ``features (K,256) f16, scores (K,) f32, labels (K,) i64, bboxes (K,4)
f32`` (xyxy in pixels of the frame), exactly what the bake writes per view, so
:func:`cogrnav.deploy.agent.rows_to_slots` turns them into the env's slots.

* ``oracle``: ground truth from the renderer's id buffer (simulator only) with the bake's code
  (:func:`cogrnav.render.annotate.annotate`, :func:`cogrnav.perception.data.category_boxes`,
  :func:`cogrnav.perception.oracle.oracle_detections` on the frame's layer3 map).
* ``dataset``: the DETR the dataset trained (``ROOT/weights/detr/``), run by
  :func:`cogrnav.perception.detr.forward_detr` / :func:`~cogrnav.perception.detr.export_rows`
  on pixels or on the frame's float16 ResNet-18 map, whichever it was trained on.
* ``hf:FOLDER``: a ``transformers`` DETR trained on COCO, saved locally (``save_pretrained``),
  e.g. ``facebook/detr-resnet-50``. Its COCO classes are mapped to the family's categories by
  :data:`COCO_TO_CATEGORY`; categories COCO lacks get no detections, and a target COCO lacks is
  refused with a message (:func:`coco_coverage`).
* ``none``: no detections (an ablation; the policy then sees only the ResNet-18 map).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from cogrnav.categories import Family
from cogrnav.errors import DataError, UsageError
from cogrnav.offline.reader import OfflineDataset

COCO_TO_CATEGORY: dict[str, tuple[str, ...]] = {
    # COCO label (DetrConfig.id2label of facebook/detr-resnet-50) -> family categories, first
    # one present in the family wins. "~" marks an approximate match in the comments.
    "book": ("Book",),
    "bowl": ("Bowl",),
    "cell phone": ("CellPhone",),
    "chair": ("Chair", "ArmChair"),
    "refrigerator": ("Fridge",),
    "laptop": ("Laptop",),
    "microwave": ("Microwave",),
    "sink": ("Sink",),
    "toaster": ("Toaster",),
    "tv": ("Television",),
    "remote": ("RemoteControl",),
    "clock": ("AlarmClock",),  # ~ any clock
    "oven": ("StoveBurner",),  # ~ the stove's oven front
    "potted plant": ("HousePlant",),
    "cup": ("Mug",),  # ~ any cup
    "vase": ("Vase",),
    "apple": ("Apple",),
    "baseball bat": ("BaseballBat",),
    "sports ball": ("BasketBall",),  # ~ any ball
    "bottle": ("SprayBottle",),  # ~ any bottle
    "bed": ("Bed",),
    "couch": ("Sofa",),
    "dining table": ("DiningTable",),
}
"""COCO class -> the family category it stands for (documented in README "Deploy on a robot")."""


def coco_coverage(family: Family) -> tuple[dict[str, str], list[str]]:
    """``({coco label: category}, [categories COCO lacks])`` for ``family``."""
    mapping: dict[str, str] = {}
    for coco, cats in COCO_TO_CATEGORY.items():
        for c in cats:
            if c in family.categories:
                mapping[coco] = c
                break
    covered = set(mapping.values())
    return mapping, [c for c in family.categories if c not in covered]


def _empty_rows() -> dict[str, np.ndarray]:
    return {
        "features": np.zeros((0, 256), np.float16),
        "scores": np.zeros(0, np.float32),
        "labels": np.zeros(0, np.int64),
        "bboxes": np.zeros((0, 4), np.float32),
    }


class NoDetector:
    kind = "none"

    def __init__(self) -> None:
        self.info: dict[str, Any] = {"kind": self.kind}

    def supports(self, target: str) -> None:
        return None

    def detect(
        self, rgb: np.ndarray, layer3: Tensor, visual: np.ndarray, ids: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        return _empty_rows()


class OracleDetector:
    """Ground-truth boxes from the id buffer (simulator only): the bake's oracle, online.

    ``scene`` must be set (:meth:`set_scene`) to the scene the frame was rendered from.
    """

    kind = "oracle"

    def __init__(self, categories: list[str], min_pixels: int) -> None:
        self.categories = list(categories)
        self.min_pixels = int(min_pixels)
        self.scene: Any = None
        self.camera: tuple[float, float, float] | None = None  # (x, y, z) for distances
        self.info: dict[str, Any] = {"kind": self.kind, "min_pixels": self.min_pixels}

    def set_scene(self, scene: Any, camera: tuple[float, float, float] | None = None) -> None:
        self.scene = scene
        self.camera = camera

    def supports(self, target: str) -> None:
        return None

    def gt_rows(self, ids: np.ndarray) -> list[list[Any]]:
        """``gt_boxes.json`` rows of one id buffer (as the world stage writes them)."""
        from cogrnav.render.annotate import annotate

        x, y, z = self.camera if self.camera is not None else (0.0, None, 0.0)
        ann = annotate(self.scene, ids, x, z, 0.0, 0.0, y)
        return [
            [a["object_id"], *[int(v) for v in a["box"]], int(a["pixels"]), float(a["distance"])]
            for a in ann
        ]

    def detect(
        self, rgb: np.ndarray, layer3: Tensor, visual: np.ndarray, ids: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        from cogrnav.perception.data import category_boxes
        from cogrnav.perception.oracle import oracle_detections

        if ids is None or self.scene is None:
            raise UsageError(
                "the oracle detector reads the simulator's object-id buffer; on real frames use "
                "--detector dataset (the dataset's DETR) or --detector hf:FOLDER (a COCO DETR)"
            )
        gt = category_boxes(self.gt_rows(ids), self.categories, self.min_pixels)
        return oracle_detections(gt, layer3, rgb.shape[1], rgb.shape[0])


class DetrDetector:
    """A ``transformers`` DETR: the dataset's (labels = categories) or a COCO one (mapped)."""

    def __init__(
        self,
        model: Any,
        inputs: str,
        image_size: int,
        threshold: float | np.ndarray,
        device: torch.device,
        kind: str,
        category_of_label: np.ndarray | None = None,
        num_categories: int = 0,
        missing: list[str] | None = None,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.model = model.eval()
        self.inputs = inputs
        self.image_size = int(image_size)
        # One for every class, or (C,) per category (the dataset detector's chosen ones).
        self.threshold: float | np.ndarray = (
            np.asarray(threshold, dtype=np.float64) if np.ndim(threshold) else float(threshold)  # type: ignore[arg-type]
        )
        self.device = device
        self.kind = kind
        self.category_of_label = category_of_label  # (L,) category index or -1 (COCO models)
        self.num_categories = num_categories
        self.missing = list(missing or [])
        self.info = {"kind": kind, "inputs": inputs, "image_size": image_size, **(info or {})}
        t = self.threshold
        self.info["threshold"] = (
            [None if np.isinf(v) else float(v) for v in t] if isinstance(t, np.ndarray) else t
        )

    def supports(self, target: str) -> None:
        if target in self.missing:
            raise UsageError(
                f"target {target!r} has no COCO class, so the COCO DETR ({self.info.get('path')}) "
                f"can never detect it (COCO lacks: {', '.join(self.missing)}); use the dataset's "
                "detector (--detector dataset) or pick a target COCO covers"
            )

    def _category_logits(self, logits: Tensor) -> Tensor:
        """COCO logits (Q, L+1) -> (Q, C+1) whose softmax is each category's probability (the
        sum over its COCO classes) and the rest as "no object"; export_rows then applies."""
        assert self.category_of_label is not None
        probs = logits.float().softmax(-1)[:, :-1]  # (Q, L)
        cat = torch.as_tensor(self.category_of_label, device=probs.device)
        out = probs.new_zeros((probs.shape[0], self.num_categories + 1))
        ok = cat >= 0
        out[:, :-1].index_add_(1, cat[ok], probs[:, ok])
        out[:, -1] = (1.0 - out[:, :-1].sum(-1)).clamp_min(0.0)
        return out.clamp_min(1e-12).log()

    @torch.no_grad()
    def detect(
        self, rgb: np.ndarray, layer3: Tensor, visual: np.ndarray, ids: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        from cogrnav.perception.data import to_tensor
        from cogrnav.perception.detr import export_rows, forward_detr, uses_sigmoid

        if self.inputs == "resnet18_maps":
            x = torch.from_numpy(visual[None]).to(self.device)  # the stored float16 map
        else:
            x = to_tensor([rgb], self.image_size).to(self.device)
        out = forward_detr(self.model, x, self.inputs)
        logits = out.logits[0]
        # A COCO model's logits become softmax-style per-category logits; the dataset's own
        # detector may be a sigmoid family (RT-DETR).
        sigmoid = self.category_of_label is None and uses_sigmoid(self.model)
        if self.category_of_label is not None:
            logits = self._category_logits(logits)
        return export_rows(
            logits,
            out.pred_boxes[0],
            out.last_hidden_state[0],
            rgb.shape[1],
            rgb.shape[0],
            self.threshold,
            sigmoid,
        )


def _load_hf(folder: Path, device: torch.device) -> Any:
    from transformers import DetrForObjectDetection

    from cogrnav.perception.detr import _quiet_transformers

    if not (folder / "config.json").is_file():
        raise DataError(
            f"{folder}: no config.json; save a transformers DETR there first, e.g. "
            "DetrForObjectDetection.from_pretrained('facebook/detr-resnet-50')"
            ".save_pretrained(FOLDER) on a machine with internet"
        )
    with _quiet_transformers():
        model: Any = DetrForObjectDetection.from_pretrained(folder, local_files_only=True)
    return model.to(device).eval()


def make_detector(
    kind: str,
    ds: OfflineDataset,
    resnet: Any,
    device: torch.device,
    threshold: float | None = None,
    image_size: int | None = None,
) -> Any:
    """The online detector named by ``kind`` (see the module doc)."""
    from cogrnav.perception.data import min_pixels_of

    family = ds.family
    if kind == "none":
        return NoDetector()
    if kind == "oracle":
        return OracleDetector(list(family.categories), min_pixels_of(ds.meta))
    if kind == "dataset":
        from cogrnav.perception.detr import DETR_WEIGHTS, export_thresholds, inputs_of, load_detr

        try:
            model, prov = load_detr(ds.root / DETR_WEIGHTS, device)
        except FileNotFoundError as e:
            raise DataError(
                f"{e}; this dataset has no trained DETR (--detector dataset needs "
                "`cogrnav detector train --data ROOT`)"
            ) from None
        cfg = prov.get("config", {})
        # The export's own thresholds (per class, chosen on val), so the robot sees what the
        # agent was trained on; --threshold sets one for every class.
        thr, how = export_thresholds(prov, list(family.categories), threshold)
        return DetrDetector(
            model,
            inputs_of(prov),
            int(image_size or cfg.get("image_size", 224)),
            thr,
            device,
            "detr",
            info={"path": str(ds.root / DETR_WEIGHTS), "eval": prov.get("eval"), "thresholds": how},
        )
    if kind.startswith("hf:"):
        folder = Path(kind[3:])
        model = _load_hf(folder, device)
        mapping, missing = coco_coverage(family)
        id2label = {int(k): str(v) for k, v in model.config.id2label.items()}
        n = int(model.config.num_labels)
        cat = np.full(n, -1, np.int64)
        for i, name in id2label.items():
            if i < n and name in mapping:
                cat[i] = family.categories.index(mapping[name])
        if (cat >= 0).sum() == 0:
            raise DataError(
                f"{folder}: none of its labels ({', '.join(list(id2label.values())[:8])}, ...) "
                "is a COCO class of the mapping; is it a COCO DETR?"
            )
        return DetrDetector(
            model,
            "pixels",
            int(image_size or 512),
            0.5 if threshold is None else float(threshold),
            device,
            "hf",
            cat,
            len(family.categories),
            missing,
            info={"path": str(folder), "coco_mapping": mapping, "coco_lacks": missing},
        )
    raise UsageError(
        f"--detector {kind!r}: choose auto, oracle (simulator), dataset (the dataset's DETR), "
        "hf:FOLDER (a local transformers COCO DETR) or none"
    )
