"""``--device``: the one place that turns ``auto`` / ``cpu`` / ``cuda`` / ``cuda:1`` into a torch
device (every verb that takes ``--device`` goes through :func:`resolve_device`)."""

from __future__ import annotations

import torch

from cogrnav.errors import UsageError


def resolve_device(name: str | torch.device) -> torch.device:
    """``auto`` -> CUDA when available, else CPU; other names checked (a clear
    :class:`~cogrnav.errors.UsageError` for an unknown name or CUDA that is absent)."""
    if isinstance(name, torch.device):
        dev = name
    else:
        text = str(name).strip().lower()
        if text == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        try:
            dev = torch.device(text)
        except (RuntimeError, ValueError):
            raise UsageError(
                f"--device {name!r} is not a device; use auto, cpu, cuda or cuda:N"
            ) from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise UsageError(f"--device {name!s} but CUDA is not available; use --device cpu")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise UsageError(
                f"--device {name!s}: only {torch.cuda.device_count()} CUDA device(s) visible"
            )
    elif dev.type not in ("cpu", "cuda", "mps"):
        raise UsageError(f"--device {name!s} is not supported; use auto, cpu, cuda or cuda:N")
    return dev


__all__ = ["resolve_device"]
