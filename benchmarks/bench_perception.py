"""Perception bake throughput (views/s) per stage, and the full paper bake time it implies.

    python benchmarks/bench_perception.py                       # 64 toy frames at 300x300, CPU
    python benchmarks/bench_perception.py --views 256 --threads 2 --detr-preset quick
    python benchmarks/bench_perception.py --device cuda --detr-preset paper --views 1024

Stages timed on the same frames, each through its real ``run_scene`` (decode, resize, forward,
HDF5 write): ``resnet18`` (the (1,512,7,7) maps), ``oracle`` (layer3 + box pooling) and ``detr``
(inference with an untrained detector of the preset's size: the cost does not depend on the
weights). Also timed: a few DETR and ResNet self-pretraining optimiser steps. The paper estimate
multiplies by the view count of the paper preset (reachable points x 16 of every generated scene;
counted by generating the 120 rooms + 75 apartments, or given with ``--paper-views``).
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import tyro

from cogrnav.perception.config import PerceptionConfig
from cogrnav.perception.detr import (
    DETR_WEIGHTS,
    build_detr,
    init_backbone,
    save_detr,
    train_detr,
)
from cogrnav.perception.resnet import pretrain_resnet
from cogrnav.perception.stages import DetectionStage, ResNetStage, load_resnet
from cogrnav.perception.toy import make_toy_dataset


@dataclass
class BenchConfig:
    """Perception benchmark settings."""

    views: int = 64
    """Frames to push through each stage."""
    size: int = 300
    """Square frame size (the lineage renders 300x300)."""
    threads: int = 0
    """torch intra-op threads (0 = torch default)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Where the networks run."""
    detr_preset: Literal["smoke", "quick", "paper"] = "quick"
    """DETR size to time (quick = the 2-core CPU config, paper = the GPU config)."""
    train_steps: int = 5
    """Optimiser steps timed for DETR training and ResNet self-pretraining (0 = skip)."""
    count_views: bool = True
    """Generate every paper-preset scene (seed 0) to count its views (~15 s on 2 cores)."""
    paper_views: int = 0
    """View count of the paper preset to extrapolate to (0 = count it, see --count-views)."""


def count_paper_views() -> int:
    from cogrnav.categories import ROOM_TYPES, ithor_scene_names, robothor_scene_names
    from cogrnav.scenes import generate

    names = [n for r in ROOM_TYPES for n in ithor_scene_names(r)]
    names += [n for s in ("train", "val", "test") for n in robothor_scene_names(s)]
    return sum(16 * len(generate(n, seed=0).reachable) for n in names)


def _time_stage(stage: object, root: Path, scene: str, meta: dict) -> float:
    info = stage.run_scene(root / scene, meta)  # type: ignore[attr-defined]
    return float(info["views"]) / max(float(info["seconds"]), 1e-9)


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(BenchConfig, args=argv)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    dev = torch.device(cfg.device)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {dev}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        splits = {"train": ["FloorPlan1"], "val": ["FloorPlan21"], "test": []}
        make_toy_dataset(root, splits, views_per_scene=cfg.views, size=cfg.size, fmt="jpeg")
        meta = json.loads((root / "dataset.json").read_text())
        pcfg = PerceptionConfig.preset("smoke")
        pcfg.device = cfg.device
        pcfg.progress = False
        pcfg.batch_size = 32
        pcfg.detr = PerceptionConfig.preset(cfg.detr_preset).detr
        rs = ResNetStage(pcfg)
        meta["stages"]["resnet18"] = rs.prepare(root, meta, ["FloorPlan1"])  # 3-step weights
        rs.run_scene(root / "FloorPlan21", meta)  # warm-up
        results = {"resnet18": _time_stage(rs, root, "FloorPlan21", meta)}

        pcfg.detector = "oracle"
        ds = DetectionStage(pcfg)
        results["oracle"] = _time_stage(ds, root, "FloorPlan21", meta)

        model = build_detr(pcfg.detr, list(meta["categories"]))
        if pcfg.detr.inputs == "resnet18_maps":
            init_backbone(model, load_resnet(root, dev)[0].state_dict())
        save_detr(
            model,
            root / DETR_WEIGHTS,
            {"config": {"image_size": pcfg.detr.image_size, "inputs": pcfg.detr.inputs}},
        )
        pcfg.detector = "detr"
        dd = DetectionStage(pcfg)
        dd.run_scene(root / "FloorPlan21", meta)  # warm-up
        results[f"detr ({cfg.detr_preset}, {pcfg.detr.image_size}px)"] = _time_stage(
            dd, root, "FloorPlan21", meta
        )
        for name, vps in results.items():
            print(f"  {name:<24} {vps:8.1f} views/s")

        if cfg.train_steps > 0:
            tcfg = PerceptionConfig.preset(cfg.detr_preset).detr
            full_steps = tcfg.steps
            tcfg.steps, tcfg.log_every = cfg.train_steps, 0
            sd = None
            if tcfg.inputs == "resnet18_maps":  # trains on the stored maps of the scene
                rs.run_scene(root / "FloorPlan1", meta)
                sd = load_resnet(root, dev)[0].state_dict()
            _, prov = train_detr(
                [root / "FloorPlan1"], list(meta["categories"]), 1, tcfg, dev, 0, sd
            )
            dps = prov["seconds"] / cfg.train_steps
            print(
                f"  detr train step         {dps:8.3f} s/step (batch {tcfg.batch_size}); "
                f"the preset's {full_steps} steps ~ {full_steps * dps / 60:.1f} min"
            )
            q = PerceptionConfig.preset("quick" if cfg.device == "cpu" else "paper")
            t0 = time.perf_counter()
            pretrain_resnet(
                [root / "FloorPlan1"], list(meta["categories"]), 1, cfg.train_steps,
                q.pretrain_batch, q.pretrain_lr, q.pretrain_image_size, 0, dev,
            )  # fmt: skip
            rps = (time.perf_counter() - t0) / cfg.train_steps
            print(
                f"  resnet pretrain step    {rps:8.3f} s/step (batch {q.pretrain_batch}, "
                f"{q.pretrain_image_size}px); the preset's {q.pretrain_steps} steps ~ "
                f"{q.pretrain_steps * rps / 60:.1f} min"
            )

    views = cfg.paper_views or (count_paper_views() if cfg.count_views else 0)
    if views:
        per_view = sum(1.0 / v for k, v in results.items() if k != "oracle")
        print(
            f"paper preset: {views} views -> resnet18 + detr inference ~ {views * per_view / 3600:.1f} h "
            f"on this machine ({views / results['resnet18'] / 3600:.1f} h resnet18 alone)"
        )
    else:
        print("paper preset view count unknown: pass --count-views or --paper-views N")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
