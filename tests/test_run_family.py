"""`cogrnav run --data D` builds its priors for D's scene family (RoboThor-like apartments get the
12-target prior), and a contradicting --family is an error that names dataset.json."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cogrnav.errors import UsageError
from cogrnav.pipeline import RunConfig, run_family


def _dataset(root: Path, family: str | None) -> Path:
    root.mkdir(parents=True)
    info = {"family": family} if family else {}
    (root / "dataset.json").write_text(json.dumps(info))
    return root


def test_the_dataset_decides_the_family(tmp_path: Path) -> None:
    apts = _dataset(tmp_path / "apts", "robothor")
    rooms = _dataset(tmp_path / "rooms", "ithor")
    lineage = _dataset(tmp_path / "lineage", None)  # the lineage's offline data has no family
    assert run_family(RunConfig(data=apts), apts) == "robothor"
    assert run_family(RunConfig(data=rooms), rooms) == "ithor"
    assert run_family(RunConfig(data=lineage), lineage) == "ithor"
    assert run_family(RunConfig(data=apts, family="robothor"), apts) == "robothor"


def test_a_contradicting_family_flag_names_the_file(tmp_path: Path) -> None:
    apts = _dataset(tmp_path / "apts", "robothor")
    with pytest.raises(
        UsageError, match=r"--family ithor: .*apts/dataset.json says family 'robothor'"
    ):
        run_family(RunConfig(data=apts, family="ithor"), apts)
