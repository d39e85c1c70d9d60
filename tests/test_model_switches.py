"""Every ModelConfig switch reaches the built model from `cogrnav train` (issue 11, item 1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.test_train_helpers import make_data

from cogrnav.categories import ITHOR
from cogrnav.errors import UsageError
from cogrnav.models.config import ModelConfig
from cogrnav.train.builder import build_for_family, model_config_for
from cogrnav.train.cli import parse
from cogrnav.train.config import TrainConfig, preset


def _agent(argv: list[str]):  # type: ignore[no-untyped-def]
    cfg = parse(["--data", "d", *argv])
    mcfg = model_config_for(cfg)
    prior = np.zeros((len(ITHOR.targets), len(ITHOR.categories)), np.float32)
    return cfg, build_for_family(mcfg, ITHOR, prior)


def test_model_switches_reach_the_built_model() -> None:
    on_cfg, (on, _) = _agent(["--variant", "gal_tvd"])
    cfg, (off, build) = _agent(
        ["--variant", "gal_tvd", "--model.target-detection", "False",
         "--model.state-norm", "False", "--model.learned-qk", "False", "--model.gal-layers", "3",
         "--model.tvd-heads", "8", "--model.action-embed-dim", "4", "--model.dropout", "0.1"]
    )  # fmt: skip
    assert on.cfg.target_detection and on.cfg.state_norm and on.cfg.learned_qk
    assert isinstance(on.state_norm, torch.nn.LayerNorm) and on.graph.query is not None
    assert not cfg.model.target_detection and not cfg.model.state_norm
    assert isinstance(off.state_norm, torch.nn.Identity)
    assert off.graph.query is None and off.graph.key is None  # Eq. (4) verbatim
    assert len(off.graph.layers) == 3
    assert off.fusion.tvd.attn.heads == 8 and on.fusion.tvd.attn.heads == 4
    # LSTM input: state + action embedding (+ 6 target-detection numbers only when on)
    assert off.lstm.input_size == off.cfg.state_dim + 4
    assert on.lstm.input_size == on.cfg.state_dim + 16 + 6
    assert build["model_config"]["target_detection"] is False
    assert build["model_config"]["variant"] == "gal_tvd"


def test_short_size_flags_and_presets() -> None:
    cfg, (agent, _) = _agent(["--preset", "smoke", "--hidden-dim", "24"])
    assert agent.cfg.hidden_dim == 24 and agent.cfg.state_dim == 32  # smoke preset's model
    cfg, (agent, _) = _agent(["--preset", "smoke", "--model.hidden-dim", "40"])
    assert agent.cfg.hidden_dim == 40
    with pytest.raises(UsageError, match="--variant"):
        parse(["--data", "d", "--model.variant", "cogr"])


def test_paper_preset_builds_the_paper_model(tmp_path: Path) -> None:
    p = preset("paper")
    assert p.model.glove_dim == 300 and not p.model.target_detection and not p.model.state_norm
    assert not p.model.learned_qk
    # 300-d GloVe needs a file: the error names the flag and the bundled alternative.
    with pytest.raises(UsageError, match=r"--model.glove-file glove.6B.300d.txt"):
        model_config_for(p)
    # A user-supplied 300-d GloVe text file gives the paper's 563-d node features.
    words = {w for c in ITHOR.categories for w in _words(c)}
    rng = np.random.default_rng(0)
    txt = tmp_path / "glove.6B.300d.txt"
    txt.write_text("".join(f"{w} " + " ".join(f"{v:.3f}" for v in rng.normal(size=300)) + "\n"
                           for w in sorted(words)))  # fmt: skip
    cfg = parse(["--preset", "paper", "--data", "d", "--model.glove-file", str(txt)])
    mcfg = model_config_for(cfg)
    prior = np.zeros((len(ITHOR.targets), len(ITHOR.categories)), np.float32)
    agent, build = build_for_family(mcfg, ITHOR, prior)
    assert agent.node_dim == 563 and agent.glove.shape == (len(ITHOR.categories), 300)
    assert build["glove"] == {"source": str(txt), "dim": 300, "bundled": False}
    # The same vectors as a .npy matrix with its words beside it.
    order = sorted(words)
    mat = np.stack([np.array(ln.split(" ")[1:], np.float32) for ln in txt.read_text().splitlines()])
    npy = tmp_path / "g300.npy"
    np.save(npy, mat)
    (tmp_path / "g300.words.txt").write_text("\n".join(order) + "\n")
    a2, _ = build_for_family(
        model_config_for(TrainConfig(data=Path("d"), model=ModelConfig(glove_file=str(npy)))),
        ITHOR,
        prior,
    )
    torch.testing.assert_close(a2.glove, agent.glove)
    # The bundled vectors are labelled as such.
    _, (_, build50) = _agent([])
    assert build50["glove"]["bundled"] and "not the paper's 300-d" in build50["glove"]["note"]


def _words(category: str) -> list[str]:
    from cogrnav.categories import natural_name

    return natural_name(category).split()


def test_old_stored_configs_load() -> None:
    old = {k: v for k, v in TrainConfig(data=Path("d"), variant="baseline").to_dict().items()
           if k != "model"}  # fmt: skip
    old["hidden_dim"] = 64
    cfg = TrainConfig.from_dict(old)
    assert cfg.variant == "gal_concat"  # before issue 11 the baseline was GAL + concatenation
    assert model_config_for(cfg).hidden_dim == 64 and cfg.model.variant == "gal_concat"
    new = TrainConfig(data=Path("d"), variant="baseline", model=ModelConfig(state_norm=False))
    back = TrainConfig.from_dict(json.loads(json.dumps(new.to_dict())))
    assert back == new and back.model.variant == "baseline" and not back.model.state_norm


def test_cli_switches_are_recorded_in_run_files(tmp_path: Path) -> None:
    from cogrnav.cli import main
    from cogrnav.train.checkpoint import latest_checkpoint, load_checkpoint

    root, _ = make_data(tmp_path / "data")
    out = tmp_path / "run"
    args = ["train", "--preset", "smoke", "--data", str(root), "--out", str(out),
            "--variant", "baseline", "--num-envs", "2", "--rollout", "4", "--total-frames", "8",
            "--model.target-detection", "False", "--model.state-norm", "False",
            "--no-progress", "--threads", "1"]  # fmt: skip
    assert main(args) == 0
    stored = json.loads((out / "config.json").read_text())
    assert stored["model"]["target_detection"] is False and stored["model"]["state_norm"] is False
    assert stored["model"]["variant"] == "baseline"
    info = json.loads((out / "run.json").read_text())
    assert info["model_build"]["model_config"]["target_detection"] is False
    assert info["aids"]["target_detection"] is False and info["aids"]["state_norm"] is False
    assert info["aids"]["glove"].startswith("bundled 50-d")
    ckpt = latest_checkpoint(out)
    assert ckpt is not None
    agent_cfg = load_checkpoint(ckpt)["model_build"]["model_config"]
    assert agent_cfg["state_norm"] is False and agent_cfg["variant"] == "baseline"
