"""``--amp``: the one place that decides whether the model runs under bf16 autocast.

bf16 pays on CPUs whose matrix units take it natively (Intel AMX / AVX512-BF16): on the 2-core
Xeon dev VM the visual projection's 6,272 x 512 x 64 matmul takes 3.05 ms in fp32 and 0.55 ms in
bf16 (``benchmarks/bench_kernels.py``, docs/benchmarks.md). Elsewhere
(no bf16 units) it is emulated and slower, so ``auto`` enables it only where it exists. On CUDA,
``auto`` uses bf16 on GPUs that support it. Parameters, optimizer state, losses and the LSTM stay
float32 (autocast), so only the matmul inputs are rounded.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path
from typing import Literal

import torch

Amp = Literal["auto", "off", "bf16"]


@lru_cache(maxsize=1)
def cpu_has_bf16_units() -> bool:
    """True when the CPU advertises AMX-BF16 or AVX512-BF16 (Linux ``/proc/cpuinfo`` flags)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    flags = set()
    for line in text.splitlines():
        if line.startswith("flags"):
            flags.update(line.split(":", 1)[1].split())
            break
    return bool({"amx_bf16", "avx512_bf16"} & flags)


def resolve_amp(name: str, device: torch.device | str) -> torch.dtype | None:
    """The autocast dtype for ``--amp NAME`` on ``device`` (None: full float32)."""
    dev = torch.device(device)
    if name == "off":
        return None
    if name == "bf16":
        return torch.bfloat16
    if name != "auto":
        raise ValueError(f"--amp {name!r}: use auto, off or bf16")
    if dev.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else None
    if dev.type == "cpu":
        return torch.bfloat16 if cpu_has_bf16_units() else None
    return None


@contextlib.contextmanager
def autocast(device: torch.device | str, dtype: torch.dtype | None) -> Iterator[None]:
    """``torch.autocast`` for ``device`` when ``dtype`` is set, else nothing."""
    dev = torch.device(device)
    if dtype is None:
        yield
        return
    with torch.autocast(device_type=dev.type, dtype=dtype):
        yield


def store_dtype(amp: torch.dtype | None) -> Literal["float16", "bfloat16"]:
    """Feature-store dtype: bf16 under bf16 autocast (no per-step cast), float16 otherwise (the
    dataset's own precision, so float32 gathers are exact)."""
    return "bfloat16" if amp == torch.bfloat16 else "float16"
