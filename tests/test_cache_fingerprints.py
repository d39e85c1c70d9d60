"""Issue 11, "Integrity of the reports": cached results (select scores, pipeline priors and
finished runs, bake stages) are reused only when what produced them is unchanged; otherwise
they are recomputed or refused with a message (``cogrnav.fingerprint``)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from tests.test_train_helpers import make_data, small

from cogrnav.evaluate.select import SelectConfig, inputs_path, select, stale_summary
from cogrnav.train.checkpoint import list_checkpoints
from cogrnav.train.launch import train


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    torch.set_num_threads(1)
    return make_data(tmp_path_factory.mktemp("fingerprints"))


def _count_evals(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, Any]]:
    import cogrnav.evaluate.runner as runner

    calls: list[tuple[str, Any]] = []
    orig = runner.evaluate

    def counted(dataset: Any, split: str, agent: Any, **kw: Any) -> Any:
        calls.append((split, kw.get("max_steps")))
        return orig(dataset, split, agent, **kw)

    monkeypatch.setattr(runner, "evaluate", counted)
    return calls


# -- cogrnav select -----------------------------------------------------------------------------


def test_select_rescores_when_the_cap_or_the_checkpoint_changes(
    data: tuple[Path, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from cogrnav.cli import setup_logging
    from cogrnav.evaluate.report import ReportConfig, load_run

    setup_logging()  # warnings on stderr, as under the CLI

    root, _ = data
    run = tmp_path / "run"
    train(small(root, run, variant="baseline", total_frames=64), echo=False)
    ckpts = list_checkpoints(run)
    assert len(ckpts) == 2
    calls = _count_evals(monkeypatch)
    sel = SelectConfig(run=run, episodes=4, max_steps=10, progress=False, threads=1)
    first = select(sel)
    assert len(calls) == 3  # two checkpoints on val, the best on test
    rec = json.loads(inputs_path(run / "eval" / f"val_{ckpts[0].stem}.jsonl").read_text())
    assert rec["max_steps"] == 10 and rec["episodes"] == 4 and len(rec["checkpoint_sha256"]) == 64
    assert first["inputs"]["max_steps"] == 10
    assert stale_summary(run, 4, 10) == []

    select(sel)  # nothing changed: every score is reused
    assert len(calls) == 3

    # Another episode cap: the cached scores are not reused.
    assert any("max_steps" in d for d in stale_summary(run, 4, 12))
    capsys.readouterr()
    select(dataclasses.replace(sel, max_steps=12))
    assert calls[3:] == [("val", 12), ("val", 12), ("test", 12)]
    err = capsys.readouterr().err
    assert "re-scoring" in err and "max_steps: 10 -> 12" in err

    # The same checkpoint name with other weights (e.g. a run trained again): re-scored.
    n = len(calls)
    shutil.copyfile(ckpts[0], ckpts[1])
    assert any(d.startswith("checkpoints:") for d in stale_summary(run, 4, 12))
    select(dataclasses.replace(sel, max_steps=12))
    assert calls[n:].count(("val", 12)) == 1  # only ckpts[1]
    assert "checkpoint_sha256" in capsys.readouterr().err

    # A score without its record (written before fingerprints) is not trusted.
    n = len(calls)
    inputs_path(run / "eval" / f"val_{ckpts[0].stem}.jsonl").unlink()
    select(dataclasses.replace(sel, max_steps=12))
    assert calls[n:].count(("val", 12)) == 1
    assert "no record of what produced it" in capsys.readouterr().err

    # `cogrnav report` re-selects a run whose summary no longer matches its config's cap (10).
    res = load_run(run, ReportConfig(runs=[run], out=tmp_path / "rep", threads=1))
    assert res is not None and "re-selecting" in capsys.readouterr().err
    summary = json.loads((run / "eval" / "summary.json").read_text())
    assert summary["inputs"]["max_steps"] == 10 and stale_summary(run, 4, 10) == []


# -- cogrnav run: priors and finished runs --------------------------------------------------------


def test_pipeline_prior_rebuilt_when_its_dataset_changes(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    import cogrnav.commonsense.cli as ccli
    from cogrnav.cli import setup_logging
    from cogrnav.pipeline import build_prior, prior_inputs_path

    root, prior = data
    built: list[list[str]] = []

    def fake(args: list[str]) -> int:
        built.append(args)
        out = Path(args[args.index("--out") + 1])
        out.write_text(prior.read_text())
        return 0

    monkeypatch.setattr(ccli, "main", fake)
    priors = tmp_path / "priors"
    priors.mkdir()
    p = build_prior("scenes", "ithor", priors, root)
    assert len(built) == 1
    assert json.loads(prior_inputs_path(p).read_text())["data"]["path"] == str(root.resolve())
    assert build_prior("scenes", "ithor", priors, root) == p and len(built) == 1  # reused
    other = tmp_path / "other"
    shutil.copytree(root, other)
    meta = json.loads((other / "dataset.json").read_text())
    (other / "dataset.json").write_text(json.dumps({**meta, "created": "2026-12-14T00:00:00Z"}))
    setup_logging()
    capsys.readouterr()
    build_prior("scenes", "ithor", priors, other)
    assert len(built) == 2 and "rebuilding" in capsys.readouterr().err  # another dataset
    # A prior from before the records: reused for a source its name fully describes.
    legacy = priors / "embedding_ithor.json"
    legacy.write_text(prior.read_text())
    assert build_prior("embedding", "ithor", priors, root) == legacy and len(built) == 2
    assert prior_inputs_path(legacy).is_file()


def test_pipeline_refuses_a_finished_run_made_from_other_inputs(
    data: tuple[Path, Path], tmp_path: Path
) -> None:
    from cogrnav.commonsense.prior import load_prior, save_prior
    from cogrnav.pipeline import check_reusable, reuse_problems

    root, prior0 = data
    prior = tmp_path / "prior.json"
    shutil.copyfile(prior0, prior)
    run = tmp_path / "cogr"
    cfg = small(root, run, variant="cogr", prior=prior, total_frames=32)
    train(cfg, echo=False)
    assert json.loads((run / "run.json").read_text())["inputs"]["prior_sha256"]
    assert reuse_problems(run, cfg) == []  # the same command: reused
    assert reuse_problems(run, dataclasses.replace(cfg, progress=True, device="cpu")) == []

    # Another training cap.
    probs = reuse_problems(run, dataclasses.replace(cfg, max_episode_steps=50))
    assert probs == ["max_episode_steps: 30 -> 50"]
    with pytest.raises(SystemExit, match="max_episode_steps: 30 -> 50"):
        check_reusable(run, dataclasses.replace(cfg, max_episode_steps=50))

    # Another model switch.
    sn = cfg.model.state_norm
    flipped = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, state_norm=not sn))
    assert reuse_problems(run, flipped) == [f"model.state_norm: {sn!r} -> {not sn!r}"]

    # The prior file at the same path now holds another matrix.
    p = load_prior(prior)
    save_prior(dataclasses.replace(p, matrix=np.clip(p.matrix * 0.5, -1, 1)), prior)
    probs = reuse_problems(run, cfg)
    assert len(probs) == 1 and probs[0].startswith("prior_sha256:")
    with pytest.raises(SystemExit, match="trained from other inputs"):
        check_reusable(run, cfg)

    # A commonsense-free run does not read the prior: its hash is not compared.
    free = tmp_path / "baseline"
    fcfg = small(root, free, variant="baseline", prior=prior, total_frames=32)
    train(fcfg, echo=False)
    save_prior(p, prior)
    assert reuse_problems(free, fcfg) == []
    assert reuse_problems(tmp_path / "nothing", fcfg) == []  # no run yet


# -- cogrnav bake: stage markers ------------------------------------------------------------------


class _FakeStage:
    name = "fake"
    outputs = ("fake.txt",)
    parallel = False

    def __init__(self) -> None:
        self.ran: list[str] = []

    def prepare(self, root: Path, meta: dict[str, Any], scene_names: list[str]) -> dict[str, Any]:
        return {"prepared": True}

    def run_scene(self, scene_dir: Path, meta: dict[str, Any]) -> dict[str, Any]:
        self.ran.append(scene_dir.name)
        (scene_dir / "fake.txt").write_text("x")
        return {}


def test_bake_stage_refused_when_its_inputs_change(tmp_path: Path) -> None:
    from cogrnav.sources.bake import run_stage

    root = tmp_path / "ds"
    for s in ("A", "B"):
        (root / s).mkdir(parents=True)
    meta: dict[str, Any] = {"stages": {}}
    stage = _FakeStage()
    fp = {"weights": "self-pretrained", "weights_sha256": None}
    run_stage(stage, root, meta, ["A"], 1, False, fp)  # type: ignore[arg-type]
    marker = json.loads((root / "A" / ".stages" / "fake.done").read_text())
    assert marker["fingerprint"] == fp and meta["stages"]["fake"]["fingerprint"] == fp
    run_stage(stage, root, meta, ["A", "B"], 1, False, fp)  # type: ignore[arg-type]
    assert stage.ran == ["A", "B"]  # A reused, B baked
    other = {"weights": "user file", "weights_sha256": "ab" * 32}
    with pytest.raises(SystemExit, match="'fake' stage was baked with other inputs") as e:
        run_stage(stage, root, meta, ["A", "B"], 1, False, other)  # type: ignore[arg-type]
    assert "weights: 'self-pretrained' -> 'user file'" in str(e.value)
    # Also when dataset.json lost its record: the scenes' markers still say what made them.
    meta["stages"].pop("fake")
    with pytest.raises(SystemExit, match="A/.stages/fake.done"):
        run_stage(stage, root, meta, ["A", "B"], 1, False, other)  # type: ignore[arg-type]
    assert stage.ran == ["A", "B"]


def test_bake_stage_fingerprints_follow_the_flags(tmp_path: Path) -> None:
    from cogrnav.sources.bake import BakeConfig, stage_fingerprint

    w = tmp_path / "w.pt"
    w.write_bytes(b"one")
    cfg = BakeConfig(out=tmp_path / "d", preset="smoke")
    assert stage_fingerprint(cfg, "resnet18", 128)["weights"] == "self-pretrained"
    a = stage_fingerprint(dataclasses.replace(cfg, resnet_weights=w), "resnet18", 128)
    w.write_bytes(b"two")
    b = stage_fingerprint(dataclasses.replace(cfg, resnet_weights=w), "resnet18", 128)
    assert a["weights"] == "user file" and a["weights_sha256"] != b["weights_sha256"]
    assert stage_fingerprint(cfg, "detr", 128)["detector"] == "oracle"
    assert (
        stage_fingerprint(dataclasses.replace(cfg, detector="detr"), "detr", 128)["detector"]
        == "detr"
    )
    assert stage_fingerprint(cfg, "world", 128) != stage_fingerprint(
        dataclasses.replace(cfg, shift="fig1"), "world", 128
    )
