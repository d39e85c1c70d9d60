"""Shared fixtures. ``smoke_root`` bakes the real smoke dataset once per test session."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


@pytest.fixture(scope="session")
def smoke_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The `smoke` preset baked with the real scene generator, renderer and perception stages."""
    from cogrnav.sources.bake import BakeConfig, bake

    out = tmp_path_factory.mktemp("smoke") / "data"
    (root,) = bake(BakeConfig(out=out, preset="smoke", progress=False, workers=2))
    return root


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """One intra-op thread for a test module: on a shared 2-core machine two spinning OpenMP
    threads per process make small convolutions ~10x slower, not faster. Use with
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
