"""`cogrnav report` on real run folders: unfinished runs are left out, the aids are printed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from tests.test_train_helpers import make_data, small

from cogrnav.commonsense.prior import Prior, load_prior, save_prior
from cogrnav.train.launch import train


def _stand_in_prior(src: Path, dst: Path) -> Path:
    p = load_prior(src)
    label = "WEAK STAND-IN: test sentence-embedding similarity, not an LLM"
    save_prior(
        Prior(p.targets, p.categories, p.matrix, {"source": "embedding", "label": label,
                                                  "stand_in": True}),
        dst,
    )  # fmt: skip
    return dst


def test_killed_run_left_out_and_tables_carry_the_aids(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cogrnav.cli import main

    data, prior = make_data(tmp_path / "d")
    meta = json.loads((data / "dataset.json").read_text())
    meta["stages"]["detr"] = {"detector": "oracle"}  # as the smoke / quick bakes record it
    (data / "dataset.json").write_text(json.dumps(meta))
    weak = _stand_in_prior(prior, tmp_path / "weak.json")
    runs = tmp_path / "runs"
    kw = dict(total_frames=32, checkpoint_every=32, log_every=16)
    train(small(data, runs / "baseline", variant="baseline", **kw), echo=False)
    train(small(data, runs / "cogr", variant="cogr", prior=weak, imitation_coef=0.5,
                imitation_frames=16, lr=3e-4, **kw), echo=False)  # fmt: skip
    killed = runs / "killed"
    train(small(data, killed, variant="gal_tvd", **kw), echo=False)
    # Simulate a SIGKILL mid-run: run.json still says "running", its process is gone.
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    info = json.loads((killed / "run.json").read_text())
    info.update(status="running", pid=dead.pid)
    info.pop("result", None)
    (killed / "run.json").write_text(json.dumps(info))
    interrupted = runs / "interrupted"
    train(small(data, interrupted, variant="cogr_tvd", prior=weak, **kw), echo=False)
    info = json.loads((interrupted / "run.json").read_text())
    (interrupted / "run.json").write_text(json.dumps({**info, "status": "interrupted"}))

    rep = tmp_path / "rep"
    assert main(["report", str(runs), "--out", str(rep), "--trajectories", "1",
                 "--threads", "1"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert f"left out {killed}: killed" in err and f"left out {interrupted}: interrupted" in err
    report = json.loads((rep / "report.json").read_text())
    assert sorted(r["model"] for r in report["runs"]) == ["Baseline", "COGR"]
    assert {Path(x["path"]) for x in report["left_out"]} == {killed, interrupted}
    md = (rep / "report.md").read_text()
    assert "Left out (not finished)" in md
    rows4 = [ln for ln in (rep / "table4.md").read_text().splitlines() if ln.startswith("| I ")]
    assert [ln.split("|")[2].strip() for ln in rows4] == [
        "Random",
        "Baseline",
        "COGR",
        "Shortest-path oracle (ceiling)",
    ]

    t1 = (rep / "table1.md").read_text()
    foot = next(ln for ln in t1.splitlines() if ln.startswith("Training aids:"))
    assert "target's own detection fed to the LSTM: ON" in foot
    assert "state LayerNorm: ON" in foot
    assert "detections: ORACLE (ground truth)" in foot
    assert "WEAK STAND-IN" in foot  # the stand-in prior keeps its label
    assert "imitation term: ON (weight 0.5, first 16 frames) (1 runs)" in foot
    assert "imitation term: off (1 runs)" in foot
    assert "lr 0.0003 (1 runs)" in foot and "lr 0.0001 (1 runs)" in foot
    assert "GloVe: bundled 50-d (not the paper's 300-d)" in foot
    assert "stratified bootstrap" in t1
    for key in ("table2", "table3", "table4"):
        assert "Training aids:" in (rep / f"{key}.md").read_text(), key
    aids = {Path(r["path"]).name: r["aids"] for r in report["runs"]}
    assert aids["cogr"]["prior"].startswith("WEAK STAND-IN") and aids["cogr"]["lr"] == 3e-4
    assert aids["baseline"]["oracle_detections"] is True
