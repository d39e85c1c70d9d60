"""The shuffled prior (rows deranged across targets): the permutation, the file, the CLI, `cogrnav
run`'s prior building and the report's label."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cogrnav.categories import ITHOR
from cogrnav.commonsense.prior import (
    Prior,
    PriorError,
    load_prior,
    save_prior,
    shuffled_prior,
    uniform_prior,
)

BASE_PROV = {
    "source": "embedding",
    "label": "WEAK STAND-IN: test similarity",
    "stand_in": True,
    "model": "test-minilm",
    "family": "ithor",
}


def _base(t: int = 22, c: int = 22, seed: int = 0, **prov: object) -> Prior:
    rng = np.random.default_rng(seed)
    m = np.round(rng.uniform(-1, 1, (t, c)), 6).astype(np.float32)  # distinct rows
    return Prior(list(ITHOR.targets[:t]), list(ITHOR.categories[:c]), m, {**BASE_PROV, **prov})


@pytest.mark.parametrize("t", [2, 3, 5, 22])
def test_rows_are_deranged_for_every_seed(t: int) -> None:
    base = _base(t, 6)
    perms = set()
    for seed in range(25):
        sh = shuffled_prior(base, seed)
        perm = sh.provenance["permutation"]
        assert sorted(perm) == list(range(t))  # a permutation ...
        assert all(perm[i] != i for i in range(t))  # ... with no fixed point
        # row i of the result is row perm[i] of the base; no target keeps its own row
        np.testing.assert_array_equal(sh.matrix, base.matrix[perm])
        for i in range(t):
            assert not np.array_equal(sh.matrix[i], base.matrix[i])
        assert sh.targets == base.targets and sh.categories == base.categories
        perms.add(tuple(perm))
    again = shuffled_prior(base, 7).provenance["permutation"]
    assert again == shuffled_prior(base, 7).provenance["permutation"]  # seeded
    if t == 2:
        assert perms == {(1, 0)}  # the only derangement of two rows
    else:
        assert len(perms) > 1  # the seed matters


def test_values_preserved_per_column() -> None:
    base = _base(22, 22, seed=3)
    sh = shuffled_prior(base, 11)
    for j in range(base.matrix.shape[1]):
        np.testing.assert_array_equal(np.sort(sh.matrix[:, j]), np.sort(base.matrix[:, j]))
    assert not np.array_equal(sh.matrix, base.matrix)
    assert sh.provenance["rows_changed"] == 22


def test_provenance() -> None:
    base = _base(5, 5)
    sh = shuffled_prior(base, 4)
    p = sh.provenance
    assert p["source"] == "shuffled" and p["seed"] == 4 and p["family"] == "ithor"
    assert p["label"] == (
        "shuffled rows of WEAK STAND-IN: test similarity (seed 4; same values, wrong "
        "target-object relations)"
    )
    assert p["base"] == BASE_PROV and p["base"] is not base.provenance
    assert p["stand_in"] is True and p["created"]
    sh2 = shuffled_prior(_base(5, 5, stand_in=False), 4)
    assert sh2.provenance["stand_in"] is False
    with pytest.raises(PriorError, match="at least 2"):
        shuffled_prior(_base(1, 5))
    # An all-zero base: shuffling changes nothing, and the provenance says so.
    zero = shuffled_prior(uniform_prior(list(ITHOR.targets), list(ITHOR.categories)))
    assert zero.provenance["rows_changed"] == 0 and zero.provenance["stand_in"] is False


def test_save_load_round_trip(tmp_path: Path) -> None:
    sh = shuffled_prior(_base(), 2)
    save_prior(sh, tmp_path / "s.json")
    back = load_prior(tmp_path / "s.json")
    assert back.targets == sh.targets and back.categories == sh.categories
    np.testing.assert_allclose(back.matrix, sh.matrix, atol=1e-6)
    assert back.provenance == json.loads(json.dumps(sh.provenance))
    assert back.label.startswith("shuffled rows of ")
    np.testing.assert_allclose(back.aligned(ITHOR), sh.aligned(ITHOR), atol=1e-6)


def test_cli_build(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cogrnav.commonsense.cli import main

    base = _base()
    save_prior(base, tmp_path / "base.json")
    out = tmp_path / "sh.json"
    args = ["build", "--source", "shuffled", "--base", str(tmp_path / "base.json")]
    assert main([*args, "--shuffle-seed", "3", "--out", str(out), "--quiet"]) == 0
    got = load_prior(out)
    want = shuffled_prior(load_prior(tmp_path / "base.json"), 3)
    assert got.provenance["permutation"] == want.provenance["permutation"]
    np.testing.assert_allclose(got.matrix, want.matrix, atol=1e-6)
    assert got.provenance["base_file"] == str(tmp_path / "base.json")
    assert got.provenance["family"] == "ithor" and got.provenance["source"] == "shuffled"
    # the default seed is 0 and `build` is the default subcommand
    assert main(args[1:] + ["--out", str(tmp_path / "s0.json"), "--quiet"]) == 0
    assert load_prior(tmp_path / "s0.json").provenance["seed"] == 0
    capsys.readouterr()
    assert main(["--source", "shuffled", "--out", str(tmp_path / "x.json")]) == 1
    err = capsys.readouterr().err
    assert "--source shuffled needs --base FILE" in err and not (tmp_path / "x.json").exists()
    assert main(["--source", "uniform", "--base", str(tmp_path / "base.json"),
                 "--out", str(tmp_path / "u.json")]) == 1  # fmt: skip
    assert "--base only applies to --source shuffled" in capsys.readouterr().err


def test_pipeline_builds_and_rebuilds_the_shuffled_prior(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import cogrnav.commonsense.cli as ccli
    from cogrnav.cli import setup_logging
    from cogrnav.fingerprint import file_sha256
    from cogrnav.pipeline import build_prior, prior_inputs_path

    real = ccli.main
    calls: list[list[str]] = []

    def counting(args: list[str]) -> int:
        calls.append(args)
        return real(args)

    monkeypatch.setattr(ccli, "main", counting)
    priors = tmp_path / "priors"
    priors.mkdir()
    base_file = priors / "embedding_ithor.json"
    save_prior(_base(), base_file)
    p = build_prior("shuffled", "ithor", priors, tmp_path / "no-data", quiet=True, base=base_file)
    assert p == priors / "shuffled_ithor.json" and len(calls) == 1
    assert p.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"  # its heatmap, like the others
    rec = json.loads(prior_inputs_path(p).read_text())
    assert rec["source"] == "shuffled" and rec["base_sha256"] == file_sha256(base_file)
    got = load_prior(p)
    assert got.provenance["source"] == "shuffled" and got.provenance["base"] == BASE_PROV
    np.testing.assert_allclose(
        got.matrix, shuffled_prior(load_prior(base_file), 0).matrix, atol=1e-6
    )
    # Same base content: reused, not rebuilt.
    assert build_prior("shuffled", "ithor", priors, tmp_path, quiet=True, base=base_file) == p
    assert len(calls) == 1
    # New base content: rebuilt from it, with a line naming what changed.
    save_prior(_base(seed=5), base_file)
    setup_logging()
    capsys.readouterr()
    build_prior("shuffled", "ithor", priors, tmp_path, quiet=True, base=base_file)
    assert len(calls) == 2 and "base_sha256" in capsys.readouterr().err
    np.testing.assert_allclose(
        load_prior(p).matrix, shuffled_prior(load_prior(base_file), 0).matrix, atol=1e-6
    )
    # A shuffled prior without a record of its base is rebuilt (its name does not state it).
    prior_inputs_path(p).unlink()
    build_prior("shuffled", "ithor", priors, tmp_path, quiet=True, base=base_file)
    assert len(calls) == 3 and prior_inputs_path(p).is_file()
    with pytest.raises(SystemExit, match="main prior file"):
        build_prior("shuffled", "ithor", priors, tmp_path, base=tmp_path / "missing.json")


def test_run_config_accepts_shuffled_extra_prior() -> None:
    from cogrnav.errors import UsageError
    from cogrnav.pipeline import RunConfig

    RunConfig(extra_priors=["shuffled", "uniform"]).validate()
    with pytest.raises(UsageError, match="--extra-priors bogus"):
        RunConfig(extra_priors=["shuffled", "bogus"]).validate()


def test_report_labels_a_shuffled_run_in_table3() -> None:
    from cogrnav.evaluate.report import RunResult, build_tables, prior_label

    sh = shuffled_prior(_base(), 0)
    label = prior_label({"prior": {**sh.provenance, "file": "priors/shuffled_ithor.json"}})
    assert label == "shuffled embedding: test-minilm (seed 0)"
    assert prior_label({"prior": BASE_PROV}) == "embedding: test-minilm"
    blk = {"all": {"n": 10, "sr": 0.5, "spl": 0.2}, "l5": {"n": 4, "sr": 0.4, "spl": 0.1}}
    results = [
        RunResult(
            path=Path(f"runs/{p}"),
            family="ithor",
            model="COGR+TVD+PR",
            variant="cogr_tvd",
            pr=True,
            prior=p,
            seed=0,
            data=Path("d"),
            test={"overall": blk, "by_room": {}},
            test_file=None,
            best_checkpoint="c",
        )  # fmt: skip
        for p in ("embedding: test-minilm", label)
    ]
    t3 = build_tables(results, {})[2].markdown()
    rows = [ln.split("|")[2].strip() for ln in t3.splitlines() if ln.startswith("| ")][1:]
    assert rows == ["embedding: test-minilm", "shuffled embedding: test-minilm (seed 0)"]
