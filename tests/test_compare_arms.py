"""tools/compare_arms.py: the same models trained on two datasets, A − B per model with the
report's paired bootstrap; episodes are paired only when both datasets' test lists are equal."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest
from tests.test_train_helpers import make_data, small

from cogrnav.train.launch import train

ROOT = Path(__file__).resolve().parents[1]


def _tool() -> object:
    spec = importlib.util.spec_from_file_location("compare_arms", ROOT / "tools/compare_arms.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_compare_arms_pairs_episodes_only_on_equal_test_lists(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from cogrnav.cli import main

    data, _ = make_data(tmp_path / "d")
    other = tmp_path / "d2" / "data"
    shutil.copytree(data, other)
    kw = dict(total_frames=32, checkpoint_every=32, log_every=16, variant="baseline")
    for arm, d in (("a", data), ("b", data), ("c", other)):
        train(small(d, tmp_path / arm / "baseline_s0", **kw), echo=False)
        rep = tmp_path / f"rep_{arm}"
        args = ["report", str(tmp_path / arm), "--out", str(rep), "--trajectories", "0"]
        assert main([*args, "--threads", "1"]) == 0  # the report scores the run
    tool = _tool()
    capsys.readouterr()
    monkeypatch.setattr(sys, "argv", ["x", "--a", str(tmp_path / "a"), "--b", str(tmp_path / "b")])
    tool.main()  # type: ignore[attr-defined]
    out = capsys.readouterr().out
    assert "(paired)" in out
    row = next(ln for ln in out.splitlines() if ln.startswith("| Baseline"))
    assert "| +0.00 [+0.00, +0.00] | not significant |" in row  # one seed, the same run twice
    # Another dataset whose test list differs: the episodes are no longer paired.
    eps = other / "episodes" / "test.jsonl"
    eps.write_text("\n".join(eps.read_text().splitlines()[::-1]) + "\n")
    monkeypatch.setattr(sys, "argv", ["x", "--a", str(tmp_path / "a"), "--b", str(tmp_path / "c")])
    tool.main()  # type: ignore[attr-defined]
    assert "different lists (unpaired)" in capsys.readouterr().out
