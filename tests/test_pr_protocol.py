"""Issue 11 item 4, the protocol defaults: PR's budget is a total divided between its two stages,
``paper`` picks the teacher by test SR (the others by val / last) and the tables say so, and the
training cap is per scene family (30 for AI2-Thor rooms, longer for RoboThor-like apartments)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from tests.test_train_helpers import make_data, small

from cogrnav.errors import UsageError
from cogrnav.train.aids import aids_footnote
from cogrnav.train.config import TRAIN_MAX_STEPS, TrainConfig, preset
from cogrnav.train.launch import pr_stage_configs, split_budget, train, train_pr


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    torch.set_num_threads(1)
    return make_data(tmp_path_factory.mktemp("prproto"))


def test_split_budget() -> None:
    assert split_budget(6_000_000, 0.5) == (3_000_000, 3_000_000)
    assert split_budget(100, 0.25) == (25, 75)
    assert split_budget(7, 0.3) == (2, 5)
    assert split_budget(10, 0.01) == (1, 9) and split_budget(10, 0.99) == (9, 1)  # both train
    assert split_budget(None, 0.5) == (None, None)


def test_paper_preset_pr_within_a_total_of_6m_episodes() -> None:
    cfg = preset("paper", data=Path("d"), out=Path("runs/pr"))
    assert cfg.total_episodes == 6_000_000 and cfg.pr_stage1_fraction == 0.5
    s1, s2 = pr_stage_configs(cfg)
    assert s1.total_episodes == s2.total_episodes == 3_000_000
    assert s1.total_episodes + s2.total_episodes == cfg.total_episodes  # a total, not per stage
    assert s1.variant == "gal_tvd" and s1.teacher is None and s1.out == Path("runs/pr/stage1")
    assert s2.variant == "cogr_tvd" and s2.out == Path("runs/pr/stage2")
    s1, s2 = pr_stage_configs(preset("paper", data=Path("d"), pr_stage1_fraction=0.25))
    assert (s1.total_episodes, s2.total_episodes) == (1_500_000, 4_500_000)


def test_teacher_selection_defaults() -> None:
    assert preset("paper").teacher_select == "test"  # §IV-A: the highest test SR
    assert preset("quick").teacher_select == "val"
    assert TrainConfig().teacher_select == "val"
    assert preset("smoke").teacher_select == "last"
    foot = aids_footnote([{"teacher_select": "test"}])
    assert "PR teacher: best test SR (as the paper)" in foot
    assert "PR teacher: best val SR" in aids_footnote([{"teacher_select": "val"}])
    # a run without a teacher leaves the teacher out of its footnote (no empty "; ;" part)
    none = aids_footnote([{"teacher_select": None, "lr": 0.001}])
    assert "PR teacher" not in none and "; ;" not in none and "lr 0.001" in none


def test_pr_stage1_fraction_flag_and_range() -> None:
    from cogrnav.train.cli import check_mode_flags, parse

    assert parse(["--data", "d", "--pr-stage1-fraction", "0.25"]).pr_stage1_fraction == 0.25
    with pytest.raises(UsageError, match="only applies to `cogrnav train pr`"):
        check_mode_flags(False, {"pr_stage1_fraction"})
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(UsageError, match="pr_stage1_fraction"):
            TrainConfig(data=Path("d"), pr_stage1_fraction=bad).validate()


def test_training_cap_per_family() -> None:
    from cogrnav.train.envs import env_config

    assert TRAIN_MAX_STEPS["ithor"] == 30  # the lineage's
    assert TRAIN_MAX_STEPS["robothor"] > TRAIN_MAX_STEPS["ithor"]
    cfg = TrainConfig()
    assert cfg.max_episode_steps is None
    assert cfg.resolved_for("ithor").max_episode_steps == 30
    assert cfg.resolved_for("robothor").max_episode_steps == TRAIN_MAX_STEPS["robothor"]
    assert env_config(cfg, "robothor").max_steps == TRAIN_MAX_STEPS["robothor"]
    assert env_config(cfg).max_steps == 30
    mine = TrainConfig(max_episode_steps=45)
    assert mine.resolved_for("robothor").max_episode_steps == 45  # an explicit cap wins
    assert env_config(mine, "robothor").max_steps == 45


def test_train_stores_the_resolved_cap(data: tuple[Path, Path], tmp_path: Path) -> None:
    root, _ = data
    cfg = small(root, tmp_path / "r", variant="baseline", total_frames=32)
    assert cfg.max_episode_steps is None
    train(cfg, echo=False)
    stored = json.loads((tmp_path / "r" / "config.json").read_text())
    assert stored["max_episode_steps"] == 30  # the tiny dataset is AI2-Thor-like


def test_train_pr_divides_the_budget(data: tuple[Path, Path], tmp_path: Path) -> None:
    root, prior = data
    out = tmp_path / "pr"
    cfg = small(root, out, variant="cogr_tvd", prior=prior, total_frames=128,
                checkpoint_every=32, pr_stage1_fraction=0.25)  # fmt: skip
    res = train_pr(cfg, echo=False)
    s1 = json.loads((out / "stage1" / "config.json").read_text())
    s2 = json.loads((out / "stage2" / "config.json").read_text())
    assert (s1["total_frames"], s2["total_frames"]) == (32, 96)
    assert res["stage1"]["frames"] >= 32 and res["stage2"]["frames"] >= 96
    assert res["stage1"]["frames"] < 96  # stage 1 stopped at its share, not the whole budget
    budget = json.loads((out / "pr.json").read_text())["budget"]
    assert budget["stage1_fraction"] == 0.25 and budget["total_frames"] == 128
    assert budget["stage1"]["total_frames"] == 32 and budget["stage2"]["total_frames"] == 96
