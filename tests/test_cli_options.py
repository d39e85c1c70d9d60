"""Issue 15's console conventions: ``--quiet`` / ``--no-progress`` on every long verb, messages
through stdlib ``logging`` (one handler, configured in ``cogrnav.cli``), and range checks of the
``detector`` and ``run`` verbs' numeric flags (usage error, exit 2, naming the flag)."""

from __future__ import annotations

import importlib
import json
import logging
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from tests.datasets import default_scenes, write_dataset
from tests.test_train_helpers import make_data

from cogrnav.cli import apply_quiet, main, setup_logging

TINY = ["--preset", "smoke", "--num-envs", "2", "--rollout", "4", "--hidden-dim", "16",
        "--state-dim", "16", "--threads", "1", "--variant", "baseline", "--total-frames", "8"]  # fmt: skip

# (verb and subcommand, the flags it needs to parse)
LONG_VERBS: list[tuple[list[str], list[str]]] = [
    (["bake"], []),
    (["train"], ["--data", "d"]),
    (["eval"], ["--data", "d", "--agent", "random"]),
    (["select"], ["--run", "r"]),
    (["report"], []),
    (["run"], []),
    (["detector", "train"], ["--data", "d"]),
    (["detector", "eval"], ["--data", "d"]),
    (["detector", "export"], ["--data", "d"]),
    (["detector", "calibrate"], ["--data", "d"]),
    (["detector", "show"], ["--data", "d"]),
    (["commonsense", "build"], ["--out", "p.json"]),
    (["deploy", "sim"], ["--checkpoint", "c"]),
    (["deploy", "bag"], ["--checkpoint", "c", "--in", "i", "--out", "o", "--target", "Bowl"]),
]


def _parse(verb: list[str], args: list[str]) -> object:
    """The config a verb would run with (its own parser, nothing run)."""
    import tyro

    if verb == ["train"]:
        from cogrnav.train.cli import parse

        return parse(args)
    table = {
        "bake": "cogrnav.sources.bake:BakeConfig",
        "eval": "cogrnav.evaluate.cli:EvalConfig",
        "select": "cogrnav.evaluate.select:SelectConfig",
        "report": "cogrnav.evaluate.report:ReportConfig",
        "run": "cogrnav.pipeline:RunConfig",
        "detector train": "cogrnav.perception.cli:Train",
        "detector eval": "cogrnav.perception.cli:Eval",
        "detector export": "cogrnav.perception.cli:Export",
        "detector calibrate": "cogrnav.perception.cli:Calibrate",
        "detector show": "cogrnav.perception.cli:Show",
        "commonsense build": "cogrnav.commonsense.cli:BuildCfg",
        "deploy sim": "cogrnav.deploy.cli:SimConfig",
        "deploy bag": "cogrnav.deploy.cli:BagConfig",
    }
    mod, name = table[" ".join(verb)].split(":")
    return tyro.cli(getattr(importlib.import_module(mod), name), args=args)


@pytest.fixture(autouse=True)
def _restore_level() -> Iterator[None]:
    yield
    setup_logging(quiet=False)


@pytest.mark.parametrize(("verb", "need"), LONG_VERBS, ids=[" ".join(v) for v, _ in LONG_VERBS])
def test_every_long_verb_takes_quiet_and_no_progress(
    verb: list[str], need: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*verb, "--help"]) == 0
    helptext = capsys.readouterr().out
    assert "--quiet" in helptext and "--no-progress" in helptext  # documented in --help
    cfg = _parse(verb, [*need, "--no-progress"])
    assert cfg.progress is False and cfg.quiet is False  # type: ignore[attr-defined]
    cfg = apply_quiet(_parse(verb, [*need, "--quiet"]))
    assert cfg.quiet is True and cfg.progress is False  # type: ignore[attr-defined]
    assert logging.getLogger("cogrnav").level == logging.WARNING


def test_one_handler_and_module_loggers() -> None:
    for _ in range(3):
        setup_logging()
    root = logging.getLogger("cogrnav")
    assert len(root.handlers) == 1 and root.level == logging.INFO
    for mod in ("cogrnav.sources.bake", "cogrnav.sources.lineage", "cogrnav.train.run",
                "cogrnav.train.cli", "cogrnav.evaluate.cli", "cogrnav.evaluate.report",
                "cogrnav.pipeline", "cogrnav.perception.cli", "cogrnav.perception.stages",
                "cogrnav.commonsense.cli", "cogrnav.deploy.cli"):  # fmt: skip
        assert importlib.import_module(mod).log.name == mod


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    torch.set_num_threads(1)
    return make_data(tmp_path_factory.mktemp("cliopts"))


def test_train_status_lines_are_log_messages_quiet_hides_them(
    data: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    loud, quiet = tmp_path / "loud", tmp_path / "quiet"
    assert main(["train", *TINY, "--no-progress", "--data", str(data[0]), "--out", str(loud)]) == 0
    err = capsys.readouterr().err
    assert "train baseline (batched)" in err and "done: 8 frames" in err
    assert main(["train", *TINY, "--quiet", "--data", str(data[0]), "--out", str(quiet)]) == 0
    cap = capsys.readouterr()
    assert "train baseline" not in cap.err + cap.out and "done:" not in cap.err + cap.out
    assert "done: 8 frames" in (quiet / "console.log").read_text()  # the run's log keeps all
    assert json.loads((quiet / "config.json").read_text())["progress"] is False


def test_eval_quiet_keeps_the_table_drops_the_status(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = write_dataset(tmp_path / "ds", scenes=default_scenes()[:2])
    base = ["eval", "--agent", "random", "--data", str(ds), "--split", "train",
            "--max-episodes", "4", "--episodes-out", str(tmp_path / "r.jsonl")]  # fmt: skip
    assert main([*base, "--no-progress"]) == 0
    cap = capsys.readouterr()
    assert "overall" in cap.out and "per-episode records" in cap.err
    assert main([*base, "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "overall" in cap.out and "per-episode records" not in cap.err


@pytest.mark.parametrize(
    "args",
    [
        ["detector", "train", "--steps", "0"],
        ["detector", "train", "--batch-size", "0"],
        ["detector", "train", "--image-size", "-1"],
        ["detector", "train", "--num-queries", "0"],
        ["detector", "train", "--layers", "0"],
        ["detector", "train", "--lr", "0"],
        ["detector", "train", "--threads", "-1"],
        ["detector", "eval", "--batch-size", "0"],
        ["detector", "eval", "--threads", "-2"],
        ["detector", "export", "--batch-size", "0"],
        ["detector", "export", "--score-threshold", "1.5"],
        ["detector", "calibrate", "--batch-size", "0"],
    ],
    ids=lambda a: " ".join(a[1:3]),
)
def test_detector_rejects_out_of_range_numbers(
    args: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = tmp_path / "ds"
    assert main([*args, "--data", str(ds)]) == 2
    err = capsys.readouterr().err
    assert args[2] in err and "Traceback" not in err
    assert not ds.exists()


@pytest.mark.parametrize(
    ("flag", "value"),
    [("--total-frames", ["0"]), ("--seeds", ["0", "-1"]), ("--variants", ["cogr", "nope"])],
)
def test_run_rejects_out_of_range_numbers(
    flag: str, value: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "job"
    assert main(["run", "--preset", "smoke", "--out", str(out), flag, *value]) == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err
    assert not out.exists()  # refused before the bake


def test_bake_quiet_hides_the_status_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["bake", "--preset", "smoke", "--scenes", "FloorPlan1", "--image-size", "32",
            "--no-perception", "--no-episodes", "--workers", "1"]  # fmt: skip
    assert main([*base, "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    assert "baked 1 scenes" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path / "b"), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "baked" not in cap.err + cap.out and (tmp_path / "b" / "dataset.json").is_file()


def test_python_dash_m_cogrnav_is_the_cli() -> None:
    import subprocess
    import sys

    from cogrnav import __version__

    out = subprocess.run(
        [sys.executable, "-m", "cogrnav", "--version"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == __version__
