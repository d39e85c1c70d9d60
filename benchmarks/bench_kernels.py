"""The measurements behind the trainer's kernel choices, side by side in one run (1 thread).

    python benchmarks/bench_kernels.py            # add --compile to include torch.compile (~1 min)

* the visual 1x1 projection (B = 128 maps of 512 x 7 x 7 -> 64): ``nn.Conv2d`` in fp32, the same
  as one matmul over channels-last pixels in fp32 and in bf16 (``cogrnav.models.init.pointwise``);
* Adam on the paper-size COGR+TVD (3.9M parameters): foreach vs fused;
* TVD's masked attention core (B = 64, 4 heads, 49 queries x 22 keys), forward + backward under
  bf16 autocast: the generic ``masked_softmax`` on bf16 logits (the code before), the same in
  float32, and ``MaskedMultiheadAttention``'s fused float32 key bias;
* with ``--compile``: the quick-size COGR+TVD training step (64 envs, a 5-step rollout under bf16
  autocast, backward, fused Adam) eager vs ``torch.compile``, and the compilation time.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import tyro


@dataclass
class KernelBench:
    compile: bool = False
    """Also time torch.compile on the training step (compilation takes about a minute)."""
    repeats: int = 20
    """Timed repetitions per kernel."""


def _ms(f: Callable[[], object], n: int) -> float:
    for _ in range(3):
        f()
    t = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t) / n * 1e3


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(KernelBench, args=argv, description=__doc__)
    import torch
    from rich.console import Console
    from rich.table import Table

    from cogrnav.models import ModelConfig, build_agent
    from cogrnav.models.init import pointwise

    torch.set_num_threads(1)
    tab = Table(title="kernels, 1 thread")
    for c in ("what", "variant", "ms", "x first"):
        tab.add_column(c, justify="right")

    def rows(what: str, items: list[tuple[str, float]]) -> None:
        for name, ms in items:
            tab.add_row(what, name, f"{ms:.2f}", f"{items[0][1] / ms:.1f}")

    with torch.no_grad():
        conv = torch.nn.Conv2d(512, 64, 1)
        x = torch.randn(128, 512, 7, 7)
        cl = x.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)  # the store's layout
        cl16 = cl.to(torch.bfloat16)
        conv16 = torch.nn.Conv2d(512, 64, 1).to(torch.bfloat16)
        rows(
            "1x1 projection, B=128",
            [
                ("Conv2d fp32", _ms(lambda: conv(x), cfg.repeats)),
                ("matmul channels-last fp32", _ms(lambda: pointwise(conv, cl), cfg.repeats)),
                ("matmul channels-last bf16", _ms(lambda: pointwise(conv16, cl16), cfg.repeats)),
            ],
        )

    from cogrnav.models.graph import masked_softmax

    def bf16_softmax(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        # masked_softmax as it was: expanded mask, softmax in the logits' dtype (bf16 here).
        mask = mask.expand_as(logits)
        filled = logits.masked_fill(~mask, torch.finfo(logits.dtype).min)
        return torch.softmax(filled, dim=-1) * mask.to(logits.dtype)

    gen = torch.Generator().manual_seed(0)
    qa = torch.randn(64, 4, 49, 16, generator=gen, requires_grad=True)
    ka = torch.randn(64, 4, 22, 16, generator=gen, requires_grad=True)
    va = torch.randn(64, 4, 22, 16, generator=gen, requires_grad=True)
    keys = torch.rand(64, 22, generator=gen) < 0.5

    def attention(kind: str) -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            logits = qa @ ka.transpose(-1, -2)
            if kind == "fused":
                bias = torch.zeros(64, 22).masked_fill(~keys, -1.7e38)[:, None, None, :]
                w = torch.softmax(torch.add(bias, logits, alpha=0.25), dim=-1).to(va.dtype)
                ctx = w @ (va * keys[:, None, :, None].to(va.dtype))
            else:
                f = bf16_softmax if kind == "bf16" else masked_softmax
                ctx = f(logits * 0.25, keys[:, None, None, :]) @ va
        ctx.float().sum().backward()

    rows(
        "TVD attention fwd+bwd, B=64",
        [
            (name, _ms(lambda k=kind: attention(k), cfg.repeats))
            for name, kind in (
                ("masked_softmax, bf16 (before)", "bf16"),
                ("masked_softmax, float32", "fp32"),
                ("fused float32 key bias (now)", "fused"),
            )
        ],
    )

    big = build_agent(
        ModelConfig.preset("cogr_tvd"), torch.rand(22, 22), torch.randn(22, 50), torch.arange(22)
    )
    for p in big.parameters():
        p.grad = torch.randn_like(p)
    timings = []
    for name, kw in (("foreach", {"foreach": True}), ("fused", {"fused": True})):
        opt = torch.optim.Adam(big.parameters(), 1e-4, **kw)  # type: ignore[arg-type]
        timings.append((name, _ms(opt.step, cfg.repeats)))
    n_par = sum(p.numel() for p in big.parameters())
    rows(f"Adam step, {n_par / 1e6:.1f}M params", timings)

    if cfg.compile:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_models import random_obs

        b = 64
        agent = build_agent(
            ModelConfig.preset("cogr_tvd", hidden_dim=128, state_dim=128),
            torch.rand(22, 22), torch.randn(22, 50), torch.arange(22),
        )  # fmt: skip
        obs = random_obs(b, 22, 22, torch.Generator().manual_seed(0))
        obs["visual"] = obs["visual"].contiguous(memory_format=torch.channels_last).bfloat16()
        obs["det_features"] = obs["det_features"].bfloat16()
        opt = torch.optim.Adam(agent.parameters(), 1e-3, fused=True)
        steps = []
        for name, model in (("eager", agent), ("torch.compile", torch.compile(agent))):

            def step(m: torch.nn.Module = model) -> None:
                h = agent.initial_state(b)
                loss = torch.zeros(())
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    for _ in range(5):
                        logits, value, h = m(obs, h)
                        loss = loss + logits.float().sum() + value.float().sum()
                opt.zero_grad()
                loss.backward()
                opt.step()

            t = time.perf_counter()
            step()
            warm = time.perf_counter() - t
            ms = _ms(step, max(cfg.repeats // 2, 3))
            steps.append((f"{name} (first step {warm:.1f} s)", ms))
        rows("quick-size train step, B=64 x 5", steps)
        tab.add_row("", "frames/s eager / compiled",
                    " / ".join(f"{5 * b / (ms / 1e3):,.0f}" for _, ms in steps), "")  # fmt: skip
    Console().print(tab)
    return 0


if __name__ == "__main__":
    sys.exit(main())
