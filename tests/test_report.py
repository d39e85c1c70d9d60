"""Report tables from hand-made run results: rows, seeds, 95 % intervals, CSV; figure helpers."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cogrnav.evaluate.figures import learning_curves, replay_path, smooth
from cogrnav.evaluate.report import RunResult, build_tables, mean_ci, model_name, prior_label


def summary(sr: float, spl: float, sr5: float, spl5: float) -> dict[str, Any]:
    blk = {"all": {"n": 10, "sr": sr, "spl": spl}, "l5": {"n": 4, "sr": sr5, "spl": spl5}}
    return {"overall": blk, "by_room": {"Kitchen": blk}}


def result(
    model_variant: str, pr: bool, seed: int, sr: float, family: str = "ithor", prior: str = "gpt"
) -> RunResult:
    return RunResult(
        path=Path(f"runs/{model_variant}{pr}{seed}"), family=family, model=model_name(model_variant, pr),
        variant=model_variant, pr=pr, prior=prior if model_variant.startswith("cogr") else "-", seed=seed,
        data=Path("d"), test=summary(sr, sr / 2, sr / 4, sr / 8), test_file=None, best_checkpoint="c",
    )  # fmt: skip


def test_mean_ci_hand_computed() -> None:
    m, ci = mean_ci([50.0, 60.0, 70.0])
    assert m == pytest.approx(60.0)
    # sd = 10, t_{0.975, 2} = 4.302653
    assert ci == pytest.approx(4.302653 * 10 / math.sqrt(3), rel=1e-5)
    assert mean_ci([42.0]) == (42.0, None)
    assert math.isnan(mean_ci([])[0])


def test_names_and_prior_labels() -> None:
    assert (
        model_name("cogr_tvd", True) == "COGR+TVD+PR"
        and model_name("baseline", False) == "Baseline"
    )
    assert (
        prior_label({"prior": {"source": "llm", "model": "gpt-4o-mini", "label": "x"}})
        == "gpt-4o-mini"
    )
    assert prior_label({"prior": {"source": "none"}}) == "-"
    assert prior_label({"prior": {"source": "embedding", "model": "minilm"}}) == "embedding: minilm"
    assert prior_label({"prior": {"source": "scenes", "label": "visual"}}) == "visual"


def test_tables_rows_seeds_and_csv() -> None:
    results = [
        result("baseline", False, 0, 0.40),
        result("cogr_tvd", True, 0, 0.50),
        result("cogr_tvd", True, 1, 0.60),
        result("cogr_tvd", True, 2, 0.70),
        result("cogr_tvd", True, 0, 0.30, prior="llama"),
        result("gal_tvd", False, 0, 0.45),
        result("cogr_tvd", True, 0, 0.20, family="robothor"),
    ]
    random = {"ithor": summary(0.03, 0.01, 0.0, 0.0)}
    t1, t2, t3, t4 = build_tables(results, random, ci="t")
    assert "(prior: llama)" in build_tables(results, random, prior="llama")[0].title
    md = t1.markdown()
    lines = {
        ln.split("|")[1].strip(): ln
        for ln in md.splitlines()
        if ln.startswith("| ") and ln[2].isdigit()
    }
    assert "40.00/10.00" in lines["1"] and lines["1"].count("-/-") == 2  # no RoboThor baseline
    # row 4 pools the 3 seeds of the main prior (gpt, the most used), never the llama run
    ci = 4.302653 * float(np.std([50, 60, 70], ddof=1)) / math.sqrt(3)
    assert f"60.00±{ci:.2f}/" in lines["4"] and "(prior: gpt)" in md
    assert "20.00/5.00" in lines["4"]  # RoboThor: one seed, no interval
    assert "AI2-Thor SR↑(%) ALL/L≥5" in md and "RoboThor SPL↑(%) ALL/L≥5" in md
    # Table III: one row per prior; gpt has 3 seeds
    rows3 = [ln for ln in t3.markdown().splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [r.split("|")[2].strip() for r in rows3] == ["gpt", "llama"]
    assert "60.00±" in rows3[0] and rows3[0].split("|")[6].strip() == "3"
    # Table IV starts with Random, ends with ours
    t4_rows = [r[1][0] for r in t4.rows]
    assert t4_rows[0] == "Random" and t4_rows[-1] == "Ours (COGR+TVD+PR)"
    oracle = {"ithor": summary(1.0, 1.0, 1.0, 1.0)}
    t4o = build_tables(results, random, ci="t", oracle=oracle)[3]
    assert [r[1][0] for r in t4o.rows][-1] == "Shortest-path oracle (ceiling)"
    line = next(ln for ln in t4o.markdown().splitlines() if "Shortest-path oracle" in ln)
    assert "100.00/100.00" in line
    csv_lines = t2.csv().splitlines()
    assert csv_lines[0].split(",")[:6] == ["table", "id", "model", "family", "seeds", "sr_all"]
    gal = next(ln for ln in csv_lines if ",GAL+TVD," in ln).split(",")
    assert gal[4] == "1" and float(gal[5]) == pytest.approx(45.0) and gal[6] == ""  # no CI


def test_replay_path_and_curves(tmp_path: Path) -> None:
    keys = ["a", "b", "c"]
    trans = np.array([[1, 0, 0, 0, 0], [2, 1, 1, 1, 1], [2, 2, 2, 2, 2]])  # MoveAhead a->b->c
    assert replay_path(trans, {k: i for i, k in enumerate(keys)}, keys, "a", [0, 1, 0, 0, 5, 0]) == [
        "a", "b", "b", "c", "c",
    ]  # fmt: skip
    with pytest.raises(KeyError, match="not in the scene"):
        replay_path(trans, {"a": 0}, keys, "z", [0])
    assert smooth([1.0, float("nan"), 3.0], 2).tolist() == [1.0, 1.0, 3.0]
    rows = [{"frames": f, "sr": f / 1000, "spl": f / 2000} for f in range(0, 1000, 100)]
    p = learning_curves([("a", rows), ("b", rows[:3])], tmp_path / "c.png", title="t")
    assert p.read_bytes()[:4] == b"\x89PNG"


def test_stratified_bootstrap() -> None:
    from cogrnav.evaluate.report import stratified_bootstrap

    # One seed whose episodes are all successes: nothing varies, the interval is that point.
    assert stratified_bootstrap([{"Kitchen": [100.0] * 20}]) == (100.0, 100.0)
    assert stratified_bootstrap([55.0]) is None  # one seed, no episodes: no interval
    # Half successes in 200 episodes: the interval brackets 50 and is about +-7 wide.
    lo, hi = stratified_bootstrap([{"Kitchen": [0.0, 100.0] * 50, "Bathroom": [100.0, 0.0] * 50}])
    assert 40 < lo < 50 < hi < 60 and 8 < hi - lo < 20
    # Stratified: room types keep their counts, so a room-type difference adds no variance.
    lo2, hi2 = stratified_bootstrap([{"Kitchen": [0.0] * 100, "Bathroom": [100.0] * 100}])
    assert lo2 == hi2 == 50.0
    # Seeds are resampled too: two seeds far apart give a wide interval around their mean.
    lo3, hi3 = stratified_bootstrap([{"K": [20.0] * 50}, {"K": [80.0] * 50}])
    assert lo3 == 20.0 and hi3 == 80.0


def test_bootstrap_cells_and_note() -> None:
    results = [result("cogr_tvd", True, 0, 0.50), result("cogr_tvd", True, 1, 0.70)]
    t1 = build_tables(results, {})[0]
    md = t1.markdown()
    row4 = next(ln for ln in md.splitlines() if ln.startswith("| 4 "))
    assert "60.00 [50.00, 70.00]" in row4 and "±" not in row4
    assert "stratified bootstrap" in md
    t1t = build_tables(results, {}, ci="t")[0]
    assert "t-interval" in t1t.markdown() and "±" in t1t.markdown()
    head, *rows = t1.csv().splitlines()
    assert head.split(",")[-8:][:2] == ["sr_all_boot_lo", "sr_all_boot_hi"]
    assert [float(x) for x in rows[0].split(",")[-8:-6]] == [50.0, 70.0]
