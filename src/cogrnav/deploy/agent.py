"""The online agent: one RGB frame + a target name in, the next discrete action out.

The frame goes through exactly the code that baked the offline dataset, so that a policy sees
on the robot (and in the continuous simulator) the numbers it was trained on:

* ResNet-18 map: :func:`cogrnav.perception.resnet.extract_features` on the frame resized to 224
  (Pillow bilinear, ImageNet normalisation), rounded to float16 as the bake stores it;
* detections in the ``detr_features_22cls.hdf5`` row layout (:mod:`cogrnav.deploy.detectors`),
  turned into per-class slots as the offline reader does (:func:`rows_to_slots`);
* the observation dict of docs/contracts.md, fed to the trained :class:`~cogrnav.models.Agent`
  through :class:`cogrnav.train.policy.Policy`, whose model builds the node features with
  :func:`cogrnav.perception.node_features.build_node_features` (the training path).

:func:`load_online_agent` loads a ``cogrnav train`` run or checkpoint together with the dataset it
was trained on (its family, ResNet-18 weights and detector provenance) and refuses mismatches.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cogrnav.categories import Family
from cogrnav.errors import DataError, UsageError
from cogrnav.offline.reader import OfflineDataset
from cogrnav.perception.resnet import ResNet18, extract_features
from cogrnav.train.policy import NO_ACTION, Policy, load_agent

ACTION_NAMES = ("MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Done")
DONE = 5
FEATURE_DIM = 256


def rows_to_slots(
    rows: dict[str, np.ndarray], num_categories: int, width: int, height: int
) -> dict[str, np.ndarray]:
    """One view's detection rows -> the per-class slot arrays of the env observation.

    Mirrors ``OfflineScene.detections()`` (min_score 0): per label the highest-scoring row (the
    first one on ties), features as stored (float16), boxes divided by the image size and
    clipped to [0, 1]. Returns ``det_features (C,256) f32, det_boxes (C,4) f32, det_scores (C,)
    f32, det_mask (C,) f32``.
    """
    c = num_categories
    feats = np.zeros((c, FEATURE_DIM), np.float16)
    boxes = np.zeros((c, 4), np.float32)
    scores = np.zeros(c, np.float32)
    mask = np.zeros(c, bool)
    lab = np.asarray(rows["labels"]).astype(np.int64).reshape(-1)
    if lab.size:
        sc = np.asarray(rows["scores"], np.float32).reshape(-1)
        keep = (lab >= 0) & (lab < c)
        idx = np.flatnonzero(keep)
        if idx.size:
            order = idx[np.lexsort((-sc[idx], lab[idx]))]
            labs, first = np.unique(lab[order], return_index=True)
            best = order[first]
            scale = np.array([width, height, width, height], np.float32)
            feats[labs] = np.asarray(rows["features"]).astype(np.float16)[best]
            boxes[labs] = np.asarray(rows["bboxes"], np.float32).reshape(-1, 4)[best] / scale
            scores[labs] = sc[best]
            mask[labs] = True
    np.clip(boxes, 0.0, 1.0, out=boxes)
    return {
        "det_features": feats.astype(np.float32),
        "det_boxes": boxes,
        "det_scores": scores,
        "det_mask": mask.astype(np.float32),
    }


@dataclass
class Step:
    """What one :meth:`OnlineAgent.step` decided and saw (for logs, videos and ROS messages)."""

    action: int
    name: str
    logits: np.ndarray  # (6,) float32
    rows: dict[str, np.ndarray]  # the detector's rows (bboxes in pixels of the frame)
    seconds: dict[str, float] = field(default_factory=dict)


class OnlineAgent:
    """Frame -> action with the LSTM state kept between calls (batch of one).

    ``step(rgb, target, ids=None)``: ``rgb`` (H, W, 3) uint8; ``target`` a target name of the
    family (``"Television"``); ``ids`` the renderer's object-id buffer, needed only by the
    simulator-only oracle detector. :meth:`reset` starts a new episode (also implied by a new
    target). Use :func:`load_online_agent` to build one.
    """

    def __init__(
        self,
        policy: Policy,
        family: Family,
        resnet: ResNet18,
        detector: Any,
        device: str | torch.device = "cpu",
        provenance: dict[str, Any] | None = None,
        bf16: bool = False,
    ) -> None:
        self.policy = policy
        self.bf16 = bf16  # bfloat16 autocast of the ResNet-18, as the bake's PerceptionConfig.bf16
        self.family = family
        self.resnet = resnet.eval()
        self.detector = detector
        self.device = torch.device(device)
        self.provenance = provenance or {}
        self.prev_action = NO_ACTION
        self.target: str | None = None

    def reset(self) -> None:
        """Forget the recurrent state: the next step starts an episode."""
        self.prev_action = NO_ACTION
        self.policy.reset()

    def target_index(self, target: str) -> int:
        if target not in self.family.targets:
            raise UsageError(
                f"target {target!r} is not a target of the {self.family.name} family this "
                f"checkpoint was trained on; choose one of {', '.join(self.family.targets)}"
            )
        return self.family.targets.index(target)

    @torch.no_grad()
    def observe(
        self, rgb: np.ndarray, target: str, ids: np.ndarray | None = None
    ) -> dict[str, Any]:
        """The env observation of one frame (docs/contracts.md, no batch dim) plus ``rows``."""
        import time

        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(
                f"OnlineAgent: rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}"
            )
        t = self.target_index(target)
        t0 = time.perf_counter()
        c3, c4 = extract_features(self.resnet, [rgb], self.device, self.bf16)
        visual = c4[0].numpy().astype(np.float16)  # (512, 7, 7): what the bake stores
        t1 = time.perf_counter()
        rows = self.detector.detect(rgb, c3[0], visual, ids)
        t2 = time.perf_counter()
        slots = rows_to_slots(rows, len(self.family.categories), rgb.shape[1], rgb.shape[0])
        return {
            "visual": visual.astype(np.float32),
            **slots,
            "target": np.int64(t),
            "target_category": np.int64(self.family.categories.index(target)),
            "prev_action": np.int64(self.prev_action),
            "rows": rows,
            "seconds": {"resnet": t1 - t0, "detector": t2 - t1},
        }

    @torch.no_grad()
    def step(self, rgb: np.ndarray, target: str, ids: np.ndarray | None = None) -> Step:
        """The next action for this frame (greedy, as in evaluation); advances the LSTM state."""
        import time

        if target != self.target:
            self.target_index(target)
            self.detector.supports(target)
            self.reset()
            self.target = target
        obs = self.observe(rgb, target, ids)
        rows, seconds = obs.pop("rows"), obs.pop("seconds")
        t0 = time.perf_counter()
        batch = {k: np.asarray(v)[None] for k, v in obs.items()}
        logits = self.policy.logits(batch)[0].cpu().numpy()
        seconds["policy"] = time.perf_counter() - t0
        action = int(logits.argmax())
        self.prev_action = action
        return Step(action, ACTION_NAMES[action], logits, rows, seconds)

    __call__ = step


def _training_dataset_meta(cfg: dict[str, Any]) -> tuple[Path | None, dict[str, Any] | None]:
    data = cfg.get("data")
    if not data:
        return None, None
    path = Path(str(data)) / "dataset.json"
    if not path.is_file():
        return Path(str(data)), None
    return Path(str(data)), json.loads(path.read_text())


def check_compatible(
    info: dict[str, Any], ds: OfflineDataset, detector_kind: str, allow_detector_change: bool
) -> dict[str, Any]:
    """Refuse a dataset / detector that does not match what the checkpoint was trained on.

    Returns the provenance record of the online agent (checks passed, what was not verifiable).
    """
    build = info["model_build"]
    family = ds.family
    where = info["path"]
    if build.get("family") != family.name:
        raise DataError(
            f"{where} was trained on the {build.get('family')!r} family, but {ds.root} is "
            f"{family.name!r}; pass the --data it was trained on"
        )
    if int(build["num_categories"]) != len(family.categories) or int(build["num_targets"]) != len(
        family.targets
    ):
        raise DataError(
            f"{where}: {build['num_targets']} targets / {build['num_categories']} categories, "
            f"but {ds.root} has {len(family.targets)} / {len(family.categories)}"
        )
    stages = ds.meta.get("stages", {})
    sha = stages.get("resnet18", {}).get("weights_sha256")
    trained_detector = stages.get("detr", {}).get("detector")
    notes: list[str] = []
    train_root, train_meta = _training_dataset_meta(info.get("config", {}))
    if train_meta is None:
        notes.append(f"training dataset {train_root} not found: its perception was not compared")
    else:
        tstages = train_meta.get("stages", {})
        tsha = tstages.get("resnet18", {}).get("weights_sha256")
        if tsha != sha:
            raise DataError(
                f"{where} was trained on features of ResNet-18 weights {tsha} ({train_root}), but "
                f"{ds.root} holds weights {sha}; deploy with the dataset it was trained on"
            )
        if train_meta.get("family") != ds.meta.get("family"):
            raise DataError(f"{where}: training dataset family differs from {ds.root}'s")
        trained_detector = tstages.get("detr", {}).get("detector", trained_detector)
    if trained_detector is not None and detector_kind != trained_detector:
        if not allow_detector_change:
            raise UsageError(
                f"{where} was trained on {trained_detector!r} detections, but the online detector "
                f"is {detector_kind!r}: the policy would see features unlike its training ones. "
                "Pass --allow-detector-mismatch to deploy it anyway (the sim-to-real setting: "
                "e.g. an oracle-trained policy with a COCO DETR on a robot)"
            )
        notes.append(
            f"detector mismatch allowed: trained on {trained_detector}, runs {detector_kind}"
        )
    return {
        "checkpoint": where,
        "family": family.name,
        "data": str(ds.root),
        "resnet18_sha256": sha,
        "trained_detector": trained_detector,
        "detector": detector_kind,
        "prior": (info.get("config", {}) or {}).get("prior"),
        "notes": notes,
    }


def _check_prior(agent: Any, prior: Path, family: Family, where: str) -> None:
    from cogrnav.commonsense.prior import load_prior

    m = torch.from_numpy(load_prior(prior).aligned(family))
    stored = agent.prior.detach().cpu()
    if stored.shape != m.shape or not torch.allclose(stored, m, atol=1e-6):
        raise DataError(
            f"{prior}: this prior is not the one {where} was trained with (its matrix differs "
            "from the checkpoint's); drop --prior (the checkpoint carries its own)"
        )


def resolve_bf16(bf16: str, device: torch.device) -> bool:
    """``PerceptionConfig.bf16`` semantics: ``on``, ``off``, or ``auto`` (CUDA, AMX/AVX512-BF16)."""
    from cogrnav.perception.resnet import bf16_supported

    if bf16 not in ("auto", "on", "off"):
        raise UsageError(f"bf16 must be auto, on or off, not {bf16!r}")
    return bf16 == "on" or (bf16 == "auto" and bool(bf16_supported(device)))


def load_online_agent(
    checkpoint: Path | str,
    data: Path | str | None = None,
    detector: str = "auto",
    device: str = "cpu",
    prior: Path | str | None = None,
    allow_detector_mismatch: bool = False,
    detector_threshold: float | None = None,
    detector_image_size: int | None = None,
    bf16: str = "auto",
) -> OnlineAgent:
    """An :class:`OnlineAgent` for a ``cogrnav train`` run folder or checkpoint file.

    ``data`` is the dataset it was trained on (default: the one its config names); its
    ``weights/`` give the ResNet-18 (and the trained DETR). ``detector``: ``auto`` (the one the
    checkpoint was trained on), ``oracle`` (simulator only), ``dataset`` (the dataset's trained
    DETR, ``weights/detr/``), ``hf:FOLDER`` (a ``transformers`` DETR saved in FOLDER, e.g.
    ``facebook/detr-resnet-50``, with the COCO mapping of :mod:`cogrnav.deploy.coco`) or
    ``none`` (no detections). ``prior``, when given, must equal the checkpoint's stored prior.
    ``bf16`` is :attr:`cogrnav.perception.config.PerceptionConfig.bf16` (``auto``: bfloat16
    autocast on CUDA and on CPUs with AMX/AVX512-BF16, as the bake's default does, so that the
    online maps equal the stored ones on the machine that baked them; ``off``: float32).
    """
    from cogrnav.deploy.detectors import make_detector
    from cogrnav.perception.data import resolve_device
    from cogrnav.perception.stages import load_resnet

    dev = resolve_device(device)
    try:
        agent, info = load_agent(checkpoint, dev)
    except (FileNotFoundError, ValueError, KeyError, RuntimeError) as e:
        raise DataError(f"cannot load checkpoint {checkpoint}: {e}") from None
    root = data if data is not None else info.get("config", {}).get("data")
    if root is None:
        raise UsageError(f"{checkpoint}: its config names no dataset; pass --data")
    ds = OfflineDataset(Path(str(root)))
    stages = ds.meta.get("stages", {})
    kind = detector
    if kind == "auto":
        kind = str(stages.get("detr", {}).get("detector", "oracle"))
        if kind == "detr":
            kind = "dataset"
    label = {"dataset": "detr"}.get(kind, kind.split(":")[0])
    prov = check_compatible(info, ds, label, allow_detector_mismatch)
    if prior is not None:
        _check_prior(agent, Path(prior), ds.family, info["path"])
    resnet, rprov = load_resnet(ds.root, dev)
    det = make_detector(
        kind, ds, resnet, dev, threshold=detector_threshold, image_size=detector_image_size
    )
    prov["detector_info"] = det.info
    policy = Policy(agent, dev, info)
    use_bf16 = resolve_bf16(bf16, dev)
    prov["bf16"] = use_bf16
    return OnlineAgent(policy, ds.family, resnet, det, dev, prov, use_bf16)
