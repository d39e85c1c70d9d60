"""The torchrun / DDP path in the default run: 2 gloo ranks on the tiny dataset, one update.

``tests/test_train.py::test_distributed_two_ranks_gloo`` (marked slow) runs longer; this one
checks the same wiring in seconds, and that a rank whose side checkpoint
(``checkpoints/rank{r}/``) is missing refuses to resume with rank 0's state (issue 15).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from tests.test_train_helpers import ddp_rank, free_port, make_data, small

from cogrnav.errors import DataError
from cogrnav.train.batched import BatchedTrainer
from cogrnav.train.checkpoint import list_checkpoints, load_checkpoint
from cogrnav.train.distributed import DistInfo


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_two_ranks_gloo_tiny_and_missing_side_checkpoint(tmp_path: Path) -> None:
    import torch.multiprocessing as mp

    root, _ = make_data(tmp_path / "d")
    # 2 ranks x 2 envs x 8 steps = 32 frames: one DDP update, one checkpoint.
    cfg = small(root, tmp_path / "ddp", variant="baseline", num_envs=2, total_frames=32,
                checkpoint_every=32, log_every=32)  # fmt: skip
    mp.start_processes(
        ddp_rank, args=(2, free_port(), cfg, str(tmp_path)), nprocs=2, start_method="spawn"
    )
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert _same(r0["model"], r1["model"])  # DDP averaged both ranks' gradients
    assert r0["result"]["frames"] == 32 and r0["result"]["updates"] == 1
    (ckpt,) = list_checkpoints(cfg.out)
    assert _same(load_checkpoint(ckpt)["model"], r0["model"])
    side = cfg.out / "checkpoints" / "rank1" / ckpt.name
    assert side.is_file()  # rank 1 keeps its own env / RNG state

    # Without its side checkpoint rank 1 must not continue with rank 0's envs and RNGs. (The
    # resume itself is BatchedTrainer._load on rank 1; a second 2-process job would take ~15 s
    # more, so _load runs here on a stand-in trainer that sits at rank 1 of 2.)
    shutil.rmtree(side.parent)
    with pytest.raises(DataError, match="rank 1 cannot resume") as e:
        BatchedTrainer._load(_stand_in(rank=1, world_size=2), ckpt)  # type: ignore[arg-type]
    assert str(side) in str(e.value)
    # A job of another size still gets the size message.
    with pytest.raises(ValueError, match="--nproc_per_node"):
        BatchedTrainer._load(_stand_in(rank=1, world_size=3), ckpt)  # type: ignore[arg-type]


def _stand_in(rank: int, world_size: int) -> SimpleNamespace:
    """What ``BatchedTrainer._load`` touches before the side checkpoint."""
    sink = SimpleNamespace(load_state_dict=lambda sd: None)
    return SimpleNamespace(
        agent=sink, optimizer=sink, info=DistInfo(rank=rank, local_rank=rank, world_size=world_size)
    )
