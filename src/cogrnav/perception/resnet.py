"""ResNet-18 in plain torch with torchvision's module names, plus its self-pretraining.

The paper encodes each RGB frame with a pre-trained ResNet-18 into a (512, 7, 7) map (§III-C). The
lineage stores that map per viewpoint in ``resnet18_featuremap.hdf5``. torchvision does not import
in this environment, so the network is written here with *exactly* torchvision's parameter names
(``conv1``, ``bn1``, ``layer1..4.{0,1}.conv1/bn1/conv2/bn2/downsample.0/1``, ``fc``): a
torchvision / ImageNet state dict loads with ``strict=True``.

ImageNet weights cannot be downloaded here. Without a user-supplied file the backbone is trained
on the baked *training* scenes with a multi-label task (which of the family's categories are
visible in this image, from the object-id buffers' gt boxes; BCE). The weights' origin is recorded
in the dataset's provenance either way; random weights are never used silently.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor, nn

from cogrnav.perception.data import GtBoxes, SceneImages, to_tensor

PretrainTask = Literal["presence", "presence+grid", "centers"]
PRETRAIN_TASKS: tuple[str, ...] = ("presence", "presence+grid", "centers")
TASK_DESCRIPTIONS = {
    "presence": "multi-label category presence (BCE) from gt_boxes.json",
    "presence+grid": "multi-label category presence (BCE) + per-cell category occupancy of the "
    "layer4 grid (1x1-conv head, BCE) from gt_boxes.json",
    "centers": "dense object centres at stride 8 (CenterNet focal heatmap + log size) from "
    "gt_boxes.json",
}
"""The provenance's ``task`` text per ``PerceptionConfig.pretrain_task``."""

FEATURE_SIZE = 224
"""Input size for the stored feature maps: 224 x 224 -> (512, 7, 7), as in the lineage."""


class BasicBlock(nn.Module):
    """torchvision's ResNet BasicBlock (same attribute names, same arithmetic)."""

    expansion = 1

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample: nn.Sequential | None = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """ResNet-18 (He et al. 2016) with torchvision's names; ``fc`` has ``num_classes`` outputs.

    ``features(x)`` returns the layer3 (B, 256, H/16, W/16) and layer4 (B, 512, H/32, W/32) maps;
    at 224 x 224 input the latter is the lineage's (512, 7, 7).
    """

    def __init__(self, num_classes: int = 1000) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = nn.Sequential(BasicBlock(64, 64), BasicBlock(64, 64))
        self.layer2 = nn.Sequential(BasicBlock(64, 128, 2), BasicBlock(128, 128))
        self.layer3 = nn.Sequential(BasicBlock(128, 256, 2), BasicBlock(256, 256))
        self.layer4 = nn.Sequential(BasicBlock(256, 512, 2), BasicBlock(512, 512))
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(512, num_classes)
        # torchvision's initialisation: Kaiming-normal convs, unit BN, and (zero_init_residual=False).
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def layer2_features(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) normalised -> layer2 (B, 128, H/8, W/8)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer2(self.layer1(x))  # type: ignore[no-any-return]

    def layer3_features(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) normalised -> layer3 (B, 256, H/16, W/16)."""
        return self.layer3(self.layer2_features(x))  # type: ignore[no-any-return]

    def features(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """(B, 3, H, W) normalised -> (layer3 (B, 256, H/16, W/16), layer4 (B, 512, H/32, W/32))."""
        c3 = self.layer3_features(x)
        return c3, self.layer4(c3)

    def forward(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) -> logits (B, num_classes)."""
        return self.fc(torch.flatten(self.avgpool(self.features(x)[1]), 1))


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_state_dict_file(path: Path) -> dict[str, Tensor]:
    """A torchvision-style ResNet-18 state dict from ``path`` (torch.load, weights_only=True).

    Accepts a bare state dict or a checkpoint dict with a ``state_dict``/``model`` entry.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"resnet_weights {path}: no such file (pass a torchvision ResNet-18 state dict, e.g. "
            "resnet18-f37072fd.pth, or leave resnet_weights unset to self-pretrain)"
        )
    obj = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(obj, dict) and "conv1.weight" not in obj:
        for k in ("state_dict", "model"):
            if isinstance(obj.get(k), dict):
                obj = obj[k]
                break
    if not isinstance(obj, dict) or "conv1.weight" not in obj:
        raise ValueError(f"resnet_weights {path}: not a torchvision ResNet-18 state dict")
    return obj


def resnet_from_state_dict(sd: dict[str, Tensor]) -> ResNet18:
    """A ResNet18 with ``sd`` loaded under strict key matching (any ``fc`` width)."""
    if "fc.weight" not in sd:
        raise ValueError("ResNet-18 state dict has no fc.weight (expected torchvision's keys)")
    model = ResNet18(num_classes=int(sd["fc.weight"].shape[0]))
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as e:
        raise ValueError(f"ResNet-18 state dict does not match torchvision's layout: {e}") from e
    return model


_HF_BN_FIELDS = ("weight", "bias", "running_mean", "running_var")
_HF_LAYER = {
    ("layer", "0", "convolution"): "conv1",
    ("layer", "0", "normalization"): "bn1",
    ("layer", "1", "convolution"): "conv2",
    ("layer", "1", "normalization"): "bn2",
    ("shortcut", "convolution"): "downsample.0",
    ("shortcut", "normalization"): "downsample.1",
}


def hf_backbone_to_resnet(sd: dict[str, Tensor]) -> dict[str, Tensor]:
    """Rename a transformers ResNet backbone state dict to torchvision's ResNet-18 names.

    The inverse of :func:`cogrnav.perception.detr.resnet_to_hf_backbone`: keys as in
    ``model.model.backbone.state_dict()`` of a transformers DETR / RT-DETR (``model.embedder...``,
    ``model.encoder.stages...``; the leading ``model.`` may be absent), so a trained detector's
    fine-tuned backbone can be loaded into :class:`ResNet18`. embedder -> conv1/bn1;
    ``stages.{s}.layers.{b}.layer.0`` -> ``layer{s+1}.{b}.conv1/bn1``, ``layer.1`` -> conv2/bn2,
    ``shortcut`` -> ``downsample.0/1``. BN step counters are dropped; there is no ``fc`` in the
    result. Any other key raises KeyError.
    """
    out: dict[str, Tensor] = {}
    for k, v in sd.items():
        parts = k.split(".")
        if parts[0] == "model":
            parts = parts[1:]
        if parts[-1] == "num_batches_tracked":
            continue
        field = parts[-1]
        if parts[:2] == ["embedder", "embedder"] and len(parts) == 4:
            if parts[2] == "convolution" and field == "weight":
                out["conv1.weight"] = v
                continue
            if parts[2] == "normalization" and field in _HF_BN_FIELDS:
                out[f"bn1.{field}"] = v
                continue
        elif parts[:2] == ["encoder", "stages"] and len(parts) >= 7 and parts[3] == "layers":
            s, b = int(parts[2]) + 1, int(parts[4])
            target = _HF_LAYER.get(tuple(parts[5:-1]))
            if target is not None:
                out[f"layer{s}.{b}.{target}.{field}"] = v
                continue
        raise KeyError(f"unexpected transformers ResNet backbone key {k!r}")
    return out


def _presence_targets(
    scenes: list[SceneImages], categories: list[str], min_pixels: int
) -> list[tuple[int, str, np.ndarray]]:
    """(scene index, key, (C,) float32 presence) for every view of every scene."""
    items = []
    for si, s in enumerate(scenes):
        for key in s.keys:
            y = np.zeros(len(categories), dtype=np.float32)
            y[s.boxes(key, categories, min_pixels).labels] = 1.0
            items.append((si, key, y))
    return items


def layer4_grid_size(image_size: int) -> int:
    """Side of ResNet-18's layer4 map for a square input: five stride-2 stages (224 -> 7, 96 -> 3)."""
    g = image_size
    for _ in range(5):
        g = (g + 1) // 2
    return g


def grid_targets(gt: GtBoxes, num_classes: int, width: int, height: int, grid: int) -> np.ndarray:
    """(C, G, G) bool: cell (i, j) is positive for class c if a box of c overlaps that cell.

    The image (``width`` x ``height``, boxes xyxy with x1/y1 exclusive) is resized to the square
    network input, so cell j spans ``[j, j + 1) * width / G`` in stored-image pixels: the boxes
    scaled to the input size and the G x G layer4 grid laid over it.
    """
    y = np.zeros((num_classes, grid, grid), dtype=bool)
    for c, (x0, y0, x1, y1) in zip(gt.labels, gt.boxes, strict=True):
        j0 = min(grid - 1, max(0, int(np.floor(x0 * grid / width))))
        j1 = min(grid - 1, max(0, int(np.ceil(x1 * grid / width)) - 1))
        i0 = min(grid - 1, max(0, int(np.floor(y0 * grid / height))))
        i1 = min(grid - 1, max(0, int(np.ceil(y1 * grid / height)) - 1))
        if j1 >= j0 and i1 >= i0:
            y[int(c), i0 : i1 + 1, j0 : j1 + 1] = True
    return y


def _pos_weight(freq: np.ndarray, device: torch.device) -> Tensor:
    """(1 - f) / f clipped to [1, 20]: the positive weighting of the presence (and grid) BCE."""
    w = np.clip((1 - freq) / np.maximum(freq, 1e-3), 1.0, 20.0).astype(np.float32)
    return torch.from_numpy(w).to(device)


def pretrain_provenance(
    task: str,
    scene_dirs: list[Path],
    views: int,
    categories: list[str],
    min_pixels: int,
    steps: int,
    batch_size: int,
    lr: float,
    image_size: int,
    seed: int,
    device: torch.device,
    curve: list[float],
    t0: float,
) -> dict[str, Any]:
    """The provenance every self-pretraining task records (``t0``: its ``perf_counter`` start)."""
    every = max(1, len(curve) // 50)
    return {
        "source": "self-pretrained",
        "task": TASK_DESCRIPTIONS[task],
        "pretrain_task": task,
        "scenes": [d.name for d in scene_dirs],
        "views": views,
        "categories": list(categories),
        "min_pixels": min_pixels,
        "steps": steps,
        "batch_size": batch_size,
        "lr": lr,
        "image_size": image_size,
        "seed": seed,
        "device": str(device),
        "loss_first": curve[0],
        "loss_last10": float(np.mean(curve[-10:])),
        "loss_curve": [round(v, 5) for v in curve[::every]],
        "seconds": round(time.perf_counter() - t0, 2),
    }


def pretrain_resnet(
    scene_dirs: list[Path],
    categories: list[str],
    min_pixels: int,
    steps: int,
    batch_size: int,
    lr: float,
    image_size: int,
    seed: int,
    device: torch.device,
    log: Any = None,
    task: str = "presence",
) -> tuple[ResNet18, dict[str, Any]]:
    """Self-pretrain ResNet-18 on multi-label category presence in the given (training) scenes.

    Each step samples ``batch_size`` views uniformly (seeded), targets = which categories have a
    gt box of >= ``min_pixels`` pixels, loss = BCE-with-logits over the C outputs of ``fc``.
    ``task = "presence+grid"`` adds a denser target: a 1x1 conv on layer4 predicts, per cell of
    the layer4 grid (G = 3 at 96 px, 7 at 224 px), which categories have a box of >= ``min_pixels``
    pixels overlapping that cell (:func:`grid_targets`); loss = presence BCE + grid BCE (mean over
    cells, positives weighted like the presence BCE). The grid head is discarded afterwards, so the
    returned model (and its state dict) has torchvision's layout either way.
    Deterministic for a given seed on a given machine/thread count. Returns the model (eval mode,
    ``fc`` of width C) and a provenance dict (data, task, steps, seed, loss curve).
    """
    if task not in PRETRAIN_TASKS:
        raise ValueError(f"pretrain_task must be one of {PRETRAIN_TASKS}, not {task!r}")
    use_grid = task == "presence+grid"
    if steps < 1:
        raise ValueError(
            "pretrain_steps must be >= 1 when no resnet_weights file is given "
            "(features from random weights are never produced silently)"
        )
    if not scene_dirs:
        raise ValueError(
            "ResNet-18 self-pretraining needs at least one TRAIN-split scene in this bake "
            "(dataset.json splits.train); bake a training scene too, or pass resnet_weights "
            "(--resnet-weights) with a torchvision ResNet-18 file"
        )
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    scenes = [SceneImages(d) for d in scene_dirs]
    try:
        items = _presence_targets(scenes, categories, min_pixels)
        if not items:
            raise ValueError(f"no views found in training scenes {[d.name for d in scene_dirs]}")
        model = ResNet18(num_classes=len(categories)).to(device)
        params = list(model.parameters())
        grid = layer4_grid_size(image_size)
        grids: np.ndarray | None = None
        head: nn.Conv2d | None = None
        if use_grid:
            # Created after the backbone, so "presence" draws the same initial weights as before.
            head = nn.Conv2d(512, len(categories), 1).to(device)
            params += list(head.parameters())
            grids = np.stack(
                [
                    grid_targets(
                        scenes[si].boxes(key, categories, min_pixels),
                        len(categories),
                        *scenes[si].image_size(),
                        grid,
                    )
                    for si, key, _ in items
                ]
            )  # (N, C, G, G) bool
        opt = torch.optim.Adam(params, lr=lr, foreach=True)
        # Positive weighting: most categories are absent from most views; without it the net
        # learns "nothing is there" first and the backbone barely moves in a short schedule.
        freq = np.stack([y for _, _, y in items]).mean(0)
        loss_fn = nn.BCEWithLogitsLoss(pos_weight=_pos_weight(freq, device))
        grid_loss_fn: nn.BCEWithLogitsLoss | None = None
        if grids is not None:
            cell_freq = grids.mean(axis=(0, 2, 3))
            grid_loss_fn = nn.BCEWithLogitsLoss(
                pos_weight=_pos_weight(cell_freq, device).view(-1, 1, 1)
            )
        curve: list[float] = []
        parts: dict[str, list[float]] = {"presence": [], "grid": []}
        model.train()
        for step in range(steps):
            idx = rng.integers(0, len(items), size=batch_size)
            imgs = [scenes[items[i][0]].image(items[i][1]) for i in idx]
            flip = rng.random() < 0.5
            if flip:  # flip the whole batch: presence labels are flip-invariant
                imgs = [np.ascontiguousarray(im[:, ::-1]) for im in imgs]
            x = to_tensor(imgs, image_size).to(device)
            y = torch.from_numpy(np.stack([items[i][2] for i in idx])).to(device)
            if head is None or grids is None or grid_loss_fn is None:
                loss = loss_fn(model(x), y)
            else:
                c4 = model.features(x)[1]
                lp = loss_fn(model.fc(torch.flatten(model.avgpool(c4), 1)), y)
                g = grids[idx]
                if flip:  # uniform cells: a flipped image's cell j is the original's G-1-j
                    g = g[..., ::-1]
                yg = torch.from_numpy(np.ascontiguousarray(g, dtype=np.float32)).to(device)
                lg = grid_loss_fn(head(c4), yg)
                loss = lp + lg
                parts["presence"].append(float(lp.detach()))
                parts["grid"].append(float(lg.detach()))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            curve.append(float(loss.detach()))
            if log is not None and (step + 1) % max(1, steps // 10) == 0:
                log(f"resnet18 pretrain step {step + 1}/{steps} loss {np.mean(curve[-10:]):.4f}")
        model.eval()
    finally:
        for s in scenes:
            s.close()
    prov = pretrain_provenance(
        task, scene_dirs, len(items), categories, min_pixels, steps, batch_size, lr,
        image_size, seed, device, curve, t0,
    )  # fmt: skip
    if use_grid:
        prov["grid_size"] = grid
        prov["loss_presence_last10"] = float(np.mean(parts["presence"][-10:]))
        prov["loss_grid_last10"] = float(np.mean(parts["grid"][-10:]))
    return model, prov


def bf16_supported(device: torch.device) -> bool:
    """True where bfloat16 convolutions are fast: CUDA, or a CPU with AMX / AVX512-BF16."""
    if device.type == "cuda":
        return True
    cpu = torch.cpu
    return bool(
        getattr(cpu, "_is_amx_tile_supported", lambda: False)()
        or getattr(cpu, "_is_avx512_bf16_supported", lambda: False)()
    )


def _inference_input(
    model: ResNet18, images: list[np.ndarray], device: torch.device, bf16: bool
) -> Tensor:
    x = to_tensor(images, FEATURE_SIZE).to(device)
    if bf16:
        # oneDNN's bf16 kernels want NHWC; the model is converted once and stays that way.
        model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        x = x.contiguous(memory_format=torch.channels_last)
    return x


@torch.no_grad()
def extract_features(
    model: ResNet18, images: list[np.ndarray], device: torch.device, bf16: bool = False
) -> tuple[Tensor, Tensor]:
    """(H, W, 3) uint8 images -> (layer3 (B,256,14,14), layer4 (B,512,7,7)) float32 on CPU.

    The image is resized to 224 x 224 first (the lineage's input size). With ``bf16`` the
    convolutions run in bfloat16 autocast (about 4x faster on CPUs with AMX); the maps are stored
    as float16 anyway, and bf16 changes them by about 1e-2 relative.
    """
    x = _inference_input(model, images, device, bf16)
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
        c3, c4 = model.features(x)
    return c3.float().cpu().contiguous(), c4.float().cpu().contiguous()


@torch.no_grad()
def extract_layer3(
    model: ResNet18, images: list[np.ndarray], device: torch.device, bf16: bool = False
) -> Tensor:
    """(H, W, 3) uint8 images -> layer3 (B, 256, 14, 14) float32 on CPU (224 x 224 input)."""
    x = _inference_input(model, images, device, bf16)
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
        c3 = model.layer3_features(x)
    return c3.float().cpu().contiguous()
