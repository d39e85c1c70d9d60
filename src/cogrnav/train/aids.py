"""Training aids of a run: what, besides the paper's method, helped produce its numbers.

Every run records them in ``run.json`` (``aids``), and every table and figure of ``cogrnav
report`` / ``cogrnav run`` prints them in a footnote or title (:func:`aids_footnote`), so a
number is never read without knowing, e.g., that the detections were the ground truth's or that
the prior was the offline WEAK STAND-IN rather than an LLM. See docs/paper-mapping.md
(interpretations 23, 28, 29 and "Training aids").
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

AID_KEYS: tuple[str, ...] = (
    "target_detection",
    "state_norm",
    "imitation_coef",
    "imitation_frames",
    "oracle_detections",
    "prior",
    "glove",
    "lr",
    "teacher_select",
    "eval_decode",
)
"""The recorded aids, in footnote order."""


def detector_of(data: Path | str) -> str:
    """``oracle``, ``detr`` or ``unknown``: the detections of a dataset (``dataset.json``)."""
    p = Path(data) / "dataset.json"
    if not p.is_file():
        return "detr"  # the lineage's real offline data: its DETR / Faster R-CNN detections
    try:
        meta = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return "unknown"
    det = (meta.get("stages") or {}).get("detr", {}).get("detector")
    return str(det) if det else "unknown"


def detector_label(data: Path | str) -> str:
    """:func:`detector_of`, and for a trained detector its family, held-out mAP and export
    threshold, so a footnote says how good the detections were and how many were kept: e.g.
    ``learned rt_detr (test mAP@0.5 0.215; threshold per-class, chosen on val)``."""
    det = detector_of(data)
    if det != "detr":
        return det
    try:
        stages = json.loads((Path(data) / "dataset.json").read_text())["stages"]
        st = stages["detr"]
    except (OSError, KeyError, TypeError, json.JSONDecodeError):
        return det
    arch = st.get("arch") or "detr"
    ev = st.get("eval") or {}
    m = (ev.get("test") or ev.get("val") or {}).get("mAP@0.5")
    split = "test" if ev.get("test") else "val"
    how = st.get("export_threshold")
    if how is None and st.get("score_threshold") is not None:
        how = f"{st['score_threshold']:g}"  # exported before the thresholds were recorded
    notes = ([f"{split} mAP@0.5 {m}"] if m is not None else []) + (
        [f"threshold {how}"] if how else []
    )
    if str((stages.get("resnet18") or {}).get("source", "")).startswith("trunk of the learned"):
        notes.append("the agent's ResNet-18 features are its trunk's")  # features=detector
    return f"learned {arch}" + (f" ({'; '.join(notes)})" if notes else "")


def prior_aid(provenance: Mapping[str, Any] | None) -> str:
    """The prior's label, keeping its "WEAK STAND-IN" marker; ``none`` without a prior."""
    p = dict(provenance or {})
    src = p.get("source")
    if src in (None, "none"):
        return "none"
    label = str(p.get("label") or src)
    if p.get("stand_in") and "WEAK STAND-IN" not in label:
        label = "WEAK STAND-IN: " + label
    return label


def glove_aid(build: Mapping[str, Any] | None) -> str:
    g = dict((build or {}).get("glove") or {})
    if not g:
        dim = (build or {}).get("glove_dim")
        return f"{dim}-d (source not recorded)" if dim else "not recorded"
    if g.get("bundled"):
        return f"bundled {g.get('dim')}-d (not the paper's 300-d)"
    return f"{g.get('dim')}-d from {Path(str(g.get('source'))).name}"


def run_aids(
    cfg: Any, model_build: Mapping[str, Any] | None, prior: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The ``aids`` record of a run (``cfg`` a :class:`~cogrnav.train.config.TrainConfig`)."""
    mc = dict((model_build or {}).get("model_config") or {})
    return {
        "target_detection": bool(mc.get("target_detection", cfg.model.target_detection)),
        "state_norm": bool(mc.get("state_norm", cfg.model.state_norm)),
        "imitation_coef": float(cfg.imitation_coef),
        "imitation_frames": int(cfg.imitation_frames),
        "oracle_detections": detector_of(cfg.data) == "oracle",
        "detector": detector_label(cfg.data),
        "prior": prior_aid(prior),
        "glove": glove_aid(model_build),
        "lr": float(cfg.lr),
        # PR's stage 2: how its teacher was chosen (val / test as the paper / last checkpoint)
        "teacher_select": cfg.teacher_select if cfg.teacher is not None else None,
        "eval_decode": str(getattr(cfg, "eval_decode", "greedy")),
    }


def aids_of_run(run: Path) -> dict[str, Any]:
    """``run.json``'s aids; for runs from before they were recorded, rebuilt from config.json."""
    info = json.loads((Path(run) / "run.json").read_text())
    if isinstance(info.get("aids"), dict):
        return dict(info["aids"])
    from cogrnav.train.config import TrainConfig

    cfg = TrainConfig.load(Path(run) / "config.json")
    return run_aids(cfg, info.get("model_build"), info.get("prior"))


def _text(key: str, value: Any, aids: Mapping[str, Any]) -> str:
    if key == "target_detection":
        return "target's own detection fed to the LSTM: " + ("ON" if value else "off")
    if key == "state_norm":
        return "state LayerNorm: " + ("ON" if value else "off")
    if key == "imitation_coef":
        if not value:
            return "imitation term: off"
        frames = int(aids.get("imitation_frames", 0))
        return f"imitation term: ON (weight {value:g}, " + (
            f"first {frames} frames)" if frames else "whole run)"
        )
    if key == "oracle_detections":
        det = aids.get("detector", "oracle" if value else "?")
        return "detections: ORACLE (ground truth)" if value else f"detections: {det}"
    if key == "prior":
        return f"prior: {value}"
    if key == "glove":
        return f"GloVe: {value}"
    if key == "lr":
        return f"lr {value:g}"
    if key == "teacher_select":
        how = {
            "val": "best val SR",
            "test": "best test SR (as the paper)",
            "last": "last checkpoint",
        }
        return f"PR teacher: {how.get(str(value), value)}"
    if key == "eval_decode":
        return (
            "evaluation: SAMPLED actions from pi(.|s) (SAVN's protocol)"
            if value == "sample"
            else "evaluation: greedy (argmax) actions"
        )
    return f"{key}: {value}"


def aids_footnote(aids: Sequence[Mapping[str, Any]]) -> str:
    """One line naming every aid of ``aids`` (one dict per run); values that differ between runs
    are listed with their run counts. Empty string without runs."""
    if not aids:
        return ""
    parts: list[str] = []
    for key in AID_KEYS:
        if key == "imitation_frames":
            continue  # printed with imitation_coef
        vals: dict[str, int] = {}
        if key == "teacher_select":  # only runs trained with a teacher have one
            aids_k = [a for a in aids if a.get(key) is not None]
        else:
            aids_k = list(aids)
        for a in aids_k:
            if key == "eval_decode" and key not in a:
                t = _text(key, "greedy", a)  # before the option existed every run was greedy
            elif key not in a:
                t = f"{key}: not recorded"
            else:
                t = _text(key, a[key], a)
            vals[t] = vals.get(t, 0) + 1
        if not vals:
            continue  # e.g. no run of these had a PR teacher
        if len(vals) == 1:
            parts.append(next(iter(vals)))
        else:
            parts.append(" / ".join(f"{t} ({n} runs)" for t, n in vals.items()))
    return "Training aids: " + "; ".join(parts) + "."
