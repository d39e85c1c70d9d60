"""Fast unit tests of the training plumbing: config, checkpoints, RNG capture, resume merge."""

from __future__ import annotations

import json
import pickle
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from cogrnav.train.checkpoint import (
    capture_rng,
    checkpoint_frames,
    checkpoint_path,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    prune_checkpoints,
    resolve_checkpoint,
    restore_rng,
    save_checkpoint,
)
from cogrnav.train.config import TrainConfig, preset
from cogrnav.train.launch import merge_for_resume


def test_config_roundtrip_presets_and_validation(tmp_path: Path) -> None:
    cfg = preset(
        "smoke", data=Path("d"), out=tmp_path / "r", prior=Path("p.json"), tags={"row": "4"}
    )
    assert cfg.preset == "smoke" and cfg.model.hidden_dim == 32 and cfg.lr == 1e-4
    assert cfg.hidden_dim is None  # the short flag is unset; the preset sizes live in .model
    cfg.save(tmp_path / "c.json")
    back = TrainConfig.load(tmp_path / "c.json")
    assert back == cfg and isinstance(back.prior, Path)
    assert preset("paper").total_episodes == 6_000_000  # paper §IV-A
    with pytest.raises(ValueError, match="--data DIR"):
        TrainConfig().validate()
    with pytest.raises(ValueError, match="num_envs must be > 0"):
        TrainConfig(data=Path("d"), num_envs=0).validate()
    with pytest.raises(ValueError, match="unknown training preset"):
        preset("nope")
    with pytest.raises(ValueError, match="unknown field"):
        TrainConfig.from_dict({**cfg.to_dict(), "bogus": 1})
    # A run stored by the commits that had PR's teacher cache stays readable (the field is gone).
    old = {**cfg.to_dict(), "teacher_cache": True}
    assert TrainConfig.from_dict(old) == TrainConfig.from_dict(cfg.to_dict())


def test_resume_merge_keeps_stored_config() -> None:
    stored = TrainConfig(data=Path("d"), variant="cogr", total_frames=100, lr=1e-4)
    given = TrainConfig(data=Path("d"), variant="baseline", total_frames=500, lr=1.0)
    merged, ignored = merge_for_resume(stored, given, explicit={"variant", "total_frames", "lr"})
    assert merged.variant == "cogr" and merged.lr == 1e-4 and merged.total_frames == 500
    assert merged.resume and sorted(ignored) == ["lr", "variant"]
    merged2, _ = merge_for_resume(stored, given, explicit=set())
    assert merged2.total_frames == 100  # not given on the command line: stored value


def test_rng_capture_restore_roundtrip() -> None:
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    state = capture_rng()
    a = (random.random(), np.random.rand(), torch.rand(1).item())
    random.seed(9)
    np.random.seed(9)
    torch.manual_seed(9)
    restore_rng(state)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == a


def test_checkpoint_atomic_weights_only_and_listing(tmp_path: Path) -> None:
    run = tmp_path / "run"
    model = torch.nn.Linear(3, 2)
    p1 = save_checkpoint(
        checkpoint_path(run, 10),
        {"model": model.state_dict(), "rng": capture_rng(), "counters": {"frames": 10}},
    )
    p2 = save_checkpoint(
        checkpoint_path(run, 200), {"model": model.state_dict(), "counters": {"frames": 200}}
    )
    # a half-written temporary file of a killed writer is never listed
    (p1.parent / ".ckpt_000000000300.pt.abc.tmp").write_bytes(b"garbage")
    assert list_checkpoints(run) == [p1, p2] and latest_checkpoint(run) == p2
    assert checkpoint_frames(p2) == 200
    ck = load_checkpoint(p1)
    assert torch.equal(ck["model"]["weight"], model.weight.detach())
    # pickle of an arbitrary object is refused by weights_only loading, with the file named
    bad = run / "checkpoints" / "ckpt_000000000400.pt"
    torch.save({"format": "cogrnav-ckpt/1", "obj": object()}, bad)
    with pytest.raises(ValueError, match="ckpt_000000000400.pt cannot be read"):
        load_checkpoint(bad)
    torch.save({"format": "other"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="expected 'cogrnav-ckpt/1'"):
        load_checkpoint(tmp_path / "x.pt")
    bad.unlink()
    # a failing write leaves the previous checkpoint intact and no file under the name
    with pytest.raises((pickle.PicklingError, AttributeError, TypeError)):
        save_checkpoint(checkpoint_path(run, 500), {"model": lambda: 0})  # type: ignore[dict-item]
    assert list_checkpoints(run) == [p1, p2]
    # run folder -> selected checkpoint when eval/summary.json names one, else the latest
    assert resolve_checkpoint(run) == p2
    (run / "eval").mkdir()
    (run / "eval" / "summary.json").write_text(
        json.dumps({"best_checkpoint": f"checkpoints/{p1.name}"})
    )
    assert resolve_checkpoint(run) == p1
    assert prune_checkpoints(run, keep=1) == [p1] and list_checkpoints(run) == [p2]
    with pytest.raises(FileNotFoundError, match="no checkpoints"):
        resolve_checkpoint(tmp_path / "x_run" if (tmp_path / "x_run").mkdir() is None else tmp_path)


def test_model_size_overrides_reach_the_model_config() -> None:
    from cogrnav.train.builder import model_config_for
    from cogrnav.train.config import preset

    plain = model_config_for(preset("quick", variant="cogr_tvd"))
    assert (plain.hidden_dim, plain.state_dim, plain.target_embed_dim) == (128, 128, 0)
    assert plain.state_norm and plain.target_detection
    cfg = preset("quick", variant="gal_tvd", hidden_dim=64, target_embed_dim=16)
    m = model_config_for(cfg)
    assert (m.variant, m.hidden_dim, m.state_dim, m.target_embed_dim) == ("gal_tvd", 64, 128, 16)
