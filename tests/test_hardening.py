"""Issue 15's defects as a new or hostile user meets them: hangs, resume, overwriting, broken
datasets, tracebacks, silent substitutions, orphaned processes, stale files, path escapes.

Every test drives the ``cogrnav`` entry point (``cogrnav.cli.main``) where the defect was a CLI
one, and checks the exit-code scheme: 0 done, 1 data error, 2 usage error.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import torch
from tests.datasets import default_scenes, write_dataset
from tests.test_train_helpers import make_data

from cogrnav.cli import main
from cogrnav.errors import UsageError
from cogrnav.offline.errors import DatasetError
from cogrnav.offline.reader import RESNET, OfflineDataset

REPO = Path(__file__).resolve().parents[1]
TINY = ["--preset", "smoke", "--num-envs", "2", "--rollout", "4", "--hidden-dim", "16",
        "--state-dim", "16", "--no-progress", "--threads", "1", "--variant", "baseline"]  # fmt: skip


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    torch.set_num_threads(1)
    return make_data(tmp_path_factory.mktemp("hardening"))


@pytest.fixture(scope="module")
def trained(data: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 8-frame run (its checkpoint feeds eval / select)."""
    out = tmp_path_factory.mktemp("trained") / "run"
    assert (
        main(["train", *TINY, "--data", str(data[0]), "--out", str(out), "--total-frames", "8"])
        == 0
    )
    return out


@pytest.fixture
def small(tmp_path: Path) -> Path:
    """A fresh two-scene dataset (train split only) a test may break."""
    return write_dataset(tmp_path / "ds", scenes=default_scenes()[:2])


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err + cap.out
    return cap.err + cap.out


def _edit_meta(root: Path, **fields: Any) -> None:
    p = root / "dataset.json"
    meta = json.loads(p.read_text())
    meta.update(fields)
    p.write_text(json.dumps(meta))


# -- hangs: every count / size / interval flag is range-checked --------------------------------
@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--checkpoint-every", "0"),
        ("--checkpoint-every", "-5"),
        ("--log-every", "0"),
        ("--num-envs", "0"),
        ("--max-episode-steps", "0"),
        ("--total-frames", "-1"),
        ("--threads", "0"),
        ("--eval-episodes", "0"),
        ("--keep-checkpoints", "-1"),
        ("--variant", "foo"),
        ("--teacher-variant", "cogr_tdv"),
    ],
)
def test_train_rejects_out_of_range_counts(
    data: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    flag: str,
    value: str,
) -> None:
    rc = main(["train", *TINY, "--data", str(data[0]), "--out", str(tmp_path / "r"), flag, value])
    assert rc == 2
    assert flag in _err(capsys)
    assert not (tmp_path / "r").exists()  # refused before anything was written


@pytest.mark.parametrize(
    ("flag", "value"), [("--num-envs", "0"), ("--max-episodes", "0"), ("--max-steps", "-1")]
)
def test_eval_rejects_out_of_range_counts(
    small: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str
) -> None:
    rc = main(["eval", "--agent", "random", "--data", str(small), "--split", "train",
               "--no-progress", flag, value])  # fmt: skip
    assert rc == 2 and flag in _err(capsys)


def test_evaluate_num_envs_zero_raises(small: Path) -> None:
    from cogrnav.evaluate.agents import RandomAgent
    from cogrnav.evaluate.runner import evaluate

    with pytest.raises(ValueError, match="num_envs"):
        evaluate(small, "train", RandomAgent(0), num_envs=0, progress=False)


def test_select_rejects_out_of_range_counts(
    trained: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["select", "--run", str(trained), "--num-envs", "0", "--no-progress"]) == 2
    assert "--num-envs" in _err(capsys)


# -- resume ---------------------------------------------------------------------------------
def test_resume_with_only_out_and_moved_dataset(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    ds = tmp_path / "ds"
    shutil.copytree(data[0], ds)
    monkeypatch.chdir(tmp_path)
    # relative paths on the command line are stored absolute
    assert main(["train", *TINY, "--data", "ds", "--out", "R", "--total-frames", "8"]) == 0
    stored = json.loads((tmp_path / "R" / "config.json").read_text())
    assert Path(stored["data"]).is_absolute() and Path(stored["out"]).is_absolute()
    # the README's command, with no other flag
    assert main(["train", "--out", "R", "--resume"]) == 0
    assert json.loads((tmp_path / "R" / "run.json").read_text())["status"] == "done"
    # the dataset moved: the error says how to point the run at it, then --data does
    ds.rename(tmp_path / "moved")
    assert main(["train", "--out", "R", "--resume"]) == 1
    assert "--data" in _err(capsys)
    assert main(["train", "--out", "R", "--resume", "--data", "moved", "--total-frames", "16"]) == 0
    stored = json.loads((tmp_path / "R" / "config.json").read_text())
    assert stored["data"] == str(tmp_path / "moved")
    assert json.loads((tmp_path / "R" / "run.json").read_text())["result"]["frames"] == 16


def test_resume_without_a_run_is_an_error(
    data: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["train", *TINY, "--data", str(data[0]), "--out", str(tmp_path / "none"), "--resume"])
    assert rc == 2 and "holds no cogrnav run" in _err(capsys)
    assert not (tmp_path / "none").exists()  # no fresh start behind the user's back


def test_fresh_start_truncates_a_dead_runs_metrics(data: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    # a run killed before its first checkpoint: config + metrics rows, no checkpoints
    (out / "config.json").write_text("{}")
    (out / "metrics.jsonl").write_text(json.dumps({"frames": 4, "sr": 0.123456}) + "\n")
    args = ["train", *TINY, "--data", str(data[0]), "--out", str(out), "--total-frames", "8",
            "--log-every", "4"]  # fmt: skip
    assert main(args) == 0
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines() if x.strip()]
    assert rows and all(r.get("sr") != 0.123456 for r in rows)  # only the new run's rows


# -- overwriting ----------------------------------------------------------------------------
def test_out_on_a_foreign_folder_needs_force(
    data: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    (out / "metrics.jsonl").write_text("my own file\n")
    args = ["train", *TINY, "--data", str(data[0]), "--out", str(out), "--total-frames", "8"]
    assert main(args) == 2
    assert "--force" in _err(capsys)
    assert (out / "metrics.jsonl").read_text() == "my own file\n"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.jsonl", "thesis.tex"]
    assert main([*args, "--force"]) == 0
    assert (out / "thesis.tex").read_text() == "precious"


def test_bake_out_on_a_foreign_folder_needs_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "notes.txt").write_text("x")
    assert main(["bake", "--out", str(tmp_path), "--no-perception", "--no-progress"]) == 2
    assert "--force" in _err(capsys)


# -- run.json after a crash -----------------------------------------------------------------
def test_run_json_says_failed_after_a_crash(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tests.test_train_helpers import small as small_cfg

    from cogrnav.train import batched
    from cogrnav.train.launch import train

    def boom(self: Any) -> dict[str, Any]:
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(batched.BatchedTrainer, "train", boom)
    out = tmp_path / "crash"
    with pytest.raises(RuntimeError, match="disk on fire"):
        train(small_cfg(data[0], out, variant="baseline", total_frames=8), echo=False)
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed" and "disk on fire" in info["error"]


def test_run_json_says_failed_when_the_trainer_cannot_start(
    data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tests.test_train_helpers import small as small_cfg

    from cogrnav.train import batched
    from cogrnav.train.launch import train

    def boom(self: Any, *a: Any, **k: Any) -> None:
        raise MemoryError("no room")

    monkeypatch.setattr(batched.BatchedTrainer, "__init__", boom)
    out = tmp_path / "crash"
    with pytest.raises(MemoryError):
        train(small_cfg(data[0], out, variant="baseline", total_frames=8), echo=False)
    assert json.loads((out / "run.json").read_text())["status"] == "failed"


# -- datasets -------------------------------------------------------------------------------
def test_unknown_format_version_is_rejected_everywhere(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _edit_meta(small, format="cogrnav-offline/9")
    with pytest.raises(DatasetError) as ei:
        OfflineDataset(small)
    assert ei.value.file == "dataset.json" and ei.value.key == "format"
    assert main(["validate", str(small)]) == 1
    assert "[format]" in _err(capsys)  # printed literally, not eaten as rich markup
    assert main(["eval", "--agent", "random", "--data", str(small), "--split", "train",
                 "--no-progress"]) == 1  # fmt: skip
    assert "cogrnav-offline/9" in _err(capsys)
    assert main(["train", *TINY, "--data", str(small), "--out", str(tmp_path / "r")]) == 1
    assert "unknown format version" in _err(capsys)


def test_unknown_family_does_not_fall_back_to_ithor(
    small: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _edit_meta(small, family="habitat")
    with pytest.raises(DatasetError, match="habitat") as ei:
        OfflineDataset(small)
    assert ei.value.key == "family"
    lenient = OfflineDataset(small, strict=False)
    with pytest.raises(DatasetError, match="unknown dataset family"):
        _ = lenient.family
    assert main(["validate", str(small)]) == 1
    assert "[family]" in _err(capsys)


def _rewrite_resnet(root: Path, scene: str, fn: Any) -> str:
    with h5py.File(root / scene / RESNET, "a") as f:
        keys = sorted(f)
        for k in keys:
            arr = fn(f[k][()])
            del f[k]
            f.create_dataset(k, data=arr)
    return keys[0]


def test_channels_last_resnet_map_is_rejected(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = _rewrite_resnet(small, "FloorPlan1", lambda a: np.transpose(a, (0, 2, 3, 1)))
    sc = OfflineDataset(small).scene("FloorPlan1")
    with pytest.raises(DatasetError, match="channels-last") as ei:
        sc.resnet()
    e = ei.value
    assert (e.scene, e.file, e.key) == ("FloorPlan1", RESNET, first)
    assert "cogrnav bake" in e.message  # the fix
    assert main(["validate", str(small), "--require", "world", "resnet18"]) == 1
    out = _err(capsys)
    assert f"[{first}]" in out and "(1, 7, 7, 512)" in out
    assert main(["train", *TINY, "--data", str(small), "--out", str(tmp_path / "r")]) == 1
    assert "channels-last" in _err(capsys)


def test_all_nan_features_are_rejected(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _rewrite_resnet(small, "FloorPlan201", lambda a: np.full_like(a, np.nan))
    with pytest.raises(DatasetError, match="NaN") as ei:
        OfflineDataset(small).scene("FloorPlan201").resnet()
    assert (ei.value.scene, ei.value.file) == ("FloorPlan201", RESNET) and ei.value.key
    assert main(["validate", str(small)]) == 1
    assert "NaN" in _err(capsys)
    assert main(["train", *TINY, "--data", str(small), "--out", str(tmp_path / "r")]) == 1
    assert "FloorPlan201" in _err(capsys)


def test_a_dataset_with_no_scenes_fails_validate_and_eval(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = write_dataset(tmp_path / "empty", scenes=[])
    assert main(["validate", str(root)]) == 1
    assert "no scenes" in _err(capsys)
    assert main(["eval", "--agent", "random", "--data", str(root), "--split", "test",
                 "--no-progress"]) == 1  # fmt: skip
    assert "no episodes" in _err(capsys)


def test_unreadable_file_gives_a_message(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    g = small / "FloorPlan1" / "graph.json"
    g.unlink()
    g.mkdir()  # unreadable even for root (chmod would not stop it)
    assert main(["eval", "--agent", "random", "--data", str(small), "--split", "train",
                 "--no-progress"]) == 1  # fmt: skip
    assert "FloorPlan1/graph.json" in _err(capsys)
    assert main(["validate", str(small)]) == 1
    assert "FloorPlan1/graph.json" in _err(capsys)


def test_validate_episode_line_that_is_a_bare_number(
    small: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (small / "episodes").mkdir()
    (small / "episodes" / "train.jsonl").write_text("5\n")
    assert main(["validate", str(small)]) == 1
    out = _err(capsys)
    assert "episodes/train.jsonl [line 1]" in out and "JSON object" in out


def test_scene_names_are_confined_to_the_root(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    outside = write_dataset(tmp_path / "x", scenes=default_scenes()[:1])
    assert (outside / "FloorPlan1").is_dir()
    meta = json.loads((small / "dataset.json").read_text())
    meta["splits"]["train"].append("../x/FloorPlan1")
    (small / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="plain folder"):
        OfflineDataset(small)
    lenient = OfflineDataset(small, strict=False)
    for bad in ("../x/FloorPlan1", "..", "/etc", "a/b"):
        with pytest.raises(DatasetError):
            lenient.scene(bad)
    assert main(["validate", str(small)]) == 1
    assert "../x/FloorPlan1" in _err(capsys)


# -- tracebacks instead of messages ---------------------------------------------------------
def test_show_on_a_missing_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["show", "--data", str(tmp_path / "nope"), "--scene", "FloorPlan1",
               "--out", str(tmp_path / "f")])  # fmt: skip
    assert rc == 1 and "not a folder" in _err(capsys)


def test_validate_takes_data_like_the_other_verbs(
    small: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = default_scenes()[0].name
    for argv in (
        [str(small)],
        ["--data", str(small)],
        ["--scenes", scene, "--data", str(small)],  # the tuple option must not swallow it
        [f"--data={small}", "--images", "none"],
    ):
        assert main(["validate", *argv]) == 0, argv
        assert "scenes checked: OK" in _err(capsys)
    assert main(["validate", "--data", str(small / "nope")]) == 1
    assert "not a folder" in _err(capsys)


def test_show_on_a_scene_the_dataset_does_not_have(
    small: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cogrnav.offline.reader import OfflineDataset

    real = OfflineDataset(small).scenes[0]
    typo = real[:-1] + ("9" if real[-1] != "9" else "8")
    rc = main(["show", "--data", str(small), "--scene", typo, "--out", str(tmp_path / "f")])
    err = _err(capsys)
    # a scene the dataset never listed: not the "re-run the bake" hint, which cannot help
    assert rc == 1 and "not a scene of the dataset" in err and real in err, err
    assert "cogrnav bake" not in err


def test_run_and_study_on_a_missing_dataset_fail_before_the_prior(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a typo in --data used to build (and write) an AI2-Thor prior, then fail at "3/4 train"
    for verb in (["run", "--preset", "smoke"], ["study", "core"]):
        out = tmp_path / verb[0]
        rc = main([*verb, "--data", str(tmp_path / "nope"), "--out", str(out), "--no-progress"])
        err = _err(capsys)
        assert rc == 1 and "--data" in err and "nope" in err and "cogrnav bake" in err, err
        assert not (out / "priors").exists()


def test_bake_unknown_scene_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["bake", "--out", str(tmp_path / "d"), "--scenes", "NotAScene", "--no-perception",
               "--no-progress"])  # fmt: skip
    assert rc == 2 and "'NotAScene' is not a scene of the ithor family" in _err(capsys)


def test_bake_unknown_shift_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It was a KeyError traceback from the world stage, after --out had been made."""
    out = tmp_path / "d"
    rc = main(["bake", "--preset", "smoke", "--shift", "bogus", "--out", str(out),
               "--no-progress"])  # fmt: skip
    err = _err(capsys)
    assert rc == 2 and "--shift 'bogus'" in err and "inverted_rooms" in err, err
    assert not out.exists()


def test_bake_next_to_a_foreign_dataset_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "dataset.json").write_text(json.dumps({"name": "someone else's", "version": 3}))
    rc = main(["bake", "--out", str(tmp_path), "--no-perception", "--no-progress"])
    assert rc == 1 and "only continues" in _err(capsys)
    assert json.loads((tmp_path / "dataset.json").read_text())["version"] == 3
    (tmp_path / "dataset.json").write_text("not json")
    assert main(["bake", "--out", str(tmp_path), "--no-perception", "--no-progress"]) == 1
    _err(capsys)


def test_train_and_select_missing_files(
    data: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["train", *TINY, "--data", str(data[0]), "--out", str(tmp_path / "r"),
               "--variant", "cogr", "--prior", str(tmp_path / "missing.json")])  # fmt: skip
    assert rc == 1 and "missing.json" in _err(capsys)
    rc = main(["train", *TINY, "--data", str(tmp_path / "nodata"), "--out", str(tmp_path / "r")])
    assert rc == 1 and "nodata" in _err(capsys)
    assert main(["select", "--run", str(tmp_path / "norun"), "--no-progress"]) == 1
    assert "norun" in _err(capsys)


def test_eval_device_auto(
    data: tuple[Path, Path], trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["eval", "--agent", "checkpoint", "--checkpoint", str(trained), "--data",
               str(data[0]), "--split", "val", "--max-episodes", "2", "--device", "auto",
               "--no-progress", "--episodes-out", str(tmp_path / "e.jsonl")])  # fmt: skip
    assert rc == 0, _err(capsys)
    assert len((tmp_path / "e.jsonl").read_text().splitlines()) == 2


def test_eval_refuses_a_checkpoint_of_another_family(
    data: tuple[Path, Path], trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # An AI2-Thor checkpoint on RoboThor-like apartments used to run and score: its targets,
    # prior rows and detection slots are indexed by position, so it looked for other objects.
    other = tmp_path / "other"
    shutil.copytree(data[0], other, ignore=shutil.ignore_patterns(".resident"))
    _edit_meta(other, family="robothor")
    rc = main(["eval", "--agent", "checkpoint", "--checkpoint", str(trained), "--data",
               str(other), "--split", "val", "--max-episodes", "2", "--no-progress",
               "--episodes-out", str(tmp_path / "e.jsonl")])  # fmt: skip
    err = _err(capsys)
    assert rc == 1 and "'ithor' family" in err and "'robothor'" in err, err
    assert not (tmp_path / "e.jsonl").exists()
    _edit_meta(other, family="ithor", targets=list(OfflineDataset(data[0]).family.targets)[:-1])
    rc = main(["eval", "--agent", "checkpoint", "--checkpoint", str(trained), "--data",
               str(other), "--split", "val", "--max-episodes", "2", "--no-progress"])  # fmt: skip
    err = _err(capsys)
    n = len(OfflineDataset(data[0]).family.targets)
    assert rc == 1 and f"{n} targets" in err and f"with {n - 1} / " in err, err


def test_resolve_device_is_one_helper() -> None:
    from cogrnav.device import resolve_device
    from cogrnav.perception.data import resolve_device as perception_resolve
    from cogrnav.train.builder import resolve_device as train_resolve

    want = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    for f in (resolve_device, perception_resolve, train_resolve):
        assert f("auto") == want
        assert f("cpu") == torch.device("cpu")
        with pytest.raises(UsageError):
            f("toaster")


# -- silent substitutions / conflicting flags -----------------------------------------------
def test_llm_options_imply_or_conflict_with_source(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cogrnav.commonsense.cli import BuildCfg, resolve_source

    argv = ["--out", "p.json", "--llm-base-url", "http://x/v1", "--llm-model", "m"]
    cfg = BuildCfg(out=Path("p.json"), llm_base_url="http://x/v1", llm_model="m")
    assert resolve_source(cfg, argv).source == "llm"
    rc = main(["commonsense", "--source", "embedding", "--llm-model", "m",
               "--out", str(tmp_path / "p.json")])  # fmt: skip
    assert rc == 2 and "--source llm" in _err(capsys)
    assert not (tmp_path / "p.json").exists()


def test_conflicting_flags_are_rejected(
    data: tuple[Path, Path], trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["train", "pr", *TINY, "--data", str(data[0]), "--out", str(tmp_path / "pr"),
               "--teacher", str(trained)])  # fmt: skip
    assert rc == 2 and "--teacher" in _err(capsys)
    rc = main(["eval", "--agent", "random", "--checkpoint", str(trained), "--data", str(data[0]),
               "--no-progress"])  # fmt: skip
    assert rc == 2 and "--checkpoint" in _err(capsys)


# -- processes and files --------------------------------------------------------------------
def test_bake_sweeps_temporary_files_of_a_killed_bake(tmp_path: Path) -> None:
    from cogrnav.sources.bake import BakeConfig, bake

    cfg = BakeConfig(out=tmp_path / "d", preset="smoke", scenes=["FloorPlan1"], image_size=32,
                     perception=False, episodes=False, progress=False, workers=1)  # fmt: skip
    (root,) = bake(cfg)
    stale = [root / ".dataset.json.abc123.tmp", root / "FloorPlan1" / ".graph.json.x9.tmp"]
    for p in stale:
        p.write_text("half")
    bake(cfg)
    assert not any(p.exists() for p in stale)
    assert (root / "FloorPlan1" / "graph.json").is_file()


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid and b"resource_tracker" not in cmd:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = (Path("/proc") / str(pid) / "stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_a3c_workers_exit_when_the_trainer_is_killed(
    data: tuple[Path, Path], tmp_path: Path
) -> None:
    out = tmp_path / "a3c"
    script = (
        "import sys, torch; torch.set_num_threads(1)\n"
        "from cogrnav.cli import main\n"
        f"sys.exit(main(['train', '--data', {str(data[0])!r}, '--out', {str(out)!r},"
        " '--trainer', 'a3c', '--workers', '1', '--variant', 'baseline', '--hidden-dim', '16',"
        " '--state-dim', '16', '--total-frames', '100000000', '--no-progress', '--threads', '1',"
        " '--checkpoint-every', '100000000', '--log-every', '100000000']))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, cwd=REPO)
    try:
        deadline = time.time() + 120
        log = out / "console.log"
        while time.time() < deadline:
            if log.is_file() and "ready" in log.read_text():
                break
            assert proc.poll() is None, "trainer exited early"
            time.sleep(0.5)
        else:
            pytest.fail("A3C worker never became ready")
        workers = _children(proc.pid)
        assert workers, "no worker process found"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.time() + 60
        while time.time() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.5)
        left = [w for w in workers if _alive(w)]
        for w in left:  # clean up our own orphans before failing
            os.kill(w, signal.SIGKILL)
        assert not left, f"A3C workers {left} outlived their trainer"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_bake_room_scale_is_recorded_and_checked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``cogrnav bake --room-scale`` reaches the scenes, dataset.json and the world stage's
    fingerprint; a resume with another scale and a RoboThor bake are refused."""
    out = tmp_path / "d"
    args = ["bake", "--out", str(out), "--scenes", "FloorPlan426", "--no-perception",
            "--no-progress", "--no-episodes", "--workers", "1"]  # fmt: skip
    assert main([*args, "--room-scale", "2.5"]) == 0
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["room_scale"] == 2.5
    scene = json.loads((out / "FloorPlan426" / "scene.json").read_text())
    assert scene["meta"]["room_scale"] == 2.5
    assert len(scene["reachable"]) > 120  # a smoke-sized bathroom has about 55-85 points
    assert main(args) == 1 and "'room_scale' is 2.5" in _err(capsys)
    rc = main(["bake", "--out", str(tmp_path / "r"), "--family", "robothor", "--room-scale", "2",
               "--no-perception", "--no-progress"])  # fmt: skip
    assert rc == 2 and "AI2-Thor-like rooms only" in _err(capsys)


# -- a full disk -----------------------------------------------------------------------------
def test_bake_refuses_a_perception_stage_the_disk_cannot_hold(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The ResNet-18 stage would fail with ENOSPC an hour into a large bake: it is refused up
    front from the world stage's view counts, before the backbone is even pretrained."""
    import cogrnav.sources.bake as bake_mod

    out = tmp_path / "d"
    base = ["bake", "--preset", "smoke", "--scenes", "FloorPlan1", "--image-size", "32",
            "--no-episodes", "--workers", "1", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main([*base, "--no-perception"]) == 0
    capsys.readouterr()
    views = json.loads((out / "FloorPlan1" / ".stages" / "world.done").read_text())["views"]
    monkeypatch.setattr(bake_mod, "disk_free", lambda _p: views * 50_000)  # just short
    assert main(base) == 1
    err = _err(capsys)
    assert "resnet18 stage" in err and "GB free" in err and "--scenes" in err, err
    assert f"{views:,} views" in err and "Traceback" not in err
    assert not (out / "weights").exists() and not (out / "FloorPlan1" / RESNET).exists()


def test_a_full_disk_gets_the_fix_not_only_the_errno(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """/dev/full fails every write with ENOSPC: the real errors of Python and of HDF5 (whose
    text only quotes the errno) both name the fix and how to resume."""
    from cogrnav.cli import _run_verb
    from cogrnav.errors import disk_full

    def write_text(_rest: list[str]) -> int:
        with open("/dev/full", "w") as f:
            f.write("x" * 65536)
        return 0

    def write_hdf5(_rest: list[str]) -> int:
        with h5py.File("/dev/full", "w") as f:
            f.create_dataset("x", data=np.zeros(100_000))
        return 0

    for fn in (write_text, write_hdf5):
        assert _run_verb("bake", fn, []) == 1
        err = _err(capsys)
        assert "No space left on device" in err and "The disk is full" in err, err
        assert "GB free" in err and "--resume" in err and "Traceback" not in err
    assert not disk_full(OSError(2, "No such file or directory", "x"))
    assert not disk_full(ValueError("No space left on device"))


def test_a_folder_that_is_no_dataset_is_named_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A folder with neither a dataset.json nor lineage scene folders (a typo, an empty dir) was
    read as the lineage's data, so errors blamed missing scenes or empty splits."""
    (tmp_path / "notes.json").write_text("{}")
    (tmp_path / "FloorPlan1").mkdir()  # a scene-like folder without a graph.json
    for argv in (["show", "--data", str(tmp_path), "--scene", "FloorPlan1", "--out", str(tmp_path / "f")],
                 ["eval", "--agent", "random", "--data", str(tmp_path), "--split", "test",
                  "--no-progress"]):  # fmt: skip
        assert main(argv) == 1
        err = _err(capsys)
        assert "not a dataset" in err and "cogrnav bake --out" in err, err
    with pytest.raises(DatasetError, match="not a dataset"):
        OfflineDataset(tmp_path)
    OfflineDataset(tmp_path, strict=False)  # the validator opens it to report on it itself
