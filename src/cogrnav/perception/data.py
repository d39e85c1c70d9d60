"""Reading a baked scene's images and ground-truth boxes for the perception stages.

Inputs per scene folder (written by the ``world`` stage, docs/dataset-format.md):
``images.hdf5`` (per viewpoint key a uint8 1-D array of encoded JPEG/PNG bytes) and
``gt_boxes.json`` (key -> ``[[objectId, x0, y0, x1, y1, pixels, distance], ...]``, x1/y1 exclusive).
Images are decoded with Pillow directly so this module depends on nothing but the file format.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from PIL import Image
from torch import Tensor

from cogrnav.categories import object_type

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def decode_image(data: np.ndarray | bytes) -> np.ndarray:
    """Encoded JPEG/PNG bytes -> (H, W, 3) uint8 RGB."""
    raw = data.tobytes() if isinstance(data, np.ndarray) else data
    with Image.open(io.BytesIO(raw)) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


def to_tensor(images: list[np.ndarray], size: int) -> Tensor:
    """(H, W, 3) uint8 images -> (B, 3, size, size) float32, resized (bilinear) and ImageNet-normalised.

    Pillow does the resize so the result is bit-identical across runs and machines.
    """
    out = np.empty((len(images), size, size, 3), dtype=np.float32)
    for i, img in enumerate(images):
        if img.shape[0] != size or img.shape[1] != size:
            img = np.asarray(Image.fromarray(img).resize((size, size), Image.Resampling.BILINEAR))
        out[i] = img
    t = torch.from_numpy(out).permute(0, 3, 1, 2).div_(255.0)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return ((t - mean) / std).contiguous()


@dataclass
class GtBoxes:
    """Ground-truth detections of the dataset's categories in one view.

    ``labels`` index the dataset's ``categories``; ``boxes`` are xyxy pixels (x1/y1 exclusive);
    rows are sorted by pixel count, largest first (so the first row of a class is its most
    visible instance).
    """

    labels: np.ndarray  # (K,) int64
    boxes: np.ndarray  # (K, 4) float32
    pixels: np.ndarray  # (K,) int64
    object_ids: list[str]


def category_boxes(rows: list[list[Any]], categories: list[str], min_pixels: int) -> GtBoxes:
    """The gt rows whose object type is a dataset category and which cover >= ``min_pixels``.

    Distance is ignored on purpose: a detector sees far objects too; the 1.5 m rule is about
    task success, not about perception.
    """
    index = {c: i for i, c in enumerate(categories)}
    keep = [r for r in rows if object_type(str(r[0])) in index and int(r[5]) >= min_pixels]
    keep.sort(key=lambda r: -int(r[5]))
    return GtBoxes(
        labels=np.array([index[object_type(str(r[0]))] for r in keep], dtype=np.int64),
        boxes=np.array([r[1:5] for r in keep], dtype=np.float32).reshape(-1, 4),
        pixels=np.array([r[5] for r in keep], dtype=np.int64),
        object_ids=[str(r[0]) for r in keep],
    )


class SceneImages:
    """One scene's images and gt boxes, opened lazily (use as a context manager).

    ``keys`` is the sorted list of viewpoint keys present in images.hdf5.
    """

    def __init__(self, scene_dir: Path) -> None:
        self.scene_dir = Path(scene_dir)
        path = self.scene_dir / "images.hdf5"
        if not path.exists():
            raise FileNotFoundError(
                f"{path}: missing; the perception stages need the world stage's images "
                "(re-run `cogrnav bake` so the world stage writes them)."
            )
        self._h5 = h5py.File(path, "r")
        self.keys: list[str] = sorted(self._h5.keys())
        self.width = int(self._h5.attrs.get("width", 0)) or None
        self.height = int(self._h5.attrs.get("height", 0)) or None
        self._gt: dict[str, list[list[Any]]] | None = None

    def image(self, key: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB of one view."""
        data = np.asarray(self._h5[key][()])
        # Encoded bytes (ours), or the lineage's raw (H, W, 3) frames (SAVN's images.hdf5).
        img = data.astype(np.uint8) if data.ndim == 3 else decode_image(data)
        if self.width is None:
            self.height, self.width = img.shape[:2]
        return img

    def image_size(self) -> tuple[int, int]:
        """(width, height) of the stored images."""
        if self.width is None or self.height is None:
            self.image(self.keys[0])
        assert self.width is not None and self.height is not None
        return self.width, self.height

    @property
    def gt(self) -> dict[str, list[list[Any]]]:
        """The scene's gt_boxes.json (read on first use)."""
        if self._gt is None:
            path = self.scene_dir / "gt_boxes.json"
            if not path.exists():
                raise FileNotFoundError(
                    f"{path}: missing; it is written by the world stage (re-run `cogrnav bake`)."
                )
            self._gt = json.loads(path.read_text())
        return self._gt

    def boxes(self, key: str, categories: list[str], min_pixels: int) -> GtBoxes:
        if key not in self.gt:
            raise KeyError(f"{self.scene_dir / 'gt_boxes.json'}: no entry for view {key!r}")
        return category_boxes(self.gt[key], categories, min_pixels)

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> SceneImages:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def split_scenes(
    meta: dict[str, Any], split: str, scene_names: list[str] | None = None
) -> list[str]:
    """Scenes of ``split`` in dataset.json (restricted to ``scene_names`` when given)."""
    names = list(meta.get("splits", {}).get(split, []))
    if scene_names is not None:
        wanted = set(scene_names)
        names = [n for n in names if n in wanted]
    return names


def min_pixels_of(meta: dict[str, Any]) -> int:
    """dataset.json ``visibility_min_pixels`` (AI2-THOR-like default: 20 px at 300x300)."""
    if "visibility_min_pixels" in meta:
        return int(meta["visibility_min_pixels"])
    w, h = meta.get("image_size", [300, 300])
    return max(1, round(20 * w * h / (300 * 300)))


def apply_threads(n: int) -> None:
    """Set torch's intra-op thread count when ``n`` > 0 (PerceptionConfig.torch_threads)."""
    if n > 0 and torch.get_num_threads() != n:
        torch.set_num_threads(n)


def resolve_device(name: str) -> torch.device:
    """``auto`` / ``cpu`` / ``cuda`` as a torch device (:func:`cogrnav.device.resolve_device`);
    a clear error when CUDA was asked for but is absent."""
    from cogrnav.device import resolve_device as _resolve

    return _resolve(name)
