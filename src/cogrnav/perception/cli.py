"""``cogrnav detector train|eval|calibrate|export|show``: the DETR detector of a baked dataset.

* ``train``  -- train DETR on the dataset's TRAIN scenes (images + gt boxes), evaluate it on the
  held-out splits (mAP@0.5 per category), choose the export's per-class score thresholds on val
  (slot F1, :mod:`cogrnav.perception.slots`) and save it all under ``ROOT/weights/detr``.
* ``eval``   -- mAP@0.5 per category of a saved detector on one split, and the precision /
  recall / F1 of the detections the export would write there.
* ``calibrate`` -- (re)choose a saved detector's export thresholds on val.
* ``export`` -- write ``detr_features_22cls.hdf5`` for every scene (or ``--scenes``) with the
  saved detector, and record it in dataset.json ``stages.detr``.
* ``show``   -- a PNG of views of one split: what the export writes (hits, false alarms) and the
  gt boxes it misses (:mod:`cogrnav.perception.figure`).

On a GPU: ``cogrnav detector train --data ROOT --preset paper`` (device cuda, the lineage's DETR
size), then ``cogrnav detector export --data ROOT --device cuda``.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from cogrnav.errors import UsageError, check_range
from cogrnav.offline.io import write_json_atomic
from cogrnav.perception.config import PerceptionConfig

log = logging.getLogger(__name__)


def _read_meta(root: Path) -> dict[str, Any]:
    path = Path(root) / "dataset.json"
    if not path.exists():
        raise SystemExit(f"{path}: no dataset here; bake one first (`cogrnav bake --out {root}`)")
    return json.loads(path.read_text())  # type: ignore[no-any-return]


@dataclass
class Train:
    """Train DETR on the TRAIN scenes of a baked dataset; evaluate it on held-out scenes."""

    data: Path
    """Dataset root (with dataset.json and baked scenes incl. images.hdf5 + gt_boxes.json)."""
    preset: Literal["smoke", "quick", "paper"] = "quick"
    """Detector size + schedule preset: smoke (seconds), quick (CPU minutes; RT-DETR), paper
    (GPU; the paper's DETR)."""
    arch: Literal["detr", "rt_detr", "centernet", "centernet_detr"] | None = None
    """Override the preset's detector family: ``detr`` (quick: the DETR on stored maps),
    ``rt_detr`` (quick's default), ``centernet`` (not a DETR: a dense CenterNet-style detector,
    the best on 2 CPU cores) or ``centernet_detr`` (a two-stage DETR whose queries are the
    CenterNet's peaks); see ``DetrTrainConfig.arch``."""
    curve_every: int | None = None
    """Measure val mAP@0.5 every this many steps (on a fixed 400-view subset) into the
    provenance's ``map_curve`` (0 = never)."""
    steps: int | None = None
    """Override the preset's optimiser steps."""
    batch_size: int | None = None
    """Override the preset's images per step."""
    image_size: int | None = None
    """Override the preset's square input size."""
    num_queries: int | None = None
    """Override the preset's number of object queries."""
    inputs: Literal["pixels", "resnet18_maps"] | None = None
    """Override what the detector reads: images through its own backbone, or the dataset's
    stored ResNet-18 maps (frozen shared backbone; fast on CPU)."""
    layers: int | None = None
    """Override the preset's encoder and decoder depth (both)."""
    frozen_stages: int | None = None
    """RT-DETR: keep the stem and ResNet-18 stages 1..k frozen and compute them once per training
    view (0 = train the whole backbone; 2, 3 or 4; see ``DetrTrainConfig.frozen_stages``)."""
    levels: tuple[int, ...] | None = None
    """RT-DETR: override the ResNet-18 stages that feed the encoder (e.g. ``1 2 3 4`` adds the
    stride-4 map; see ``DetrTrainConfig.levels``)."""
    dense_aux: float | None = None
    """RT-DETR: weight of the training-only one-to-many loss on every encoder token (0 = off;
    see ``DetrTrainConfig.dense_aux``)."""
    zoom: float | None = None
    """Pixels: random zoom-in crops in training, window side uniform in [1 - zoom, 1] (0 = off;
    see ``DetrTrainConfig.zoom``)."""
    rooms_per_type: int | None = None
    """Also train on the first N training rooms of each room type of the lineage split, each as
    ``--room-views`` random views rendered into ROOT/detector_rooms (0 = the dataset's own
    training rooms only; see ``DetrTrainConfig.rooms_per_type``)."""
    room_views: int | None = None
    """Random views rendered per detector room (with ``--rooms-per-type``)."""
    centers_steps: int | None = None
    """Pretrain the detector's backbone from random weights on dense object centres in its
    training views for N steps first (0 = start from the dataset's ResNet-18; see
    ``DetrTrainConfig.centers_steps``)."""
    channels_last: bool | None = None
    """``--arch centernet|centernet_detr``: train on channels-last tensors (faster bf16
    convolutions on CPU; see ``DetrTrainConfig.channels_last``)."""
    lr: float | None = None
    """Override the transformer learning rate (the backbone's keeps the preset's ratio)."""
    device: Literal["auto", "cpu", "cuda"] | None = None
    """Override the preset's device."""
    threads: int = 0
    """torch intra-op threads (0 = torch default; 1 is faster on a busy shared machine)."""
    seed: int = 0
    """Seed of sampling, flips and initialisation."""
    init_backbone: bool = True
    """Start the backbone from ROOT/weights/resnet18.pt (the dataset's ResNet-18)."""
    init_from: Path | None = None
    """Fine-tune a pretrained transformers detector from this local folder (e.g. COCO
    ``facebook/detr-resnet-50`` saved with save_pretrained) instead of building one."""
    bf16: bool | None = None
    """Override bf16 autocast during training (the paper preset uses it on a CUDA GPU)."""
    force: bool = False
    """Retrain even if ROOT/weights/detr holds a detector trained with the same settings."""
    evaluate: bool = True
    """After training, score val and test (mAP@0.5) and choose the export thresholds on val.
    ``--no-evaluate`` saves the detector without them (for probes: the pass over val and test
    takes minutes); ``cogrnav detector eval`` and ``calibrate`` do both later."""
    progress: bool = True
    """Print the training loss every few steps (stderr); ``--no-progress`` hides those lines."""
    quiet: bool = False
    """Print only the results, warnings and errors: no status or loss lines."""

    def validate(self) -> None:
        """Range-check the numeric flags (:class:`~cogrnav.errors.UsageError` naming the flag)."""
        for flag, v in (("--steps", self.steps), ("--batch-size", self.batch_size),
                        ("--image-size", self.image_size), ("--num-queries", self.num_queries),
                        ("--layers", self.layers)):  # fmt: skip
            check_range(flag, v)
        if self.lr is not None and not self.lr > 0:
            raise UsageError(f"--lr must be > 0, got {self.lr!r}")
        check_range("--threads", self.threads, low=0)
        check_range("--curve-every", self.curve_every, low=0)
        if self.dense_aux is not None and not self.dense_aux >= 0:
            raise UsageError(f"--dense-aux must be >= 0, got {self.dense_aux!r}")
        if self.rooms_per_type is not None:
            check_range("--rooms-per-type", self.rooms_per_type, low=0)
        check_range("--room-views", self.room_views)
        if self.centers_steps is not None:
            check_range("--centers-steps", self.centers_steps, low=0)
        if self.zoom is not None and not 0.0 <= self.zoom < 1.0:
            raise UsageError(f"--zoom must be in [0, 1), got {self.zoom!r}")
        if self.frozen_stages is not None and self.frozen_stages not in (0, 2, 3, 4):
            raise UsageError(f"--frozen-stages must be 0, 2, 3 or 4, got {self.frozen_stages!r}")


@dataclass
class _SavedDetector:
    """What every verb that runs a saved detector over a dataset takes."""

    data: Path
    """Dataset root."""
    weights: Path | None = None
    """Detector folder; default ROOT/weights/detr."""
    device: Literal["auto", "cpu", "cuda"] = "cpu"
    """Where to run."""
    threads: int = 0
    """torch intra-op threads (0 = torch default)."""
    batch_size: int = 32
    """Views per forward pass."""

    def validate(self) -> None:
        """Range-check the numeric flags (:class:`~cogrnav.errors.UsageError` naming the flag)."""
        check_range("--batch-size", self.batch_size, none_ok=False)
        check_range("--threads", self.threads, low=0)


@dataclass
class Eval(_SavedDetector):
    """mAP@0.5 per category of a saved detector on one split."""

    split: str = "test"
    """Split to evaluate (dataset.json splits)."""
    out: Path | None = None
    """Also write the result as JSON here."""
    progress: bool = True
    """Accepted like every long verb's ``--no-progress`` (this subcommand shows no bar)."""
    quiet: bool = False
    """Print only the results, warnings and errors."""


@dataclass
class Calibrate(_SavedDetector):
    """Choose a saved detector's per-class export thresholds on the val split (slot F1) and
    write them into its provenance; also report them on test (never used to choose)."""

    progress: bool = True
    """Accepted like every long verb's ``--no-progress`` (this subcommand shows no bar)."""
    quiet: bool = False
    """Print only the results, warnings and errors."""


@dataclass
class Show(_SavedDetector):
    """Draw views of one split with what the export writes for the agent (green: on a gt box of
    its class; red: elsewhere) and the gt boxes it misses (yellow, dashed), into one PNG."""

    split: str = "test"
    """Split to draw from (dataset.json splits)."""
    views: int = 12
    """Views to draw: an equal share from each room of the split, evenly spaced over its views
    that hold a gt box."""
    cols: int = 4
    """Views per row."""
    out: Path = Path("detections.png")
    """The PNG to write."""
    score_threshold: float | None = None
    """One threshold for every class instead of the detector's export thresholds."""
    progress: bool = True
    """Accepted like every long verb's ``--no-progress`` (this subcommand shows no bar)."""
    quiet: bool = False
    """Print only the result line, warnings and errors."""

    def validate(self) -> None:
        """Range-check the numeric flags (:class:`~cogrnav.errors.UsageError` naming the flag)."""
        super().validate()
        check_range("--views", self.views, none_ok=False)
        check_range("--cols", self.cols, none_ok=False)


@dataclass
class Export(_SavedDetector):
    """Write detr_features_22cls.hdf5 for the dataset's scenes with a saved detector."""

    scenes: list[str] | None = None
    """Only these scenes; default every scene in dataset.json."""
    score_threshold: float | None = None
    """Keep a class's best query if its probability is >= this, for every class; default the
    per-class thresholds chosen on val (`cogrnav detector calibrate`), or, for a detector without
    them, the trained config's single threshold."""
    progress: bool = True
    """Per-scene progress bars (stderr); ``--no-progress`` hides them."""
    quiet: bool = False
    """Print only warnings and errors: no per-scene lines, no progress bars."""

    def validate(self) -> None:
        """Range-check the numeric flags (:class:`~cogrnav.errors.UsageError` naming the flag)."""
        super().validate()
        t = self.score_threshold
        if t is not None and not 0.0 <= t <= 1.0:
            raise UsageError(f"--score-threshold must be in [0, 1], got {t!r}")


def _config(args: Train) -> PerceptionConfig:
    cfg = PerceptionConfig.preset(args.preset)
    if args.arch is not None:
        try:
            cfg.with_arch(args.preset, args.arch)
        except ValueError as e:
            raise UsageError(f"--arch: {e}") from e
    d = cfg.detr
    if args.curve_every is not None:
        d.curve_every = args.curve_every
    if args.steps is not None:
        d.steps = args.steps
    if args.batch_size is not None:
        d.batch_size = args.batch_size
    if args.image_size is not None:
        d.image_size = args.image_size
    if args.num_queries is not None:
        d.num_queries = args.num_queries
    if args.inputs is not None:
        d.inputs = args.inputs
        if args.inputs == "resnet18_maps" and args.image_size is None:
            d.image_size = 224
    if args.layers is not None:
        d.encoder_layers = d.decoder_layers = args.layers
    if args.frozen_stages is not None:
        d.frozen_stages = args.frozen_stages
    if args.levels is not None:
        from cogrnav.perception.detr import rt_detr_levels

        try:
            d.levels = tuple(rt_detr_levels(args.levels))
        except ValueError as e:
            raise UsageError(f"--levels: {e}") from e
    if args.dense_aux is not None:
        d.dense_aux = args.dense_aux
    if args.zoom is not None:
        d.zoom = args.zoom
    if args.rooms_per_type is not None:
        d.rooms_per_type = args.rooms_per_type
    if args.room_views is not None:
        d.room_views = args.room_views
    if args.centers_steps is not None:
        d.centers_steps = args.centers_steps
    if args.channels_last is not None:
        d.channels_last = args.channels_last
    if args.lr is not None:
        d.lr_backbone = d.lr_backbone * args.lr / d.lr
        d.lr = args.lr
    if args.device is not None:
        cfg.device = args.device
    d.init_backbone = args.init_backbone
    if args.init_from is not None:
        d.init_from = args.init_from
    if args.bf16 is not None:
        d.train_bf16 = args.bf16
    if not args.evaluate:
        d.eval_splits = ()
        d.choose_thresholds = False
    if not args.progress:
        d.log_every = 0  # the periodic loss lines are this subcommand's progress display
    cfg.torch_threads = args.threads
    cfg.seed = args.seed
    cfg.detector = "detr"
    return cfg


def _print_eval(split: str, res: dict[str, Any]) -> None:
    print(
        f"{split}: mAP@0.5 = {res['mAP@0.5']}  ({res['views']} views, {len(res['scenes'])} scenes)"
    )
    for c, ap in res["AP@0.5"].items():
        n = res["gt_instances"][c]
        shown = "  n/a" if ap is None or (isinstance(ap, float) and math.isnan(ap)) else f"{ap:.3f}"
        print(f"  {c:<14} AP {shown}  gt {n}")


def _print_slots(split: str, rep: dict[str, Any]) -> None:
    m = rep["micro"]
    print(
        f"{split}: export at {rep['thresholds']}: slot precision {m['precision']}, recall "
        f"{m['recall']}, F1 {m['f1']}; {rep['written_per_view']} detections a view "
        f"({rep['present_per_view']} classes present)"
    )


def _print_thresholds(rec: dict[str, Any] | None) -> None:
    if rec is None:
        print("export thresholds: not chosen (the detector finds nothing on val)")
        return
    print(
        f"export thresholds chosen on val ({rec['views']} views): per class, val slot F1 "
        f"{rec['per_class_f1']} (one threshold for all, {rec['global']:.3f}: {rec['global_f1']})"
    )
    for c, t in rec["per_class"].items():
        f1 = rec["val"]["per_class"][c]["f1"]
        if c in rec["fallback"]:
            note = f"  (the single threshold: < {rec['min_positives']} val positives)"
        else:
            note = ""
        shown = "  off" if t is None else f"{t:.3f}"
        print(f"  {c:<14} {shown}  val F1 {f1}{note}")
    for split in ("val", "test"):
        if split in rec:
            _print_slots(split, {"thresholds": "the chosen thresholds", **rec[split]})


def run_train(args: Train) -> dict[str, Any]:
    from cogrnav.perception.detr import train_or_reuse
    from cogrnav.perception.stages import load_resnet

    root = Path(args.data)
    meta = _read_meta(root)
    cfg = _config(args)
    sd = None
    if args.init_backbone:
        from cogrnav.perception.data import resolve_device

        resnet, _ = load_resnet(root, resolve_device("cpu"))
        sd = resnet.state_dict()

    prov = train_or_reuse(root, meta, None, cfg, sd, log=log.info, force=args.force)
    rsrc = str(((meta.get("stages") or {}).get("resnet18") or {}).get("source", ""))
    if args.force and rsrc.startswith("trunk of the learned"):
        log.warning(
            "%s: this dataset's ResNet-18 maps are the trunk of the detector it was baked "
            "with (--features detector); the retrained detector no longer matches them. "
            "Re-bake with --features detector to recompute both from one detector.",
            root / "dataset.json",
        )
    print(
        f"trained in {prov['seconds']} s on {prov['device']} ({prov['torch_threads']} threads); "
        f"loss {prov['loss_first']:.3f} -> {prov['loss_last']:.3f}"
    )
    for split, res in prov.get("eval", {}).items():
        _print_eval(split, res)
    if "thresholds" in prov:
        _print_thresholds(prov["thresholds"])
    elif not args.evaluate:
        print(
            f"not evaluated (--no-evaluate): `cogrnav detector eval --data {root}` scores it, "
            f"`cogrnav detector calibrate --data {root}` chooses its export thresholds"
        )
    return prov


def run_calibrate(args: Calibrate) -> dict[str, Any]:
    from cogrnav.perception.detr import calibrate_saved

    root = Path(args.data)
    meta = _read_meta(root)
    try:
        prov = calibrate_saved(
            root, meta, None, args.device, args.batch_size, log.info, weights=args.weights
        )
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(str(e)) from e
    _print_thresholds(prov.get("thresholds"))
    if prov.get("thresholds") is None:
        raise SystemExit(f"{root}: no export thresholds chosen; train the detector longer")
    return prov


def _open_split(
    args: _SavedDetector, split: str
) -> tuple[Path, dict[str, Any], list[str], Any, Any, dict[str, Any]]:
    """The dataset, the scenes of ``split`` (an error names an empty one), the device and the
    saved detector with its provenance, as the verbs that run it over one split need them."""
    from cogrnav.perception.data import resolve_device, split_scenes
    from cogrnav.perception.detr import DETR_WEIGHTS, load_detr

    root = Path(args.data)
    meta = _read_meta(root)
    scenes = split_scenes(meta, split)
    if not scenes:
        raise SystemExit(f"{root / 'dataset.json'}: split {split!r} has no scenes")
    device = resolve_device(args.device)
    model, prov = load_detr(args.weights or root / DETR_WEIGHTS, device)
    return root, meta, scenes, device, model, prov


def run_eval(args: Eval) -> dict[str, Any]:
    from cogrnav.perception.data import min_pixels_of
    from cogrnav.perception.detr import evaluate_with_slots, export_thresholds, inputs_of
    from cogrnav.perception.slots import slot_report

    root, meta, scenes, device, model, prov = _open_split(args, args.split)
    res, slots = evaluate_with_slots(
        model,
        [root / s for s in scenes],
        list(meta["categories"]),
        min_pixels_of(meta),
        int(prov["config"]["image_size"]),
        device,
        args.batch_size,
        inputs_of(prov),
        bool(prov.get("train_bf16", False)),
    )
    _print_eval(args.split, res)
    thr, how = export_thresholds(prov, list(meta["categories"]))
    res["export_slots"] = {"thresholds": how, **slot_report(slots, list(meta["categories"]), thr)}
    _print_slots(args.split, res["export_slots"])
    if args.out is not None:
        write_json_atomic(args.out, res, indent=1)
    return res


def run_show(args: Show) -> dict[str, Any]:
    from cogrnav.perception.data import min_pixels_of
    from cogrnav.perception.detr import export_thresholds
    from cogrnav.perception.figure import draw_detections, pick_views

    root, meta, scenes, device, model, prov = _open_split(args, args.split)
    cats = list(meta["categories"])
    thr, how = export_thresholds(prov, cats, args.score_threshold)
    items = pick_views([root / s for s in scenes], cats, min_pixels_of(meta), args.views)
    if not items:
        raise SystemExit(f"{root}: no view of split {args.split!r} holds a gt box to draw")
    test_map = ((prov.get("eval") or {}).get("test") or {}).get("mAP@0.5")
    title = f"{prov.get('arch', 'detr')} on {args.split} rooms" + (
        f" (test mAP@0.5 {test_map})" if test_map is not None else ""
    )
    counts = draw_detections(
        model, items, cats, min_pixels_of(meta), int(prov["config"]["image_size"]), thr, how,
        args.out, args.cols, device, bool(prov.get("train_bf16", False)), title=title + "\n",
    )  # fmt: skip
    print(
        f"{args.out}: {counts['views']} {args.split} views, {counts['hits']} hits, "
        f"{counts['false']} false, {counts['missed']} missed (export thresholds: {how})"
    )
    return counts


def run_export(args: Export) -> list[dict[str, Any]]:
    from cogrnav.perception.data import resolve_device
    from cogrnav.perception.detr import DETR_WEIGHTS, export_thresholds, inputs_of, load_detr
    from cogrnav.perception.stages import DETECTION_COLUMNS, write_detections

    root = Path(args.data)
    meta = _read_meta(root)
    device = resolve_device(args.device)
    wdir = args.weights or root / DETR_WEIGHTS
    model, prov = load_detr(wdir, device)
    cfg = PerceptionConfig(
        detector="detr", device=args.device, batch_size=args.batch_size, torch_threads=args.threads
    )
    cfg.progress = args.progress
    thresholds, how = export_thresholds(prov, list(meta["categories"]), args.score_threshold)
    log.info(f"export thresholds: {how}")
    models = {
        "thresholds": thresholds,
        "detr": model,
        "image_size": int(prov["config"]["image_size"]),
        "inputs": inputs_of(prov),
        "bf16": bool(prov.get("train_bf16", False)),
    }
    scenes = args.scenes or [s for names in meta["splits"].values() for s in names]
    infos = []
    for s in scenes:
        info = write_detections(root / s, meta, cfg, models, "detr")
        # Same marker the bake writes, so a later `cogrnav bake` keeps these detections.
        write_json_atomic(
            root / s / ".stages" / "detr.done",
            {"stage": "detr", "time": time.time(), "source": "cogrnav detector export", **info},
        )
        log.info(
            f"{s}: {info['views']} views, {info['detections']} detections, {info['seconds']} s"
        )
        infos.append(info)
    meta.setdefault("stages", {})["detr"] = {
        "detector": "detr",
        "label": "detr",
        "columns": DETECTION_COLUMNS,
        "weights": str(wdir),
        **{k: v for k, v in prov.items() if k not in ("loss_curve",)},
        "export_threshold": how,
        # One number when one threshold was used for every class, else the per-class record.
        "score_threshold": thresholds if isinstance(thresholds, float) else None,
    }
    write_json_atomic(root / "dataset.json", meta, indent=1)
    return infos


def main(argv: list[str] | None = None) -> int:
    args = tyro.extras.subcommand_cli_from_dict(
        {"train": Train, "eval": Eval, "calibrate": Calibrate, "export": Export, "show": Show},
        prog="cogrnav detector",
        args=sys.argv[1:] if argv is None else argv,
        description=__doc__,
    )
    from cogrnav.cli import apply_quiet
    from cogrnav.perception.data import apply_threads

    args.validate()
    apply_quiet(args)
    apply_threads(args.threads)
    if isinstance(args, Train):
        run_train(args)
    elif isinstance(args, Eval):
        run_eval(args)
    elif isinstance(args, Calibrate):
        run_calibrate(args)
    elif isinstance(args, Show):
        run_show(args)
    else:
        run_export(args)
    return 0
