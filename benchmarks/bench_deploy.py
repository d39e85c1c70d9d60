"""Deployment latency: one camera frame -> one action, per step, at the lineage's 224 px.

    python benchmarks/bench_deploy.py                      # quick-size model + quick DETR, CPU
    python benchmarks/bench_deploy.py --checkpoint RUN --detector dataset   # a real run
    python benchmarks/bench_deploy.py --device cuda

Without ``--checkpoint`` it times the issue's configuration with untrained weights (latency does
not depend on the values): a quick-size COGR+TVD (hidden 128), the ``quick`` preset's DETR
(stored-map inputs, 25 queries, 2+2 layers) and ResNet-18, all through
:class:`cogrnav.deploy.OnlineAgent` (frame resize -> ResNet-18 -> DETR -> slots -> policy).
Prints the mean / median / p90 step time and its split into ResNet-18, detector and policy.
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import tyro


@dataclass
class BenchConfig:
    checkpoint: Path | None = None
    """a run folder or checkpoint; None: untrained quick-size COGR+TVD with the quick DETR"""
    data: Path | None = None
    """the checkpoint's dataset (default: the one its config names)"""
    detector: str = "dataset"
    """with --checkpoint: the online detector (dataset, hf:FOLDER, none)"""
    frame: int = 224
    """camera frame size (square, pixels)"""
    steps: int = 50
    """timed steps (after 5 warm-up steps)"""
    threads: int = 1
    """torch CPU threads (1: on a shared 2-core machine 2 threads were several times slower)"""
    device: str = "cpu"
    """cpu or cuda"""
    bf16: str = "auto"
    """bfloat16 autocast of the ResNet-18: auto (as the bake: CUDA, AMX/AVX512-BF16 CPUs), on, off"""


def _untrained(device: torch.device, bf16: bool) -> Any:
    from cogrnav.categories import ITHOR
    from cogrnav.deploy.agent import OnlineAgent
    from cogrnav.deploy.detectors import DetrDetector
    from cogrnav.models.config import ModelConfig
    from cogrnav.perception.config import PerceptionConfig
    from cogrnav.perception.detr import build_detr
    from cogrnav.perception.resnet import ResNet18
    from cogrnav.train.builder import build_for_family
    from cogrnav.train.policy import Policy

    fam = ITHOR
    prior = torch.rand(len(fam.targets), len(fam.categories)).numpy()
    agent, build = build_for_family(
        ModelConfig.preset("cogr_tvd", hidden_dim=128, state_dim=128), fam, prior
    )
    agent = agent.to(device).eval()
    dcfg = PerceptionConfig.preset("quick").detr
    detr = build_detr(dcfg, list(fam.categories)).to(device).eval()
    det = DetrDetector(detr, dcfg.inputs, dcfg.image_size, dcfg.score_threshold, device, "detr")
    info = {"model_build": build}
    return OnlineAgent(
        Policy(agent, device, info), fam, ResNet18().to(device).eval(), det, device, {}, bf16
    )


def main() -> None:
    cfg = tyro.cli(BenchConfig)
    torch.set_num_threads(cfg.threads)
    from cogrnav.deploy.agent import resolve_bf16
    from cogrnav.perception.data import resolve_device

    device = resolve_device(cfg.device)
    if cfg.checkpoint is not None:
        from cogrnav.deploy import load_online_agent

        agent = load_online_agent(
            cfg.checkpoint, cfg.data, cfg.detector, cfg.device,
            allow_detector_mismatch=True, bf16=cfg.bf16,
        )  # fmt: skip
        what = f"checkpoint {cfg.checkpoint}, detector {cfg.detector}"
    else:
        agent = _untrained(device, resolve_bf16(cfg.bf16, device))
        what = "untrained quick-size cogr_tvd (hidden 128) + quick DETR (stored-map inputs)"
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (cfg.frame, cfg.frame, 3), dtype=np.uint8) for _ in range(8)]
    target = agent.family.targets[0]
    parts: dict[str, list[float]] = {"resnet": [], "detector": [], "policy": []}
    total: list[float] = []
    for i in range(5 + cfg.steps):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        step = agent.step(frames[i % len(frames)], target)
        if device.type == "cuda":
            torch.cuda.synchronize()
        dt = time.perf_counter() - t0
        if i >= 5:
            total.append(dt)
            for k in parts:
                parts[k].append(step.seconds.get(k, 0.0))
    ms = sorted(1000 * t for t in total)
    out = {
        "what": what,
        "device": str(device),
        "threads": cfg.threads,
        "frame": f"{cfg.frame}x{cfg.frame}",
        "bf16": agent.bf16,
        "steps": cfg.steps,
        "mean_ms": round(statistics.mean(ms), 1),
        "median_ms": round(statistics.median(ms), 1),
        "p90_ms": round(ms[int(0.9 * (len(ms) - 1))], 1),
        "hz": round(1000 / statistics.mean(ms), 1),
        "split_mean_ms": {k: round(1000 * statistics.mean(v), 1) for k, v in parts.items()},
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
