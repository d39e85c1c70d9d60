"""Training schedules (linear lr, imitation decay) and sampled decoding at evaluation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from tests.test_train_helpers import make_data, small

from cogrnav.errors import UsageError
from cogrnav.train import losses as losses_mod
from cogrnav.train.checkpoint import list_checkpoints, load_checkpoint
from cogrnav.train.launch import train


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    torch.set_num_threads(1)
    return make_data(tmp_path_factory.mktemp("sched"))


def test_linear_lr_anneals_to_zero_and_resumes_exactly(
    data: tuple[Path, Path], tmp_path: Path
) -> None:
    root, _ = data
    out = tmp_path / "run"
    train(small(root, out, variant="gal_tvd", lr=1e-3, lr_schedule="linear"), echo=False)
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    # One update per log row (32 frames each of 96): lr * (1 - frames_before / 96).
    np.testing.assert_allclose([r["lr"] for r in rows], [1e-3, 1e-3 * 2 / 3, 1e-3 / 3], rtol=1e-6)
    ck = load_checkpoint(list_checkpoints(out)[-1])
    assert ck["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-3 / 3)
    # Resumed from the 64-frame checkpoint (the final one removed): the same final weights.
    part = tmp_path / "part"
    shutil.copytree(out, part)
    list_checkpoints(part)[-1].unlink()
    kw: dict[str, Any] = dict(variant="gal_tvd", lr=1e-3, lr_schedule="linear")
    train(small(root, part, resume=True, **kw), echo=False)
    a = load_checkpoint(list_checkpoints(out)[-1])["model"]
    b = load_checkpoint(list_checkpoints(part)[-1])["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # A constant schedule keeps the preset's lr (and logs none).
    const = tmp_path / "const"
    train(small(root, const, variant="gal_tvd", lr=1e-3), echo=False)
    assert "lr" not in json.loads((const / "metrics.jsonl").read_text().splitlines()[-1])


def test_linear_lr_is_refused_by_a3c(data: tuple[Path, Path], tmp_path: Path) -> None:
    root, _ = data
    cfg = small(root, tmp_path / "a3c", trainer="a3c", lr_schedule="linear")
    with pytest.raises(UsageError, match="lr_schedule.*batched trainer only"):
        cfg.validate()


def test_imitation_decay_lowers_the_weight_linearly(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root, _ = data
    seen: list[tuple[float, bool]] = []
    real = losses_mod.total_loss

    def spy(*a: Any, **kw: Any) -> Any:
        seen.append((a[6].imitation, kw.get("expert_actions") is not None))
        return real(*a, **kw)

    monkeypatch.setattr(losses_mod, "total_loss", spy)
    kw: dict[str, Any] = dict(variant="gal_tvd", imitation_coef=1.0, imitation_frames=64)
    train(small(root, tmp_path / "decay", imitation_decay=True, **kw), echo=False)
    # Updates start at 0, 32, 64 frames: weight 1, 1/2, then no imitation term at all.
    assert seen[0] == (1.0, True) and seen[1] == (0.5, True) and seen[2][1] is False
    seen.clear()
    train(small(root, tmp_path / "step", **kw), echo=False)
    assert seen[0] == (1.0, True) and seen[1] == (1.0, True) and seen[2][1] is False


def test_sampled_decoding_is_seeded_and_differs_from_greedy(
    data: tuple[Path, Path], tmp_path: Path
) -> None:
    from cogrnav.envs.episodes import load_episode_list
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.train.policy import load_policy

    root, _ = data
    out = tmp_path / "run"
    train(small(root, out, variant="gal_tvd", total_frames=32), echo=False)
    eps = load_episode_list(root, "val")

    def run(decode: str, seed: int = 0) -> list[list[int]]:
        pol = load_policy(out)
        pol.set_decode(decode, seed)
        recs = evaluate(root, "val", pol, episodes=eps, max_steps=10, progress=False)
        return [list(r["actions"]) for r in recs]

    greedy, s0, s0b, s1 = run("greedy"), run("sample", 0), run("sample", 0), run("sample", 1)
    assert s0 == s0b  # reproducible from the seed
    assert s0 != s1 and s0 != greedy
    # An untrained policy's argmax is nearly constant; sampling visits every action.
    assert len({a for ep in s0 for a in ep}) >= 4
    with pytest.raises(ValueError, match="greedy.*sample"):
        load_policy(out).set_decode("beam")


def test_eval_cli_decode_flag(data: tuple[Path, Path], tmp_path: Path) -> None:
    from cogrnav.evaluate.cli import main

    root, _ = data
    out = tmp_path / "run"
    train(small(root, out, variant="gal_tvd", total_frames=32), echo=False)
    rec = tmp_path / "s.jsonl"
    args = ["--data", str(root), "--split", "val", "--max-steps", "10", "--no-progress"]
    ck = ["--checkpoint", str(out)]
    assert main([*args, *ck, "--decode", "sample", "--episodes-out", str(rec)]) == 0
    assert len(rec.read_text().splitlines()) == len(load_lines(root))
    assert main([*args, "--agent", "random", "--decode", "sample"]) == 2  # usage error


def load_lines(root: Path) -> list[str]:
    return (root / "episodes" / "val.jsonl").read_text().splitlines()


def test_select_and_report_with_sampled_decoding(data: tuple[Path, Path], tmp_path: Path) -> None:
    from cogrnav.evaluate.report import ReportConfig, write_report
    from cogrnav.evaluate.select import SelectConfig, select
    from cogrnav.train.checkpoint import resolve_checkpoint

    root, _ = data
    run = tmp_path / "runs" / "gal"
    train(small(root, run, variant="gal_tvd", total_frames=64, eval_also_decode="sample"),
          echo=False)  # fmt: skip
    ev = run / "eval"
    sel = dict(run=run, episodes=4, max_steps=10, progress=False, threads=1)
    greedy = select(SelectConfig(**sel))  # type: ignore[arg-type]
    assert greedy["decode"] == "greedy" and "test_also" not in greedy
    sampled = select(SelectConfig(**sel, decode="sample", also_decode="greedy"))  # type: ignore[arg-type]
    assert sampled["decode"] == "sample" and sampled["inputs"]["decode"] == "sample"
    assert (ev / "summary.json").is_file() and (ev / "summary.sample.json").is_file()
    assert json.loads((ev / "summary.json").read_text())["decode"] == "greedy"  # kept apart
    names = {p.name for p in ev.glob("val_*.jsonl")}
    assert {"val_ckpt_000000000032.jsonl", "val_ckpt_000000000032.sample.jsonl"} <= names
    # The "also" scoring of the sampled selection is the greedy one of the same checkpoint.
    if sampled["best_checkpoint"] == greedy["best_checkpoint"]:
        assert sampled["test_also"]["summary"] == greedy["test"]
    # A second call reuses every sampled record (same fingerprint): nothing is re-written.
    stamp = {p: p.stat().st_mtime_ns for p in ev.glob("*.sample.jsonl")}
    select(SelectConfig(**sel, decode="sample"))  # type: ignore[arg-type]
    assert stamp == {p: p.stat().st_mtime_ns for p in ev.glob("*.sample.jsonl")}
    # The run's own decoding (greedy here) picks the summary a run folder resolves to.
    assert resolve_checkpoint(run).name == Path(greedy["best_checkpoint"]).name
    # The report: --decode sample re-reads the sampled selection and says so in every footnote;
    # the run's eval_also_decode adds the other-decoding section.
    rep = write_report(
        ReportConfig(runs=[tmp_path / "runs"], out=tmp_path / "rep", decode="sample",
                     random=False, oracle=False, trajectories=0, curves=False, threads=1)
    )  # fmt: skip
    assert rep["runs"][0]["aids"]["eval_decode"] == "sample"
    t2 = (tmp_path / "rep" / "table2.md").read_text()
    assert "evaluation: SAMPLED actions" in t2
    rep = write_report(
        ReportConfig(runs=[tmp_path / "runs"], out=tmp_path / "rep2", random=False,
                     oracle=False, trajectories=0, curves=False, threads=1)
    )  # fmt: skip
    assert "evaluation: greedy (argmax) actions" in (tmp_path / "rep2" / "table2.md").read_text()
    dec = (tmp_path / "rep2" / "decoding.md").read_text()
    assert "greedy in the tables, sample here" in dec and "GAL+TVD" in dec


def test_policy_prior_swap_changes_a_cogr_policy_only(
    data: tuple[Path, Path], tmp_path: Path
) -> None:
    """Policy.set_prior (the shift test's "matched prior"): a COGR policy reads the new M, the
    checkpoint file is untouched, a commonsense-free one and a wrong shape are refused."""
    from cogrnav.envs.episodes import load_episode_list
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.train.policy import load_policy

    root, prior = data
    cogr, gal = tmp_path / "cogr", tmp_path / "gal"
    train(small(root, cogr, variant="cogr_tvd", prior=prior, total_frames=32), echo=False)
    train(small(root, gal, variant="gal_tvd", total_frames=32), echo=False)
    eps = load_episode_list(root, "val")

    def actions(pol: Any) -> list[list[int]]:
        recs = evaluate(root, "val", pol, episodes=eps, max_steps=10, progress=False)
        return [list(r["actions"]) for r in recs]

    pol = load_policy(cogr)
    before_m = pol.agent.prior.clone()
    before = actions(pol)
    flipped = -before_m.numpy() * 5.0
    pol.set_prior(flipped, "flipped")
    assert torch.equal(pol.agent.prior, torch.from_numpy(flipped))
    assert pol.info["prior_override"] == "flipped"
    logits = []
    for p in (load_policy(cogr), pol):
        p.reset(1)
        obs = {k: np.asarray(v)[None] for k, v in _one_obs(root).items()}
        logits.append(p.logits(obs))
    assert not torch.allclose(logits[0], logits[1])  # the swap reaches the forward pass
    assert actions(load_policy(cogr)) == before  # the checkpoint itself keeps its prior
    with pytest.raises(ValueError, match="shape"):
        pol.set_prior(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="reads no prior"):
        load_policy(gal).set_prior(flipped)


def _one_obs(root: Path) -> dict[str, Any]:
    from cogrnav.envs.core import EnvConfig
    from cogrnav.envs.objectnav import ObjectNavEnv

    env = ObjectNavEnv(root, EnvConfig(split="val"))
    obs, _ = env.reset(seed=0)
    return obs
