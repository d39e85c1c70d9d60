"""Linear probe: how useful a ResNet-18's features are on HELD-OUT rooms.

For each backbone, every sampled view is encoded like the ``resnet18`` stage does it (224 x 224
resize, ImageNet normalisation, layer4 (512, 7, 7); :func:`cogrnav.perception.resnet.extract_features`)
and global-average-pooled to 512-d; the features are standardised with the TRAIN views'
statistics. One multi-label logistic regression (full-batch L-BFGS, L2 on the weights) is fitted
on TRAIN-split views and scored on TEST-split views (unseen rooms) by average precision per
category, for two label sets:

* ``visible``: the dataset's task rule -- a gt box of the category with ``pixels >=
  visibility_min_pixels`` AND ``distance <= visibility_distance`` (what ``Done`` is judged by);
* ``presence``: a gt box with ``pixels >= visibility_min_pixels`` at any distance (what the
  self-pretraining's presence target is).

The L2 strength is chosen per label set on a held-out slice of the TRAIN views (one training room
per room type when a room type has two or more, else a random fifth of the views), never on test,
then the head is refitted on all training views. A constant score's AP equals the category's
positive rate; the ``chance`` row reports that, so a reader sees how far above chance a backbone is.
Every backbone sees the same views.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from cogrnav.categories import object_type
from cogrnav.perception.data import (
    SceneImages,
    min_pixels_of,
    resolve_device,
    split_scenes,
    to_tensor,
)
from cogrnav.perception.resnet import (
    FEATURE_SIZE,
    ResNet18,
    hf_backbone_to_resnet,
    load_state_dict_file,
    resnet_from_state_dict,
)

L2_GRID: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
"""L2 strengths tried (per output: mean BCE over views + l2 / 2 * ||w||^2; standardised inputs)."""
LABEL_SETS = ("visible", "presence")

View = tuple[str, str]  # (scene, viewpoint key)


def view_labels(
    rows: list[list[Any]], categories: list[str], min_pixels: int, max_distance: float
) -> tuple[np.ndarray, np.ndarray]:
    """(visible (C,), presence (C,)) float32 from one view's gt rows
    ``[objectId, x0, y0, x1, y1, pixels, distance]``."""
    index = {c: i for i, c in enumerate(categories)}
    visible = np.zeros(len(categories), dtype=np.float32)
    present = np.zeros(len(categories), dtype=np.float32)
    for r in rows:
        c = index.get(object_type(str(r[0])))
        if c is None or int(r[5]) < min_pixels:
            continue
        present[c] = 1.0
        if float(r[6]) <= max_distance:
            visible[c] = 1.0
    return visible, present


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Non-interpolated AP (scikit-learn's ``average_precision_score``): sum over distinct score
    thresholds of (recall step) x precision; tied scores form one threshold, so a constant score
    gets AP = positive rate. NaN when there is no positive."""
    scores = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels, dtype=np.float64).ravel()
    if y.sum() <= 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    s, y = scores[order], y[order]
    last = np.r_[np.nonzero(np.diff(s))[0], len(s) - 1]  # last index of each tie group
    tp = np.cumsum(y)[last]
    fp = (last + 1) - tp
    precision = tp / (tp + fp)
    recall = tp / tp[-1]
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def _list_views(root: Path, scenes: list[str]) -> list[View]:
    views: list[View] = []
    for name in scenes:
        with SceneImages(root / name) as s:
            views.extend((name, k) for k in s.keys)
    return views


def sample_views(root: Path, scenes: list[str], n: int, rng: np.random.Generator) -> list[View]:
    """``n`` views drawn uniformly without replacement from all views of ``scenes`` (all of them
    if there are fewer), in (scene, key) order."""
    views = _list_views(root, scenes)
    if n >= len(views):
        return views
    idx = np.sort(rng.choice(len(views), size=n, replace=False))
    return [views[i] for i in idx]


def _backbone(sd: dict[str, Tensor]) -> ResNet18:
    """A ResNet18 from a torchvision-layout state dict, strict; a missing ``fc`` (e.g. from
    :func:`hf_backbone_to_resnet`) gets a dummy one, as the probe never uses ``fc``."""
    if "fc.weight" not in sd:
        sd = {**sd, "fc.weight": torch.zeros(1, 512), "fc.bias": torch.zeros(1)}
    return resnet_from_state_dict(sd)


def random_state_dict(seed: int) -> dict[str, Tensor]:
    """A randomly initialised ResNet18's state dict (torchvision's init; seeded)."""
    g = torch.random.get_rng_state()
    try:
        torch.manual_seed(seed)
        return ResNet18(num_classes=1).state_dict()
    finally:
        torch.random.set_rng_state(g)


def load_backbone_file(path: Path) -> dict[str, Tensor]:
    """A torchvision-layout ResNet-18 state dict from ``path``: a torchvision/cogrnav weights file
    (e.g. ``ROOT/weights/resnet18.pt``), or a trained transformers DETR / RT-DETR (its folder with
    ``model.safetensors``, that file, or a torch state dict of it), whose ResNet backbone is
    renamed by :func:`hf_backbone_to_resnet`."""
    path = Path(path)
    if path.is_dir():
        path = path / "model.safetensors"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    sd: dict[str, Tensor]
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        sd = load_file(str(path))
    else:
        obj = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(obj, dict) and any(
            k.endswith("embedder.embedder.convolution.weight") for k in obj
        ):
            sd = obj
        else:
            return load_state_dict_file(path)
    suffix = "model.embedder.embedder.convolution.weight"
    hits = [k for k in sd if k.endswith(suffix)]
    if "conv1.weight" in sd:
        return sd
    if len(hits) != 1:
        raise ValueError(
            f"{path}: neither a torchvision ResNet-18 state dict nor a transformers detector with "
            f"one ResNet backbone (found {len(hits)} keys ending in {suffix!r})"
        )
    prefix = hits[0][: -len(suffix)]
    sub = {k[len(prefix) :]: v for k, v in sd.items() if k.startswith(prefix + "model.")}
    return hf_backbone_to_resnet(sub)


def _labels(
    root: Path, views: list[View], categories: list[str], min_px: int, max_d: float
) -> dict[str, np.ndarray]:
    gts: dict[str, dict[str, list[list[Any]]]] = {}
    vis, pres = [], []
    for scene, key in views:
        if scene not in gts:
            gts[scene] = json.loads((root / scene / "gt_boxes.json").read_text())
        v, p = view_labels(gts[scene].get(key, []), categories, min_px, max_d)
        vis.append(v)
        pres.append(p)
    c = len(categories)
    return {
        "visible": np.stack(vis) if vis else np.zeros((0, c), np.float32),
        "presence": np.stack(pres) if pres else np.zeros((0, c), np.float32),
    }


@torch.no_grad()
def pooled_features(
    models: dict[str, ResNet18],
    root: Path,
    views: list[View],
    device: torch.device,
    bf16: bool,
    batch_size: int = 32,
    seconds: dict[str, float] | None = None,
) -> dict[str, np.ndarray]:
    """name -> (N, 512) float32: layer4 at 224 px (the stage's preprocessing), averaged over the
    7 x 7 grid. Each image is decoded and resized once for all models; ``seconds`` collects each
    model's forward time."""
    out: dict[str, list[np.ndarray]] = {n: [] for n in models}
    seconds = {} if seconds is None else seconds
    by_scene: dict[str, list[str]] = {}
    for scene, key in views:
        by_scene.setdefault(scene, []).append(key)
    for scene, keys in by_scene.items():
        with SceneImages(root / scene) as s:
            for i in range(0, len(keys), batch_size):
                x = to_tensor([s.image(k) for k in keys[i : i + batch_size]], FEATURE_SIZE).to(
                    device
                )
                if bf16:
                    x = x.contiguous(memory_format=torch.channels_last)
                for name, model in models.items():
                    t0 = time.perf_counter()
                    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                        c4 = model.features(x)[1]
                    out[name].append(c4.float().mean(dim=(2, 3)).cpu().numpy())
                    seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0
    return {n: (np.concatenate(v) if v else np.zeros((0, 512), np.float32)) for n, v in out.items()}


def fit_logistic(
    x: np.ndarray, y: np.ndarray, l2: float, max_iter: int = 500
) -> tuple[np.ndarray, np.ndarray]:
    """Multi-label logistic regression by full-batch L-BFGS (float64): minimises, per output k,
    mean BCE over the rows + ``l2`` / 2 * ||w_k||^2 (bias unregularised). Returns (W (D, K), b (K,))."""
    xt = torch.from_numpy(np.asarray(x, dtype=np.float64))
    yt = torch.from_numpy(np.asarray(y, dtype=np.float64))
    p = yt.mean(0).clamp(1e-4, 1 - 1e-4)
    w = torch.zeros(xt.shape[1], yt.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.log(p / (1 - p)).clone().requires_grad_(True)
    opt = torch.optim.LBFGS(
        [w, b],
        lr=1.0,
        max_iter=max_iter,
        tolerance_grad=1e-7,
        tolerance_change=1e-10,
        history_size=20,
        line_search_fn="strong_wolfe",
    )

    def closure() -> Tensor:
        opt.zero_grad()
        logits = xt @ w + b
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, yt, reduction="none")
        loss = bce.mean(0).sum() + 0.5 * l2 * (w * w).sum()
        loss.backward()  # type: ignore[no-untyped-call]
        return loss

    opt.step(closure)  # type: ignore[no-untyped-call]
    return w.detach().numpy(), b.detach().numpy()


def _aps(scores: np.ndarray, y: np.ndarray) -> list[float]:
    return [average_precision(scores[:, c], y[:, c]) for c in range(y.shape[1])]


def _macro(aps: list[float]) -> float:
    vals = [a for a in aps if not np.isnan(a)]
    return float(np.mean(vals)) if vals else float("nan")


def _selection_split(
    views: list[View], meta: dict[str, Any], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(fit index, val index, held-out scenes) for choosing L2 among the TRAIN views.

    One scene per room type with >= 2 sampled scenes is held out (rooms unseen by the fit, like
    the test split); when no room type has two, a random fifth of the views.
    """
    scenes = sorted({s for s, _ in views})
    types = meta.get("scene_room_types", {})
    by_type: dict[str, list[str]] = {}
    for s in scenes:
        by_type.setdefault(str(types.get(s, "?")), []).append(s)
    held = sorted(str(rng.choice(v)) for _, v in sorted(by_type.items()) if len(v) >= 2)
    n = len(views)
    if held:
        is_val = np.array([s in held for s, _ in views])
    else:
        is_val = np.zeros(n, dtype=bool)
        is_val[rng.choice(n, size=max(1, n // 5), replace=False)] = True
    return np.nonzero(~is_val)[0], np.nonzero(is_val)[0], held


def _standardise(train: np.ndarray, *others: np.ndarray) -> list[np.ndarray]:
    mu = train.mean(0, keepdims=True)
    sd = np.maximum(train.std(0, keepdims=True), 1e-6)
    return [(a - mu) / sd for a in (train, *others)]


def probe(
    root: Path,
    state_dicts: dict[str, dict[str, Tensor]],
    train_views: int = 4000,
    test_views: int = 2000,
    seed: int = 0,
    device: str | torch.device = "cpu",
    bf16: bool = False,
    batch_size: int = 32,
    l2_grid: tuple[float, ...] = L2_GRID,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Linear-probe each backbone in ``state_dicts`` (name -> torchvision-layout state dict) on the
    dataset at ``root``; see the module docstring. Returns a JSON-ready dict: the views and labels
    used, ``chance`` and per backbone ``backbones[name][label_set]`` with ``macro_ap`` (mean over
    categories with a positive in the test views), ``per_category`` AP (null = no positive), the
    chosen ``l2`` and the validation macro AP per tried L2, and ``seconds``.
    """
    t_all = time.perf_counter()
    root = Path(root)
    dev = resolve_device(device) if isinstance(device, str) else device
    meta = json.loads((root / "dataset.json").read_text())
    categories = list(meta["categories"])
    min_px = min_pixels_of(meta)
    max_d = float(meta.get("visibility_distance", 1.5))
    train_scenes = split_scenes(meta, "train")
    test_scenes = split_scenes(meta, "test")
    if not train_scenes or not test_scenes:
        raise ValueError(f"{root / 'dataset.json'}: the probe needs train and test scenes")
    rng = np.random.default_rng(seed)
    tr_views = sample_views(root, train_scenes, train_views, rng)
    te_views = sample_views(root, test_scenes, test_views, rng)
    fit_idx, val_idx, held = _selection_split(tr_views, meta, rng)
    y_tr = _labels(root, tr_views, categories, min_px, max_d)
    y_te = _labels(root, te_views, categories, min_px, max_d)

    def note(msg: str) -> None:
        if log is not None:
            log(msg)

    note(
        f"probe: {len(tr_views)} train views ({len(train_scenes)} rooms), {len(te_views)} test views"
    )
    models: dict[str, ResNet18] = {}
    load_s: dict[str, float] = {}
    for name, sd in state_dicts.items():
        t0 = time.perf_counter()
        m = _backbone(sd).to(dev).eval()
        if bf16:
            m.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        models[name] = m
        load_s[name] = time.perf_counter() - t0
    fwd_s: dict[str, float] = {}
    t0 = time.perf_counter()
    f_tr = pooled_features(models, root, tr_views, dev, bf16, batch_size, fwd_s)
    f_te = pooled_features(models, root, te_views, dev, bf16, batch_size, fwd_s)
    decode_s = time.perf_counter() - t0 - sum(fwd_s.values())
    note(f"probe: features in {time.perf_counter() - t0:.1f} s")

    def per_cat(aps: list[float]) -> dict[str, float | None]:
        return {
            c: (None if np.isnan(a) else round(a, 5)) for c, a in zip(categories, aps, strict=True)
        }

    result: dict[str, Any] = {
        "dataset": str(root),
        "seed": seed,
        "feature": "ResNet-18 layer4 at 224x224 (stage preprocessing), global-average-pooled to 512",
        "head": "multi-label logistic regression, full-batch L-BFGS, L2 chosen on held-out train rooms",
        "bf16": bool(bf16),
        "device": str(dev),
        "categories": categories,
        "min_pixels": min_px,
        "visibility_distance": max_d,
        "train_scenes": sorted({s for s, _ in tr_views}),
        "test_scenes": sorted({s for s, _ in te_views}),
        "train_views": len(tr_views),
        "test_views": len(te_views),
        "l2_selection": {
            "held_out_scenes": held,
            "fit_views": len(fit_idx),
            "val_views": len(val_idx),
            "grid": list(l2_grid),
        },
        "positives": {
            ls: {
                "train": dict(zip(categories, y_tr[ls].sum(0).astype(int).tolist(), strict=True)),
                "test": dict(zip(categories, y_te[ls].sum(0).astype(int).tolist(), strict=True)),
            }
            for ls in LABEL_SETS
        },
        "chance": {},
        "backbones": {},
    }
    for ls in LABEL_SETS:
        const = np.zeros_like(y_te[ls])
        aps = _aps(const, y_te[ls])
        result["chance"][ls] = {"macro_ap": _macro(aps), "per_category": per_cat(aps)}

    for name in models:
        t_fit = time.perf_counter()
        row: dict[str, Any] = {}
        # L2 selection: standardise with the fit part's statistics, score the held-out rooms.
        a_fit, a_val = _standardise(f_tr[name][fit_idx], f_tr[name][val_idx])
        val_ap: dict[str, dict[float, float]] = {ls: {} for ls in LABEL_SETS}
        ys_fit = np.concatenate([y_tr[ls][fit_idx] for ls in LABEL_SETS], 1)
        c = len(categories)
        for l2 in l2_grid:
            w, b = fit_logistic(a_fit, ys_fit, l2)
            s_val = a_val @ w + b
            for j, ls in enumerate(LABEL_SETS):
                val_ap[ls][l2] = _macro(_aps(s_val[:, j * c : (j + 1) * c], y_tr[ls][val_idx]))
        a_tr, a_te = _standardise(f_tr[name], f_te[name])
        for ls in LABEL_SETS:
            scored = {k: v for k, v in val_ap[ls].items() if not np.isnan(v)}
            best = max(scored, key=lambda k: (scored[k], k)) if scored else l2_grid[-1]
            w, b = fit_logistic(a_tr, y_tr[ls], best)
            aps = _aps(a_te @ w + b, y_te[ls])
            row[ls] = {
                "macro_ap": _macro(aps),
                "per_category": per_cat(aps),
                "l2": best,
                "val_macro_ap": {str(k): round(v, 5) for k, v in val_ap[ls].items()},
            }
        fit_s = time.perf_counter() - t_fit
        row["seconds"] = {
            "load": round(load_s[name], 3),
            "features": round(fwd_s.get(name, 0.0), 3),
            "fit": round(fit_s, 3),
            "total": round(load_s[name] + fwd_s.get(name, 0.0) + fit_s, 3),
        }
        result["backbones"][name] = row
        note(
            f"probe: {name}: macro AP visible {row['visible']['macro_ap']:.4f}, "
            f"presence {row['presence']['macro_ap']:.4f}"
        )
    result["seconds"] = {
        "decode": round(decode_s, 3),
        "total": round(time.perf_counter() - t_all, 3),
    }
    return result


def markdown_table(result: dict[str, Any]) -> str:
    """The probe result as a markdown table: backbone, macro AP visible / presence, seconds."""
    n_vis = sum(1 for v in result["chance"]["visible"]["per_category"].values() if v is not None)
    n_pre = sum(1 for v in result["chance"]["presence"]["per_category"].values() if v is not None)
    lines = [
        f"| backbone | macro AP visible ({n_vis} cat.) | macro AP presence ({n_pre} cat.) | seconds |",
        "|---|---:|---:|---:|",
        f"| chance (positive rate) | {result['chance']['visible']['macro_ap']:.4f} | "
        f"{result['chance']['presence']['macro_ap']:.4f} | — |",
    ]
    for name, row in result["backbones"].items():
        lines.append(
            f"| {name} | {row['visible']['macro_ap']:.4f} | {row['presence']['macro_ap']:.4f} | "
            f"{row['seconds']['total']:.1f} |"
        )
    lines.append(
        f"\n{result['train_views']} train / {result['test_views']} test views; macro AP over the "
        "categories with a positive in the test views; seconds = this backbone's forward passes "
        "+ probe fits (image decoding is shared)."
    )
    return "\n".join(lines)
