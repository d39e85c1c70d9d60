"""``cogrnav bake``: build the offline scene dataset, one scene at a time, resumable, in parallel.

Stages run in order (``world`` -> ``resnet18`` -> ``detr``). For each stage, ``prepare`` runs once
(after every scene finished the previous stages), then ``run_scene`` per scene. A scene's stage
counts as done only once ``{scene}/.stages/{stage}.done`` exists, and that marker is written after
the stage's files were renamed into place, so a killed bake never takes a half-written scene as
done: re-running the same command continues where it stopped.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from cogrnav.categories import (
    DEFAULT_SPLIT_SCHEME,
    FAMILIES,
    ROOM_TYPES,
    SplitScheme,
    ithor_room_of,
    ithor_scene_names,
    ithor_split_of,
    robothor_scene_names,
    robothor_split_of,
)
from cogrnav.offline.io import disk_free, write_json_atomic
from cogrnav.sources.stage import Stage
from cogrnav.sources.synthetic import WorldConfig, WorldStage

FORMAT = "cogrnav-offline/1"
log = logging.getLogger(__name__)


@dataclass
class BakeConfig:
    """What to bake and how."""

    out: Path = Path("data/smoke")
    """Dataset root to write (created if missing; an existing one is resumed)."""
    preset: Literal["smoke", "quick", "study", "paper"] = "smoke"
    """Named scene set + settings (see PRESETS); explicit flags below override it."""
    source: Literal["synthetic", "ai2thor", "lineage"] = "synthetic"
    """Where views come from: the embedded world, the real AI2-THOR (needs its Unity build), or
    `lineage`: a folder of the lineage's released AI2-Thor offline data (--from), from which the
    missing files are derived into --out (docs/real-data.md)."""
    from_: Annotated[Path | None, tyro.conf.arg(name="from")] = None
    """With --source lineage: the release's folder of scene folders (never written to)."""
    family: Literal["ithor", "robothor"] | None = None
    """Scene family; the preset's when unset. `paper` bakes both into OUT/ithor and OUT/robothor."""
    scenes: list[str] | None = None
    """Only these scenes (names like FloorPlan1, Train_1_1); default: the preset's list."""
    seed: int = 0
    """Scene-generation seed (scenes are deterministic from (seed, name))."""
    shift: str | None = None
    """Placement shift for TEST scenes (cogrnav.scenes.SHIFTS); None = same distribution as train."""
    room_scale: float = 1.0
    """AI2-Thor-like rooms only: multiply each room's floor area (reachable points) by this
    factor, keeping its furniture and small objects (cogrnav.scenes.generate). 1 = the
    lineage-sized rooms. Larger rooms are the diagnostics' search world (docs/study.md)."""
    image_size: int | None = None
    """Square image size in pixels; default: the preset's."""
    image_format: Literal["jpeg", "png"] = "jpeg"
    """Encoding of images.hdf5 (jpeg keeps the paper preset at ~15 GB instead of ~80 GB raw)."""
    workers: int = 0
    """Worker processes for the world stage; 0 = number of CPU cores."""
    perception: bool = True
    """Also run the perception stages (ResNet-18 features, detections)."""
    detector: Literal["oracle", "detr"] | None = None
    """Detections from ground truth (oracle, labelled as such) or a trained DETR; preset's default."""
    detector_arch: Literal["detr", "rt_detr", "centernet", "centernet_detr"] | None = None
    """With ``--detector detr``: the learned detector's family instead of the preset's (quick:
    ``rt_detr``); ``centernet`` is the dense, non-DETR detector, the best on 2 CPU cores,
    ``centernet_detr`` a two-stage DETR on its peaks
    (``DetrTrainConfig.arch``)."""
    features: Literal["resnet18", "detector"] = "resnet18"
    """The agent's ResNet-18 maps: ``resnet18`` = the ``resnet18`` stage's own backbone
    (``--resnet-weights`` or self-pretrained); ``detector`` = the trunk of the learned dense
    detector (``--detector detr --detector-arch centernet|centernet_detr``), trained inside the
    ``resnet18`` stage, with one forward pass over every view writing both files
    (``PerceptionConfig.features``)."""
    resnet_weights: Path | None = None
    """A torchvision ResNet-18 state dict (ImageNet); without it the backbone is pretrained on the
    baked training scenes."""
    parallel_perception: bool = False
    """Run the perception stages' scenes in ``--workers`` processes at one torch thread each
    (CPU), like the world stage, instead of one process with torch's threads. On the 2-core AMD
    VM of 2026-12-20 it gained nothing side by side (about 120 views/s either way,
    docs/benchmarks.md); it may pay where torch's threads scale worse than processes."""
    perception_device: Literal["auto", "cpu", "cuda"] | None = None
    """Device of the perception stages; default: the preset's (cuda for `paper`)."""
    split_scheme: SplitScheme = DEFAULT_SPLIT_SCHEME
    """How AI2-Thor scenes 21-30 divide into val and test: ``contiguous`` = 21-25 val, 26-30 test
    (default; the paper's 5 + 5, see docs/paper-mapping.md "Splits"), ``odd_even`` = odd val, even
    test (this project's split before issue 11). Recorded in dataset.json."""
    episodes: bool = True
    """Write the fixed evaluation episode lists (episodes/{split}.jsonl) at the end."""
    progress: bool = True
    """Show progress bars (stderr); ``--no-progress`` hides them."""
    quiet: bool = False
    """Print only warnings and errors: no status lines, no progress bars."""
    force: bool = False
    """Bake into an existing non-empty --out folder that holds no dataset.json (refused
    otherwise, so that a typo cannot scatter scene folders among the user's files)."""


@dataclass(frozen=True)
class Preset:
    family: str
    scenes: dict[str, list[str]]  # split -> scene names
    image_size: int
    detector: str
    perception_preset: str
    per_type: dict[str, int] | None = None
    """AI2-Thor scenes per room type and split; when set, ``scenes`` is re-derived under the
    bake's ``split_scheme`` (the first ``n`` scenes of each split, in number order)."""


def _ithor_subset(
    per_type: dict[str, int],
    room_types: tuple[str, ...] = ROOM_TYPES,
    scheme: str = DEFAULT_SPLIT_SCHEME,
) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for room in room_types:
        names = ithor_scene_names(room)
        for split, n in per_type.items():
            picked = [s for i, s in enumerate(names, 1) if ithor_split_of(i, scheme) == split][:n]
            out[split] += picked
    return out


LINEAGE = {"train": 20, "val": 5, "test": 5}
"""AI2-Thor scenes per room type and split in the paper (§IV-A) and the lineage."""

PRESETS: dict[str, Preset] = {
    # A kitchen and a bathroom to train on, one bathroom each for val and test: seconds to bake.
    # (Bathroom 21 is val and 26 test under both split schemes.)
    "smoke": Preset(
        "ithor",
        {
            "train": ["FloorPlan1", "FloorPlan401"],
            "val": ["FloorPlan421"],
            "test": ["FloorPlan426"],
        },
        128,
        "oracle",
        "smoke",
    ),
    # Every room type, a handful of training scenes, one val and one test scene each.
    "quick": Preset(
        "ithor",
        _ithor_subset({"train": 2, "val": 1, "test": 1}),
        224,
        "oracle",
        "quick",
        {"train": 2, "val": 1, "test": 1},
    ),
    # The commonsense study's world (`cogrnav study`): the paper's scenes (all 120 rooms with the
    # lineage split; `--family robothor`: the 75 apartments) with quick's CPU perception (224 px,
    # oracle detections, the self-pretrained ResNet-18), so it bakes on 2 cores.
    "study": Preset("ithor", _ithor_subset(LINEAGE), 224, "oracle", "quick", LINEAGE),
    # The paper's setup: all 120 rooms (and, separately, the 75 apartments).
    "paper": Preset("ithor", _ithor_subset(LINEAGE), 300, "detr", "paper", LINEAGE),
}


def robothor_splits() -> dict[str, list[str]]:
    return {s: robothor_scene_names(s) for s in ("train", "val", "test")}


def _split_of(family: str, name: str, scheme: str = DEFAULT_SPLIT_SCHEME) -> str:
    if family == "ithor":
        return ithor_split_of(ithor_room_of(name)[1], scheme)
    return robothor_split_of(name)


def _room_type(family: str, name: str) -> str:
    return ithor_room_of(name)[0] if family == "ithor" else "Apartment"


def resolve(cfg: BakeConfig) -> list[tuple[Path, str, dict[str, list[str]], int]]:
    """(root, family, splits, image_size) for each dataset root the config asks for."""
    p = PRESETS[cfg.preset]
    size = cfg.image_size or p.image_size
    families = (
        [cfg.family]
        if cfg.family
        else (["ithor", "robothor"] if cfg.preset == "paper" else [p.family])
    )
    out = []
    for fam in families:
        if fam == p.family and p.per_type is not None:
            splits = _ithor_subset(p.per_type, scheme=cfg.split_scheme)
        elif fam == p.family:
            splits = {k: list(v) for k, v in p.scenes.items()}
        elif fam == "robothor":
            splits = (
                robothor_splits()
                if cfg.preset in ("paper", "study")
                else {
                    "train": robothor_scene_names("train")[: 2 if cfg.preset == "smoke" else 10],
                    "val": robothor_scene_names("val")[:1],
                    "test": robothor_scene_names("test")[: 1 if cfg.preset == "smoke" else 2],
                }
            )
        else:
            splits = _ithor_subset({"train": 20, "val": 5, "test": 5}, scheme=cfg.split_scheme)
        if cfg.scenes:
            splits = {"train": [], "val": [], "test": []}
            for s in cfg.scenes:
                splits[_checked_split_of(fam, s, cfg.split_scheme)].append(s)
        root = cfg.out / fam if len(families) > 1 else cfg.out
        out.append((root, fam, splits, size))
    return out


def _meta_for(
    cfg: BakeConfig, fam: str, splits: dict[str, list[str]], size: int, world: WorldConfig
) -> dict[str, Any]:
    f = FAMILIES[fam]
    names = [n for v in splits.values() for n in v]
    return {
        "format": FORMAT,
        "family": fam,
        "generator": cfg.source,
        "seed": cfg.seed,
        "preset": cfg.preset,
        "shift": cfg.shift,
        **({"room_scale": cfg.room_scale} if cfg.room_scale != 1.0 else {}),
        "image_size": [size, size],
        "fov": world.fov,
        "camera_height": 1.5,
        "visibility_distance": world.visibility_distance,
        "visibility_min_pixels": world.min_pixels(),
        "targets": list(f.targets),
        "categories": list(f.categories),
        "splits": splits,
        "split_scheme": cfg.split_scheme if fam == "ithor" else "robothor-names",
        "scene_room_types": {n: _room_type(fam, n) for n in names},
        "stages": {},
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _checked_split_of(family: str, name: str, scheme: str) -> str:
    """The split of ``--scenes`` name ``name``; a :class:`~cogrnav.errors.UsageError` naming the
    valid names when it is not a scene of ``family``."""
    from cogrnav.errors import UsageError

    try:
        return _split_of(family, name, scheme)
    except (ValueError, KeyError, IndexError):
        example = "FloorPlan1..30, 201..230, 301..330, 401..430" if family == "ithor" else (
            "Train_1_1 .. Train_12_5, Val_1_1 .. Val_3_5, Test_1_1 .."
        )  # fmt: skip
        raise UsageError(
            f"--scenes {name!r} is not a scene of the {family} family; its scenes are named {example}"
        ) from None


def _read_existing_meta(path: Path) -> dict[str, Any]:
    """An existing ``dataset.json`` this bake may continue; a foreign or broken one is refused
    with a message (the bake never adds to a dataset it did not write)."""
    try:
        old = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SystemExit(
            f"{path}: exists but cannot be read as a cogrnav dataset ({e}). Bake into a new "
            f"--out folder."
        ) from None
    if not isinstance(old, dict) or old.get("format") != FORMAT:
        got = old.get("format") if isinstance(old, dict) else type(old).__name__
        raise SystemExit(
            f"{path}: not a {FORMAT!r} dataset (format {got!r}); `cogrnav bake` only continues "
            f"datasets it wrote. Bake into a new --out folder."
        )
    if not isinstance(old.get("splits"), dict) or not isinstance(
        old.get("scene_room_types", {}), dict
    ):
        raise SystemExit(f"{path}: 'splits' or 'scene_room_types' is malformed; re-bake elsewhere")
    old.setdefault("scene_room_types", {})
    return old


def sweep_tmp(root: Path) -> list[Path]:
    """Delete the temporary files (``.NAME.XXXX.tmp``, see ``offline.io.atomic_path``) a killed
    bake left under ``root``; returns them. Only called on a dataset this bake owns."""
    gone = []
    for tmp in Path(root).rglob(".*.tmp"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)
            gone.append(tmp)
    return gone


def _load_or_init_meta(root: Path, fresh: dict[str, Any]) -> dict[str, Any]:
    path = root / "dataset.json"
    if not path.exists():
        write_json_atomic(path, fresh, indent=1)
        return fresh
    old = _read_existing_meta(path)
    # Datasets baked before split schemes existed used odd/even.
    old.setdefault("split_scheme", "odd_even" if old.get("family") == "ithor" else "robothor-names")
    if old["split_scheme"] != fresh.get("split_scheme"):
        raise SystemExit(
            f"{path}: baked with split scheme {old['split_scheme']!r} but this bake asks for "
            f"{fresh.get('split_scheme')!r}. Bake into a new --out folder, or pass "
            f"--split-scheme {old['split_scheme']} to continue the old dataset."
        )
    for k in ("family", "seed", "image_size", "shift", "room_scale"):
        if old.get(k) != fresh.get(k):
            raise SystemExit(
                f"{path}: field {k!r} is {old.get(k)!r} but this bake asks for {fresh.get(k)!r}. "
                "Bake into a new --out folder, or delete the old dataset."
            )
    # Adding scenes to an existing dataset is fine (e.g. --scenes in several calls).
    for split, names in fresh["splits"].items():
        have = old["splits"].setdefault(split, [])
        have += [n for n in names if n not in have]
    old["scene_room_types"].update(fresh["scene_room_types"])
    write_json_atomic(path, old, indent=1)
    return old


def _done_marker(scene_dir: Path, stage: str) -> Path:
    return scene_dir / ".stages" / f"{stage}.done"


def _run_one(
    args: tuple[Stage, str, dict[str, Any], dict[str, Any] | None],
) -> tuple[str, dict[str, Any]]:
    stage, scene_dir, meta, fingerprint = args
    info = stage.run_scene(Path(scene_dir), meta) or {}
    marker = _done_marker(Path(scene_dir), stage.name)
    rec: dict[str, Any] = {"stage": stage.name, "time": time.time(), **info}
    if fingerprint is not None:
        rec["fingerprint"] = fingerprint
    write_json_atomic(marker, rec)
    return scene_dir, info


def stage_fingerprint(cfg: BakeConfig, stage: str, size: int) -> dict[str, Any]:
    """What determines a stage's output files besides the dataset's own settings: recorded in
    every done marker and in ``dataset.json`` ``stages.{stage}.fingerprint``; a resumed bake
    that asks for something else is refused (:func:`check_stage_fingerprint`)."""
    from cogrnav.fingerprint import file_sha256

    if stage == "world":
        return {
            "source": cfg.source, "seed": cfg.seed, "shift": cfg.shift, "image_size": size,
            "image_format": cfg.image_format,
            **({"room_scale": cfg.room_scale} if cfg.room_scale != 1.0 else {}),
        }  # fmt: skip
    if stage == "resnet18":
        w = cfg.resnet_weights
        if cfg.features == "detector":
            return {
                "weights": "detector trunk",
                "perception_preset": PRESETS[cfg.preset].perception_preset,
                "detector_arch": cfg.detector_arch,
            }
        return {
            "weights": "user file" if w is not None else "self-pretrained",
            "weights_sha256": file_sha256(w) if w is not None else None,
            "perception_preset": None if w is not None else PRESETS[cfg.preset].perception_preset,
        }
    if stage == "detr":
        det = cfg.detector or PRESETS[cfg.preset].detector
        req = {
            "detector": det,
            "perception_preset": PRESETS[cfg.preset].perception_preset if det == "detr" else None,
        }
        if cfg.detector_arch is not None:  # only when set: earlier bakes keep their request
            req["detector_arch"] = cfg.detector_arch
        return req
    return {}


def check_stage_fingerprint(
    stage: str, root: Path, meta: dict[str, Any], scenes: list[str], fingerprint: dict[str, Any]
) -> None:
    """Refuse (SystemExit naming what changed) to continue a stage whose finished scenes, or
    whose prepared state in ``dataset.json``, were made with another ``fingerprint``. Markers
    written before fingerprints existed cannot be checked and are accepted."""
    from cogrnav.fingerprint import differences

    recorded = (meta.get("stages", {}).get(stage) or {}).get("fingerprint")
    if isinstance(recorded, dict) and recorded != fingerprint:
        where, diff = "dataset.json", differences(recorded, fingerprint)
    else:
        where, diff = "", []
        for s in scenes:
            m = _done_marker(root / s, stage)
            if not m.is_file():
                continue
            try:
                have = json.loads(m.read_text()).get("fingerprint")
            except (OSError, ValueError, AttributeError):
                have = None
            if isinstance(have, dict) and have != fingerprint:
                where, diff = f"{s}/.stages/{stage}.done", differences(have, fingerprint)
                break
    if diff:
        raise SystemExit(
            f"{root}: the {stage!r} stage was baked with other inputs ({where}: "
            f"{'; '.join(diff)}). Bake into a new --out folder, repeat the flags that made "
            f"it, or delete the scenes' .stages/{stage}.done markers (and "
            f"dataset.json stages.{stage}) to redo the stage."
        )


def _pool_init() -> None:
    # Several worker processes share 2 cores: one thread each avoids oversubscription.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def check_disk_space(stage: Stage, root: Path, todo: list[str]) -> None:
    """Refuse a stage that cannot fit on the disk before it starts (the ResNet-18 maps are ~80 %
    of a dataset: 29 GB for the 75 RoboThor-like apartments), instead of an hour into it.

    A stage that declares ``bytes_per_view`` needs at least that much per view of the scenes it
    has left (their view counts are in the world stage's markers); scenes the world stage has
    not rendered yet count 0, so the estimate never exceeds what the stage will write."""
    per_view = int(getattr(stage, "bytes_per_view", 0))
    if per_view <= 0:
        return
    views = 0
    for s in todo:
        try:
            views += int(json.loads(_done_marker(root / s, "world").read_text()).get("views", 0))
        except (OSError, ValueError, TypeError):
            continue
    need = views * per_view
    free = disk_free(root)
    if need > free:
        from cogrnav.errors import DataError

        raise DataError(
            f"the {stage.name} stage of {root} will write at least {need / 1e9:.1f} GB "
            f"({views:,} views of {len(todo)} scenes at {per_view / 1e3:.0f} KB or more each), "
            f"but its disk has {free / 1e9:.1f} GB free. Free space, bake to a larger disk "
            "(--out), or bake fewer scenes (--scenes); then rerun the same command: finished "
            "scenes and stages are kept"
        )


def run_stage(
    stage: Stage,
    root: Path,
    meta: dict[str, Any],
    scenes: list[str],
    workers: int,
    progress: bool,
    fingerprint: dict[str, Any] | None = None,
) -> None:
    """Run one stage over the scenes that have not finished it yet (a tqdm bar on stderr).

    With ``fingerprint`` (:func:`stage_fingerprint`) finished scenes are reused only when they
    were made with the same one (else SystemExit, :func:`check_stage_fingerprint`)."""
    from tqdm import tqdm

    if fingerprint is not None:
        check_stage_fingerprint(stage.name, root, meta, scenes, fingerprint)
    todo = [s for s in scenes if not _done_marker(root / s, stage.name).exists()]
    if not todo:
        return
    check_disk_space(stage, root, todo)
    if stage.name not in meta.get("stages", {}) or not meta["stages"][stage.name]:
        meta.setdefault("stages", {})[stage.name] = stage.prepare(root, meta, scenes) or {}
        if fingerprint is not None:
            meta["stages"][stage.name]["fingerprint"] = fingerprint
        write_json_atomic(root / "dataset.json", meta, indent=1)
    parallel = getattr(stage, "parallel", True) and workers > 1 and len(todo) > 1
    jobs = [(stage, str(root / s), meta, fingerprint) for s in todo]
    with tqdm(
        total=len(todo), desc=f"{stage.name:<9}", unit="scene", file=sys.stderr,
        disable=not progress, dynamic_ncols=True,
    ) as bar:  # fmt: skip
        if parallel:
            ctx = mp.get_context("spawn")  # fresh EGL/torch state per worker
            with ctx.Pool(min(workers, len(todo)), initializer=_pool_init) as pool:
                for scene_dir, info in pool.imap_unordered(_run_one, jobs):
                    bar.set_postfix_str(_summary(scene_dir, info), refresh=False)
                    bar.update(1)
        else:
            for job in jobs:
                scene_dir, info = _run_one(job)
                bar.set_postfix_str(_summary(scene_dir, info), refresh=False)
                bar.update(1)


def _summary(scene_dir: str, info: dict[str, Any]) -> str:
    name = Path(scene_dir).name
    if "views" in info and "seconds" in info:
        return f"{name}: {info['views']} views, {info['views'] / max(info['seconds'], 1e-9):.0f} views/s"
    return name


def make_stages(cfg: BakeConfig, size: int, world: WorldConfig) -> list[Stage]:
    stages: list[Stage]
    if cfg.source == "ai2thor":
        from cogrnav.sources.ai2thor import Ai2ThorWorldStage

        stages = [Ai2ThorWorldStage(world)]
    else:
        stages = [WorldStage(world, seed=cfg.seed, shift=cfg.shift, room_scale=cfg.room_scale)]
    if cfg.perception:
        from cogrnav.perception.config import PerceptionConfig
        from cogrnav.perception.stages import make_stages as perception_stages

        pcfg = PerceptionConfig.preset(PRESETS[cfg.preset].perception_preset)
        pcfg.detector = cfg.detector or PRESETS[cfg.preset].detector  # type: ignore[assignment]
        if cfg.detector_arch is not None:
            from cogrnav.errors import UsageError

            if pcfg.detector != "detr":
                raise UsageError(
                    f"--detector-arch {cfg.detector_arch} chooses the learned detector: add "
                    "--detector detr (this bake's detector is the oracle)"
                )
            try:
                pcfg.with_arch(PRESETS[cfg.preset].perception_preset, cfg.detector_arch)
            except ValueError as e:
                raise UsageError(f"--detector-arch: {e}") from e
        if cfg.resnet_weights is not None:
            pcfg.resnet_weights = cfg.resnet_weights
        pcfg.features = cfg.features
        try:
            pcfg.check_features()
        except ValueError as e:
            from cogrnav.errors import UsageError

            raise UsageError(f"--features {cfg.features}: {e}") from e
        pcfg.progress = pcfg.progress and cfg.progress
        if cfg.perception_device is not None:
            pcfg.device = cfg.perception_device
        pcfg.parallel = cfg.parallel_perception
        stages += perception_stages(pcfg)
    return stages


def bake(cfg: BakeConfig) -> list[Path]:
    """Bake every dataset root the config describes; returns the roots."""
    roots = []
    from cogrnav.errors import UsageError, check_out_dir, check_range

    if cfg.source == "lineage" or cfg.from_ is not None:
        from cogrnav.sources.lineage import bake_lineage

        if cfg.source != "lineage" or cfg.from_ is None:
            raise UsageError("--from DIR and --source lineage go together (docs/real-data.md)")
        return [
            bake_lineage(
                cfg.from_, cfg.out, scenes=cfg.scenes, resnet_weights=cfg.resnet_weights,
                device=cfg.perception_device or "auto", seed=cfg.seed, force=cfg.force,
                episodes=cfg.episodes, progress=cfg.progress,
            )
        ]  # fmt: skip

    check_range("--workers", cfg.workers, low=0)
    check_range("--image-size", cfg.image_size)
    from cogrnav.scenes import SHIFTS

    if cfg.shift is not None and cfg.shift not in SHIFTS:
        # Caught here, not in the world stage's worker: before --out is made or a scene is drawn.
        raise UsageError(
            f"--shift {cfg.shift!r} is not a placement shift; choose one of "
            f"{', '.join(sorted(SHIFTS))} (docs/study.md), or leave --shift out"
        )
    from cogrnav.scenes.generator import ROOM_SCALE_RANGE

    if not ROOM_SCALE_RANGE[0] <= cfg.room_scale <= ROOM_SCALE_RANGE[1]:
        raise UsageError(
            f"--room-scale must be in [{ROOM_SCALE_RANGE[0]:g}, {ROOM_SCALE_RANGE[1]:g}], "
            f"got {cfg.room_scale}"
        )
    for root, fam, splits, size in resolve(cfg):
        if cfg.room_scale != 1.0 and (fam != "ithor" or cfg.source != "synthetic"):
            raise UsageError(
                f"--room-scale {cfg.room_scale:g} applies to the embedded AI2-Thor-like rooms "
                f"only (here: --source {cfg.source}, family {fam}); pass --family ithor and "
                "leave --source at synthetic, or drop --room-scale"
            )
        world = WorldConfig(image_size=(size, size), image_format=cfg.image_format)
        check_out_dir(root, cfg.force, (root / "dataset.json").is_file())
        root.mkdir(parents=True, exist_ok=True)
        meta = _load_or_init_meta(root, _meta_for(cfg, fam, splits, size, world))
        swept = sweep_tmp(root)  # half-written files of a killed bake
        if swept:
            log.info(f"removed {len(swept)} temporary files left by an interrupted bake in {root}")
        scenes = [n for v in splits.values() for n in v]
        workers = cfg.workers or os.cpu_count() or 1
        t0 = time.perf_counter()
        for stage in make_stages(cfg, size, world):
            fp = stage_fingerprint(cfg, stage.name, size)
            run_stage(stage, root, meta, scenes, workers, cfg.progress, fp)
        if cfg.episodes:
            from cogrnav.envs.episodes import write_episode_lists

            write_episode_lists(root, seed=cfg.seed)
        log.info(f"baked {len(scenes)} scenes into {root} in {time.perf_counter() - t0:.1f} s")
        roots.append(root)
    return roots


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(
        BakeConfig,
        args=sys.argv[1:] if argv is None else argv,
        prog="cogrnav bake",
        description=__doc__,
    )
    from cogrnav.cli import apply_quiet

    bake(apply_quiet(cfg))
    return 0


__all__ = ["PRESETS", "BakeConfig", "bake", "main", "run_stage"]
