"""`cogrnav run --jobs 2` (pipeline.run_parallel): the same runs as one at a time, in parallel
processes (real spawned processes, the real smoke dataset), and a failing job stops the run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from cogrnav.pipeline import RunConfig, TrainJob, run, run_parallel
from cogrnav.train import config as train_config
from cogrnav.train.checkpoint import list_checkpoints, load_checkpoint

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _tiny_quick(monkeypatch: pytest.MonkeyPatch) -> None:
    # The quick preset shrunk to seconds. The parent builds every run's TrainConfig, so the
    # spawned workers (which do not see this monkeypatch) train these settings too.
    tiny = dict(train_config.PRESETS["smoke"], total_frames=64, checkpoint_every=32, log_every=32,
                num_envs=2, eval_max_steps=10)  # fmt: skip
    monkeypatch.setitem(train_config.PRESETS, "quick", tiny)


def _runs(out: Path) -> dict[str, Path]:
    return {str(p.parent.relative_to(out / "runs")): p.parent
            for p in sorted((out / "runs").glob("**/checkpoints"))}  # fmt: skip


def test_jobs_two_trains_the_same_runs_as_one(
    smoke_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _tiny_quick(monkeypatch)

    def go(out: Path, jobs: int) -> None:
        run(RunConfig(out=out, preset="quick", data=smoke_root, variants=["baseline", "pr"],
                      extra_priors=["uniform"], total_frames=64, checkpoint_every=32,
                      eval_episodes=0, device="cpu", jobs=jobs, progress=False))  # fmt: skip

    go(tmp_path / "one", 1)
    go(tmp_path / "two", 2)
    one, two = _runs(tmp_path / "one"), _runs(tmp_path / "two")
    # pr_uniform waited for pr's teacher instead of training a stage 1 of its own
    assert sorted(two) == ["baseline_s0", "pr_s0/stage1", "pr_s0/stage2", "pr_uniform_s0/stage2"]
    assert sorted(one) == sorted(two)
    for name in one:
        a, b = (load_checkpoint(list_checkpoints(r)[-1])["model"] for r in (one[name], two[name]))
        assert a.keys() == b.keys(), name
        for k in a:
            assert torch.equal(a[k], b[k]), (name, k)
        sa, sb = (
            json.loads((r / "eval" / "summary.json").read_text()) for r in (one[name], two[name])
        )
        assert sa["best_checkpoint"] == sb["best_checkpoint"] and sa["test"] == sb["test"], name
    teacher = json.loads((tmp_path / "two/runs/pr_uniform_s0/pr.json").read_text())["teacher"]
    assert teacher == json.loads((tmp_path / "two/runs/pr_s0/pr.json").read_text())["teacher"]
    assert (tmp_path / "two" / "report" / "report.json").is_file()


def test_a_failing_job_stops_the_others_and_raises_its_error(tmp_path: Path) -> None:
    from cogrnav.errors import DataError

    missing = tmp_path / "no_such_dataset"
    jobs = [
        TrainJob(name=f"baseline_s{s}", what="baseline", out=tmp_path,
                 tcfg=train_config.preset("smoke", data=missing, out=tmp_path / f"r{s}",
                                          variant="baseline", seed=s, device="cpu"))
        for s in (0, 1, 2)
    ]  # fmt: skip
    with pytest.raises((DataError, FileNotFoundError, SystemExit)) as e:
        run_parallel(jobs, 2)
    assert str(missing) in str(e.value)


def test_jobs_needs_the_batched_trainer() -> None:
    from cogrnav.errors import UsageError

    with pytest.raises(UsageError, match="--jobs"):
        RunConfig(trainer="a3c", jobs=2).validate()
    with pytest.raises(UsageError, match="--jobs"):
        RunConfig(jobs=0).validate()


def test_the_time_left_spreads_the_remaining_runs_over_the_slots() -> None:
    from cogrnav.pipeline import eta_seconds

    assert eta_seconds([], 5, [10.0], 2) == 0.0  # nothing finished yet: no estimate
    # mean 20 s; 3 runs not started (60 s) and two running that need 15 and 10 more, 2 slots
    assert eta_seconds([10.0, 30.0], 3, [5.0, 10.0], 2) == pytest.approx(42.5)
    # a running run longer than the mean still needs 0, not a negative time
    assert eta_seconds([20.0], 0, [50.0], 2) == 0.0
    # the last run alone: the spread would halve it, but one run cannot use two slots
    assert eta_seconds([20.0], 0, [5.0], 2) == pytest.approx(15.0)
    assert eta_seconds([20.0], 4, [], 1) == pytest.approx(80.0)
