"""Training end to end on the tiny dataset: batched + A3C trainers, resume, NaN stop, PR, policy."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from tests.test_train_helpers import make_data, small

from cogrnav.train import losses as losses_mod
from cogrnav.train.checkpoint import list_checkpoints, load_checkpoint
from cogrnav.train.common import TrainingDiverged
from cogrnav.train.launch import train, train_pr


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    torch.set_num_threads(1)
    return make_data(tmp_path_factory.mktemp("train"))


def _params(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in sd.items()}


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _metric_rows(run: Path) -> list[dict[str, Any]]:
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x.strip()]
    # Wall-clock columns (fps, time, the per-phase time/* seconds) differ between any two runs.
    return [
        {k: v for k, v in r.items() if k not in ("fps", "time") and not k.startswith("time/")}
        for r in rows
    ]


def test_tiny_batched_run_end_to_end(data: tuple[Path, Path], tmp_path: Path) -> None:
    root, prior = data
    out = tmp_path / "run"
    t0 = time.perf_counter()
    res = train(small(root, out, variant="cogr_tvd", prior=prior), echo=False)
    assert time.perf_counter() - t0 < 60
    assert res["frames"] == 96 and res["updates"] == 3 and res["episodes"] > 0
    # run folder contents
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["variant"] == "cogr_tvd" and cfg["prior"] == str(prior)
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "done" and info["variant"] == "cogr_tvd" and info["pr"] is False
    assert info["prior"]["label"] == "test-prior" and info["family"] == "ithor"
    assert "git" in info and info["system"]["torch"] == torch.__version__
    assert "done: 96 frames" in (out / "console.log").read_text()
    rows = _metric_rows(out)
    assert [r["frames"] for r in rows] == [32, 64, 96]
    assert {"sr", "spl", "episodes", "loss/actor", "loss/critic", "loss/entropy"} <= rows[0].keys()
    assert list((out / "tb").glob("events.out.tfevents.*"))
    ckpts = list_checkpoints(out)
    assert [p.name for p in ckpts] == [f"ckpt_{f:012d}.pt" for f in (32, 64, 96)]
    ck = load_checkpoint(ckpts[-1])  # weights_only=True inside
    assert ck["counters"]["frames"] == 96 and ck["config"]["variant"] == "cogr_tvd"
    assert {"python", "numpy", "torch"} <= ck["rng"].keys()
    # the model's prior buffer is the aligned prior file
    from cogrnav.categories import ITHOR
    from cogrnav.commonsense.prior import load_prior

    np.testing.assert_allclose(
        ck["model"]["prior"].numpy(), load_prior(prior).aligned(ITHOR), atol=1e-6
    )


def test_policy_is_greedy_and_resets_state(data: tuple[Path, Path], tmp_path: Path) -> None:
    from cogrnav.envs.core import EnvConfig
    from cogrnav.envs.vector import BatchedObjectNav
    from cogrnav.train.policy import load_policy

    root, _ = data
    out = tmp_path / "run"
    train(small(root, out, variant="gal_tvd", total_frames=32), echo=False)
    pol = load_policy(out)  # a run folder -> its latest checkpoint
    assert pol.variant == "gal_tvd"
    env = BatchedObjectNav(root, 3, EnvConfig(split="val"))
    obs, info = env.reset(seed=1)
    a1 = pol.act(obs, info["first"])
    assert a1.shape == (3,) and a1.dtype == np.int64 and ((a1 >= 0) & (a1 <= 5)).all()
    logits = pol.logits(obs, np.ones(3, bool))  # reset state: same as the first step
    pol.reset()
    np.testing.assert_allclose(
        pol.logits(obs, np.zeros(3, bool)).numpy(), logits.numpy(), atol=1e-6
    )
    assert (logits.argmax(-1).numpy() == a1).all()
    obs2, *_ = env.step(np.ones(3, np.int64))  # RotateLeft: no episode ends
    # Without a reset the LSTM state carries over: the same observation gives other logits;
    # with done_mask set, the state is zeroed first, as for a fresh policy.
    assert pol.hidden is not None and float(pol.hidden[0].abs().sum()) > 0
    saved = (pol.hidden[0].clone(), pol.hidden[1].clone())
    carried = pol.logits(obs2, np.zeros(3, bool))
    fresh = load_policy(out).logits(obs2, np.ones(3, bool))
    pol.hidden = saved
    reset = pol.logits(obs2, np.ones(3, bool))
    assert not torch.equal(carried, fresh)
    torch.testing.assert_close(reset, fresh)


def test_resume_after_kill_equals_uninterrupted(data: tuple[Path, Path], tmp_path: Path) -> None:
    root, prior = data
    killed = tmp_path / "killed"
    args = [
        sys.executable, "-m", "cogrnav.cli", "train", "--preset", "smoke", "--data", str(root),
        "--out", str(killed), "--variant", "cogr_tvd", "--prior", str(prior), "--total-frames", "100000",
        "--num-envs", "4", "--rollout", "8", "--checkpoint-every", "32", "--log-every", "32",
        "--hidden-dim", "16", "--state-dim", "16", "--threads", "1", "--no-progress",
    ]  # fmt: skip
    proc = subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=Path(__file__).parents[1]
    )
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not any(checkpoint_at_least(killed, 64)):
            if proc.poll() is not None:
                raise AssertionError(
                    proc.stderr.read().decode() if proc.stderr else "trainer exited"
                )
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # a real kill: no cleanup, no final checkpoint
        proc.wait()
    last = list_checkpoints(killed)[-1]
    frames_at_kill = load_checkpoint(last)["counters"]["frames"]
    total = frames_at_kill + 64
    straight = tmp_path / "straight"
    kw: dict[str, Any] = dict(variant="cogr_tvd", prior=prior, total_frames=total)
    train(small(root, straight, **kw), echo=False)
    train(small(root, killed, resume=True, **kw), echo=False)
    a = load_checkpoint(list_checkpoints(straight)[-1])
    b = load_checkpoint(list_checkpoints(killed)[-1])
    assert a["counters"] == b["counters"] and a["counters"]["frames"] == total
    assert _same(a["model"], b["model"])
    assert _same(a["optimizer"]["state"][0], b["optimizer"]["state"][0])
    assert _metric_rows(straight) == _metric_rows(killed)
    assert "resumed from" in (killed / "console.log").read_text()
    assert not list((killed / "checkpoints").glob(".ckpt_*.tmp"))  # killed writer's leftovers


def checkpoint_at_least(run: Path, frames: int) -> list[Path]:
    from cogrnav.train.checkpoint import checkpoint_frames

    return [p for p in list_checkpoints(run) if checkpoint_frames(p) >= frames]


def test_nan_loss_stops_with_message_and_keeps_last_checkpoint(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cogrnav.train.batched as batched

    calls = {"n": 0}
    real = losses_mod.total_loss

    def poisoned(*a: Any, **k: Any) -> losses_mod.LossTerms:
        calls["n"] += 1
        terms = real(*a, **k)
        if calls["n"] == 3:  # third update: after the 32- and 64-frame checkpoints
            terms.total = terms.total * float("nan")
            terms.critic = terms.critic * float("nan")
        return terms

    monkeypatch.setattr(batched.losses, "total_loss", poisoned)
    out = tmp_path / "nan"
    with pytest.raises(TrainingDiverged) as e:
        train(small(root := data[0], out, variant="gal_tvd", total_frames=200), echo=False)
    msg = str(e.value)
    assert "non-finite" in msg and "update 2" in msg and "loss/critic=nan" in msg
    assert "ckpt_000000000064.pt" in msg and "--lr" in msg
    assert [p.name for p in list_checkpoints(out)] == [
        "ckpt_000000000032.pt",
        "ckpt_000000000064.pt",
    ]
    assert load_checkpoint(list_checkpoints(out)[-1])["counters"]["frames"] == 64
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "diverged" and "non-finite" in info["error"]
    assert root.is_dir()


def test_a3c_workers_update_shared_model_and_stop(data: tuple[Path, Path], tmp_path: Path) -> None:
    from cogrnav.train.a3c import A3CTrainer
    from cogrnav.train.run import RunDir

    root, _ = data
    cfg = small(
        root, tmp_path / "a3c", variant="gal_tvd", trainer="a3c", workers=2, total_frames=20
    )
    run = RunDir(cfg.out, echo=False)
    trainer = A3CTrainer(cfg, run)
    before = _params(trainer.agent.state_dict())
    step_before = float(next(iter(trainer.optimizer.state.values()))["step"])
    res = trainer.train()
    run.close()
    assert res["worker_exit_codes"] == {"a3c-worker-0": 0, "a3c-worker-1": 0}
    assert res["frames"] >= 20 and res["episodes"] >= 2
    after = trainer.agent.state_dict()  # the shared tensors, written by the workers
    changed = [k for k in before if not torch.equal(before[k], after[k])]
    assert changed and "prior" not in changed  # weights moved, buffers did not
    # the shared Adam's state lives in shared memory: the workers' steps show up here (Hogwild
    # increments may race, so at most one per update)
    steps = float(next(iter(trainer.optimizer.state.values()))["step"]) - step_before
    assert 0 < steps <= res["updates"]
    ck = load_checkpoint(list_checkpoints(cfg.out)[-1])
    assert _same(ck["model"], {k: v for k, v in after.items()})


def test_pr_two_stages_and_report(data: tuple[Path, Path], tmp_path: Path) -> None:
    from cogrnav.evaluate.report import ReportConfig, write_report
    from cogrnav.evaluate.select import SelectConfig, select

    root, prior = data
    out = tmp_path / "pr"
    res = train_pr(
        small(root, out, variant="cogr_tvd", prior=prior, teacher_select="last", total_frames=64),
        echo=False,
    )
    s1, s2 = out / "stage1", out / "stage2"
    assert Path(res["teacher"]) == list_checkpoints(s1)[-1]
    i1, i2 = json.loads((s1 / "run.json").read_text()), json.loads((s2 / "run.json").read_text())
    assert i1["variant"] == "gal_tvd" and not i1["pr"]
    assert i2["variant"] == "cogr_tvd" and i2["pr"] and i2["teacher"] == res["teacher"]
    assert all(r["loss/distill"] == 0 for r in _metric_rows(s1))
    assert all(r["loss/distill"] > 0 for r in _metric_rows(s2))  # KL(P||Q) against the teacher
    assert json.loads((out / "pr.json").read_text())["teacher_select"] == "last"

    summ = select(SelectConfig(run=s2, episodes=4, max_steps=10, progress=False, threads=1))
    assert summ["best_checkpoint"] in {c["checkpoint"] for c in summ["checkpoints"]}
    assert len(summ["checkpoints"]) == len(list_checkpoints(s2))
    for c in list_checkpoints(s2):
        assert len((s2 / "eval" / f"val_{c.stem}.jsonl").read_text().splitlines()) == 4
    test_recs = (s2 / summ["test_file"]).read_text().splitlines()
    assert (
        len(test_recs) == 4
        and {"success", "spl", "optimal_length"} <= json.loads(test_recs[0]).keys()
    )

    rep = tmp_path / "report"
    report = write_report(ReportConfig(runs=[out], out=rep, trajectories=2, threads=1))
    models = sorted(r["model"] for r in report["runs"])
    assert models == ["COGR+TVD+PR", "GAL+TVD"]
    t1 = (rep / "table1.md").read_text()
    row4 = next(ln for ln in t1.splitlines() if ln.startswith("| 4 |"))
    sr = 100 * summ["test_headline"]["sr"]
    assert f"| {sr:.2f} [" in row4 and row4.endswith("| 1 |")  # mean [bootstrap interval]
    assert "Random" in (rep / "table4.md").read_text()
    assert "test-prior" in (rep / "table3.md").read_text()
    csv_rows = (rep / "table2.csv").read_text().splitlines()
    assert csv_rows[0].startswith("table,id,model,family,seeds,sr_all,sr_all_ci95")
    assert len(csv_rows) == 3  # header + GAL+TVD + COGR+TVD+PR (no plain COGR+TVD run)
    for png in ("curves_ithor.png", "trajectories_ithor.png", "val_curves_ithor.png",
                "per_room_ithor.png"):  # fmt: skip
        assert (rep / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"val_curves_ithor", "per_room_ithor"} <= set(report["figures"])


def test_cli_train_and_errors(
    data: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cogrnav.cli import main

    root, _ = data
    out = tmp_path / "cli"
    common = ["--preset", "smoke", "--data", str(root), "--num-envs", "2", "--rollout", "4",
              "--hidden-dim", "16", "--state-dim", "16", "--no-progress", "--threads", "1"]  # fmt: skip
    assert (
        main(["train", *common, "--out", str(out), "--variant", "baseline", "--total-frames", "8"])
        == 0
    )
    assert json.loads((out / "run.json").read_text())["result"]["frames"] == 8
    # a COGR variant without a prior names the flag and the fix
    assert main(["train", *common, "--out", str(tmp_path / "x"), "--variant", "cogr"]) == 2
    assert "--prior FILE" in capsys.readouterr().err
    # an existing run without --resume is refused
    assert main(["train", *common, "--out", str(out), "--variant", "baseline"]) == 2
    assert "--resume" in capsys.readouterr().err
    # --resume extends the budget from the command line and keeps the stored config
    assert (
        main(
            [
                "train",
                *common,
                "--out",
                str(out),
                "--variant",
                "cogr",
                "--resume",
                "--total-frames",
                "16",
            ]
        )
        == 0
    )
    info = json.loads((out / "run.json").read_text())
    assert info["result"]["frames"] == 16 and info["variant"] == "baseline"


@pytest.mark.slow
def test_distributed_two_ranks_gloo(data: tuple[Path, Path], tmp_path: Path) -> None:
    """Two processes as torchrun would start them: gloo, DDP, rank-0 checkpoints, synced weights."""
    import torch.multiprocessing as mp
    from tests.test_train_helpers import ddp_rank, free_port

    root, prior = data
    cfg = small(
        root, tmp_path / "ddp", variant="cogr_tvd", prior=prior, num_envs=2, total_frames=64
    )
    mp.start_processes(
        ddp_rank, args=(2, free_port(), cfg, str(tmp_path)), nprocs=2, start_method="spawn"
    )
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert _same(r0["model"], r1["model"])  # DDP averaged the gradients of both ranks
    assert r0["result"]["frames"] == 64  # 2 ranks x 2 envs x 8 steps x 2 updates
    ck = load_checkpoint(list_checkpoints(cfg.out)[-1])
    assert _same(ck["model"], r0["model"])
    assert (cfg.out / "checkpoints" / "rank1").is_dir()
