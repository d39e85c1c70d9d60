"""The README's "Step by step" commands, run exactly as printed, on the smoke dataset.

The test parses the first ``bash`` block under "## Step by step", joins ``\\`` continuations and
runs every ``cogrnav ...`` line through the ``cogrnav`` entry point in a temporary folder where
``data/smoke`` is a copy of the session's smoke bake (``smoke_root``). Skipped, and listed by
:func:`test_readme_skips_only_what_needs_a_network_or_torchrun`:

* ``export OPENAI_API_KEY=...`` and the ``--source llm`` lines (a network and an API key); the
  file the first LLM line would write is a copy of ``prior.json``, so the ``compare`` line that
  reads it still runs as printed;
* the ``torchrun`` line (tests/test_distributed_fast.py runs the same DDP path with 2 ranks).

The commands train with ``--preset quick``; for the test the quick *training* preset is shrunk
to a few dozen frames (the command lines are unchanged), so the block runs in seconds.
"""

from __future__ import annotations

import shlex
import shutil
from pathlib import Path

import pytest
import torch

README = Path(__file__).resolve().parents[1] / "README.md"
SKIPPED = {
    "export": "sets an API key",
    "--source llm": "needs an LLM endpoint (network, API key)",
    "torchrun": "several processes; the DDP path is tests/test_distributed_fast.py",
}


def readme_commands() -> list[tuple[str, str | None]]:
    """``(command, why skipped or None)`` for every command line of the Step-by-step block."""
    text = README.read_text()
    section = text.split("## Step by step", 1)[1]
    block = section.split("```bash", 1)[1].split("```", 1)[0]
    out: list[tuple[str, str | None]] = []
    for raw in block.replace("\\\n", " ").splitlines():
        words = shlex.split(raw, comments=True)
        if not words:
            continue
        cmd = shlex.join(words)
        why: str | None = None
        if words[0] in ("export", "torchrun"):
            why = SKIPPED[words[0]]
        elif "--source llm" in cmd:
            why = SKIPPED["--source llm"]
        elif words[0] != "cogrnav":
            why = "not a cogrnav command"
        out.append((cmd, why))
    return out


def test_readme_skips_only_what_needs_a_network_or_torchrun() -> None:
    cmds = readme_commands()
    skipped = [(c.split()[0], w) for c, w in cmds if w is not None]
    assert skipped == [
        ("export", SKIPPED["export"]),
        ("cogrnav", SKIPPED["--source llm"]),
        ("cogrnav", SKIPPED["--source llm"]),
        ("torchrun", SKIPPED["torchrun"]),
    ]
    assert sum(w is None for _, w in cmds) >= 15


def test_readme_step_by_step_commands_run(
    smoke_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cogrnav.cli import main
    from cogrnav.train import config as train_config

    shutil.copytree(smoke_root, tmp_path / "data" / "smoke")
    monkeypatch.chdir(tmp_path)
    tiny = dict(train_config.PRESETS["smoke"], total_frames=64, checkpoint_every=32, log_every=32,
                num_envs=2, eval_episodes=4, eval_max_steps=10)  # fmt: skip
    monkeypatch.setitem(train_config.PRESETS, "quick", tiny)
    torch.set_num_threads(1)
    ran = []
    for cmd, why in readme_commands():
        words = shlex.split(cmd)
        if why is not None:
            if "--source" in words and "--out" in words and Path("prior.json").is_file():
                stand_in = Path(words[words.index("--out") + 1])
                if not stand_in.exists():  # what the compare line reads
                    shutil.copy("prior.json", stand_in)
            continue
        assert main(words[1:]) == 0, cmd
        ran.append(cmd)
    assert len(ran) >= 15
    for p in ("prior.json", "prior.png", "prior_scenes.json", "random.jsonl", "oracle.jsonl",
              "cogr.jsonl", "cogr_sampled.jsonl", "runs/cogr_tvd/eval/summary.json",
              "runs/pr/stage2/run.json",
              "report/report.md"):  # fmt: skip
        assert (tmp_path / p).is_file(), p
    assert list((tmp_path / "figs").iterdir())


def learned_detection_commands() -> list[str]:
    """The command lines of the README's "Oracle vs learned detections" block."""
    section = README.read_text().split("**Oracle vs learned detections**", 1)[1]
    block = section.split("```bash", 1)[1].split("```", 1)[0]
    return [shlex.join(w) for raw in block.splitlines() if (w := shlex.split(raw, comments=True))]


@pytest.mark.slow  # the longest test: `pytest -m slow` runs it, and `.ci/run` runs that too
@pytest.mark.timeout(1500)  # four detectors' detections and four runs; 600 s is the suite's limit
def test_readme_learned_detection_commands_run(
    smoke_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The block that made the README's oracle-vs-learned table, exactly as printed, on a copy
    of the smoke bake standing in for ``runs/quick/data``; the quick training and detector
    presets are shrunk to seconds (the command lines are unchanged)."""
    import dataclasses
    import json

    from cogrnav.cli import main
    from cogrnav.perception import config as perception_config
    from cogrnav.train import config as train_config

    shutil.copytree(smoke_root, tmp_path / "runs" / "quick" / "data")
    monkeypatch.chdir(tmp_path)
    tiny = dict(train_config.PRESETS["smoke"], total_frames=64, checkpoint_every=32, log_every=32,
                num_envs=2, eval_episodes=4, eval_max_steps=10)  # fmt: skip
    monkeypatch.setitem(train_config.PRESETS, "quick", tiny)
    small_detr = dataclasses.replace(
        perception_config.DETR_PRESETS[("smoke", "rt_detr")], train_bf16=False
    )
    monkeypatch.setitem(
        perception_config.DETR_PRESETS,
        ("quick", "centernet"),
        dataclasses.replace(
            perception_config.DETR_PRESETS[("smoke", "centernet")], train_bf16=False
        ),
    )
    monkeypatch.setitem(
        perception_config.DETR_PRESETS,
        ("quick", "centernet_detr"),
        dataclasses.replace(
            perception_config.DETR_PRESETS[("smoke", "centernet_detr")], train_bf16=False
        ),
    )
    monkeypatch.setitem(
        perception_config.PRESETS,
        "quick",
        dataclasses.replace(perception_config.PRESETS["quick"], detr=small_detr),
    )
    torch.set_num_threads(1)
    cmds = learned_detection_commands()
    assert [c.split()[:2] for c in cmds] == [
        ["cogrnav", "detector"], ["cogrnav", "run"], ["mkdir", "-p"], ["cp", "-r"],
        ["cogrnav", "detector"], ["cogrnav", "run"],
        ["mkdir", "-p"], ["cp", "-al"], ["rm", "-r"], ["cogrnav", "detector"],
        ["mkdir", "-p"], ["cp", "-r"], ["cogrnav", "detector"], ["cogrnav", "run"],
        ["mkdir", "-p"], ["cp", "-al"], ["rm", "-r"], ["cogrnav", "detector"],
        ["mkdir", "-p"], ["cp", "-al"], ["cogrnav", "detector"], ["cogrnav", "run"],
    ]  # fmt: skip
    for cmd in cmds:
        words = shlex.split(cmd)
        if words[0] == "mkdir":
            Path(words[2]).mkdir(parents=True)
        elif words[0] == "cp":  # -al (hard links) copies here: nothing writes into a linked file
            shutil.copytree(words[2], words[3])
        elif words[0] == "rm":
            shutil.rmtree(words[2])
        else:
            assert main(words[1:]) == 0, cmd
    oracle = json.loads(Path("runs/quick/data/dataset.json").read_text())["stages"]["detr"]
    learned = json.loads(Path("runs/quickdet/data/dataset.json").read_text())["stages"]["detr"]
    assert oracle["label"] == "oracle-detection" and learned["label"] == "detr"
    assert learned["arch"] == "rt_detr"
    assert "detections: ORACLE" in Path("runs/quick4/report/report.md").read_text()
    report = Path("runs/quickdet/report/report.md").read_text()
    assert "detections: learned rt_detr" in report
    # the export's thresholds were chosen on val by `detector train` (or, for a detector that
    # finds nothing there, the default) and the footnote says which
    assert "thresholds" in json.loads(
        Path("runs/quick/data/weights/detr/provenance.json").read_text()
    )
    assert learned["export_threshold"] in report
    dense = json.loads(Path("runs/quickcn/data/dataset.json").read_text())["stages"]["detr"]
    assert dense["label"] == "detr" and dense["arch"] == "centernet"
    assert "detections: learned centernet" in Path("runs/quickcn/report/report.md").read_text()
    # the CenterNet copy was made without the RT-DETR: the detector there is the CenterNet
    assert json.loads(Path("runs/cn15/data/weights/detr/config.json").read_text())[
        "model_type"
    ] == ("cogrnav_centernet")
    two = json.loads(Path("runs/quickcnd/data/dataset.json").read_text())["stages"]["detr"]
    assert two["label"] == "detr" and two["arch"] == "centernet_detr"
    assert (
        "detections: learned centernet_detr" in Path("runs/quickcnd/report/report.md").read_text()
    )
    assert json.loads(Path("runs/cnd/data/weights/detr/config.json").read_text())["model_type"] == (
        "cogrnav_centernet_detr"
    )
