"""PR's teacher selection (``TrainConfig.teacher_select``): by val SR (our default) and by test
SR (§IV-A's rule). Scoring is replaced by fixed records so that the val-best and the test-best
stage-1 checkpoints differ: each rule must pick its own."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch
from tests.test_train_helpers import make_data, small

from cogrnav.envs.episodes import Episode
from cogrnav.evaluate import select as select_mod
from cogrnav.train.checkpoint import list_checkpoints
from cogrnav.train.launch import choose_teacher, train, train_pr


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    torch.set_num_threads(1)
    return make_data(tmp_path_factory.mktemp("teacher"))


def _fake_scores(monkeypatch: pytest.MonkeyPatch, best: dict[str, int]) -> list[tuple[str, str]]:
    """Replace checkpoint scoring: the ``best[split]``-th checkpoint (by frames) succeeds on
    every episode of that split, the others on none. Returns the (checkpoint, split) calls."""
    calls: list[tuple[str, str]] = []

    def fake(ckpt: Path, data: Path, split: str, eps: list[Episode], *a: Any, **k: Any) -> Any:
        calls.append((ckpt.name, split))
        winner = list_checkpoints(ckpt.parent.parent)[best[split]].name
        return [
            {"id": e.id, "scene": e.scene, "room_type": e.room_type, "target": e.target,
             "optimal_length": e.optimal_length, "length": e.optimal_length,
             "success": ckpt.name == winner, "spl": float(ckpt.name == winner)}
            for e in eps
        ]  # fmt: skip

    monkeypatch.setattr(select_mod, "_score", fake)
    return calls


def test_choose_teacher_by_val_and_by_test(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root, _ = data
    cfg = small(root, tmp_path / "stage1", variant="gal_tvd", total_frames=96, checkpoint_every=32)
    train(cfg, echo=False)
    ckpts = list_checkpoints(cfg.out)
    assert len(ckpts) == 3
    calls = _fake_scores(monkeypatch, {"val": 0, "test": 1})
    by_val = choose_teacher(cfg.out, "val", cfg)
    assert by_val.resolve() == ckpts[0].resolve()
    assert {s for _, s in calls} == {"val", "test"}  # selected on val, the choice scored on test
    summary = json.loads((cfg.out / "eval" / "summary.json").read_text())
    assert summary["select_split"] == "val"
    calls.clear()
    by_test = choose_teacher(cfg.out, "test", cfg)
    assert by_test.resolve() == ckpts[1].resolve()
    assert {s for _, s in calls} == {"test"}  # the paper's rule never looks at val
    assert choose_teacher(cfg.out, "last", cfg).resolve() == ckpts[-1].resolve()


def test_train_pr_uses_the_test_selected_teacher(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root, _ = data
    _fake_scores(monkeypatch, {"val": 0, "test": 1})
    out = tmp_path / "pr"
    # Stage 1 gets at least 2 checkpoints whatever share of the budget PR gives it.
    cfg = small(root, out, variant="cogr_tvd", prior=data[1], teacher_select="test",
                total_frames=192, checkpoint_every=32)  # fmt: skip
    res = train_pr(cfg, echo=False)
    s1 = list_checkpoints(out / "stage1")
    assert len(s1) >= 2
    assert Path(res["teacher"]).resolve() == s1[1].resolve()
    assert json.loads((out / "pr.json").read_text())["teacher_select"] == "test"
    info = json.loads((out / "stage2" / "run.json").read_text())
    assert info["pr"] and Path(info["teacher"]).resolve() == s1[1].resolve()
