"""`cogrnav run` (pipeline.py) end to end on the smoke dataset: its tables carry the aids."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cogrnav.pipeline import RunConfig, run


@pytest.mark.slow
def test_run_smoke_tables_carry_the_aids(
    smoke_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "job"
    rep = run(
        RunConfig(out=out, preset="smoke", data=smoke_root, variants=["baseline", "pr"],
                  device="cpu", progress=False)
    )  # fmt: skip
    printed = capsys.readouterr().out
    assert printed.count("Training aids:") >= 4  # every printed table (I-IV)
    assert "detections: ORACLE (ground truth)" in printed
    assert "WEAK STAND-IN" in printed  # the offline embedding prior keeps its label
    assert "target's own detection fed to the LSTM: ON" in printed
    assert "PR teacher: last checkpoint" in printed  # smoke selects the last stage-1 checkpoint
    for key in ("table1", "table2", "table3", "table4"):
        assert "Training aids:" in (rep / f"{key}.md").read_text(), key
    report = json.loads((rep / "report.json").read_text())
    assert {r["model"] for r in report["runs"]} == {"Baseline", "GAL+TVD", "COGR+TVD+PR"}
    assert all(r["aids"]["oracle_detections"] for r in report["runs"])
    assert (rep / "curves_ithor.png").is_file()
