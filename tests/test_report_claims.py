"""The report's claims: paired bootstrap differences of two rows and their verdicts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cogrnav.evaluate.metrics import summarize, write_records
from cogrnav.evaluate.report import (
    RunResult,
    build_claims,
    claims_markdown,
    model_name,
    paired_difference,
    seeds_to_resolve,
    shared_lineage,
    stratified_bootstrap,
    teacher_run,
    verdict,
)

ROOMS = ("Kitchen", "Bathroom")


def table(success: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    """room -> {episode key -> 100 * success}; episode i of a room has the same key everywhere."""
    return {
        room: {f"{room}{i}": 100.0 * v for i, v in enumerate(vs)} for room, vs in success.items()
    }


def rate(rng: np.random.Generator, p: float, n: int = 60) -> dict[str, list[float]]:
    return {room: list((rng.random(n) < p).astype(float)) for room in ROOMS}


def width(iv: tuple[float, float] | None) -> float:
    assert iv is not None
    return iv[1] - iv[0]


def test_verdict() -> None:
    assert verdict(3.0, 0.5, 6.0) == "holds"
    assert verdict(-3.0, -6.0, -0.5) == "reversed"
    assert verdict(0.2, -1.0, 1.5) == "not significant"
    assert verdict(0.0, 0.0, 0.0) == "not significant"  # an interval touching 0 is not above it
    assert verdict(5.0, None, None) == "not significant"  # no interval: nothing can be claimed
    assert verdict(float("nan"), 1.0, 2.0) == "not significant"


def test_paired_difference_holds_reversed_not_significant() -> None:
    rng = np.random.default_rng(0)
    good = [table(rate(rng, 0.8)) for _ in range(3)]
    bad = [table(rate(rng, 0.2)) for _ in range(3)]
    d = paired_difference(good, bad)
    assert d is not None and d.paired and d.episodes == 120 and d.interval is not None
    means_good = np.mean([np.mean([v for r in t.values() for v in r.values()]) for t in good])
    means_bad = np.mean([np.mean([v for r in t.values() for v in r.values()]) for t in bad])
    assert d.mean == pytest.approx(means_good - means_bad)
    assert 45 < d.mean < 75 and d.interval[0] < d.mean < d.interval[1]
    assert verdict(d.mean, *d.interval) == "holds"
    r = paired_difference(bad, good)
    assert r is not None and r.interval is not None and r.mean == pytest.approx(-d.mean)
    assert verdict(r.mean, *r.interval) == "reversed"
    # Identical rows: the same seeds on the same episodes.
    same = paired_difference(good, [dict(t) for t in good])
    assert same is not None and same.mean == 0.0 and same.interval is not None
    assert same.interval[0] < 0 < same.interval[1]  # the seeds are resampled per row
    assert verdict(same.mean, *same.interval) == "not significant"
    one = paired_difference(good[:1], good[:1])
    assert one is not None and one.interval == (0.0, 0.0)  # same runs: the difference is 0
    assert verdict(one.mean, *one.interval) == "not significant"


def test_pairing_cancels_shared_episode_noise() -> None:
    """Two rows that differ only on 10 bathroom episodes, with large episode-level noise that both
    rows share (each episode is a success for both or for neither): pairing over episodes sees
    the 5-point difference, an unpaired bootstrap drowns it in the shared noise."""
    rng = np.random.default_rng(1)
    n = 100
    kitchen = list((rng.random(n) < 0.5).astype(float))
    bath_b = (rng.random(n) < 0.5).astype(float)
    bath_a = bath_b.copy()
    bath_a[np.flatnonzero(bath_b == 0)[:10]] = 1.0  # A also succeeds on 10 episodes B fails
    a = [table({"Kitchen": kitchen, "Bathroom": list(bath_a)})]
    b = [table({"Kitchen": kitchen, "Bathroom": list(bath_b)})]
    paired = paired_difference(a, b)
    unpaired = paired_difference(a, b, paired=False)
    assert paired is not None and unpaired is not None
    assert paired.paired and not unpaired.paired and unpaired.episodes == 0
    assert paired.mean == pytest.approx(5.0) and unpaired.mean == pytest.approx(5.0)
    assert paired.interval is not None and unpaired.interval is not None
    # Each row alone is uncertain by about +-7 points; the paired difference by about +-3.
    wa = width(stratified_bootstrap([{k: list(v.values()) for k, v in a[0].items()}]))
    wb = width(stratified_bootstrap([{k: list(v.values()) for k, v in b[0].items()}]))
    assert width(paired.interval) < 0.6 * min(wa, wb)
    assert width(paired.interval) < 0.5 * width(unpaired.interval)
    assert width(unpaired.interval) > max(wa, wb)  # independent rows: the noise adds up
    assert verdict(paired.mean, *paired.interval) == "holds"
    assert verdict(unpaired.mean, *unpaired.interval) == "not significant"
    # Only the differing episodes move the paired difference: it never leaves [0, 10] points.
    assert paired.interval[0] >= 0.0 and paired.interval[1] <= 10.0


def test_pairing_uses_shared_episodes_and_falls_back() -> None:
    a = [table({"Kitchen": [1.0] * 10})]
    b = [{"Kitchen": {f"Kitchen{i}": 0.0 for i in range(5, 15)}}]  # half the episodes shared
    d = paired_difference(a, b)
    assert d is not None and d.paired and d.episodes == 5 and d.mean == pytest.approx(100.0)
    disjoint = [{"Kitchen": {f"x{i}": 0.0 for i in range(10)}}]
    d2 = paired_difference(a, disjoint)
    assert d2 is not None and not d2.paired and d2.mean == pytest.approx(100.0)
    # Seeds without episodes: only seeds are resampled; one seed each leaves no interval.
    d3 = paired_difference([60.0, 70.0], [40.0, 50.0])
    assert d3 is not None and not d3.paired and d3.mean == pytest.approx(20.0)
    assert d3.interval == (pytest.approx(10.0), pytest.approx(30.0))
    d4 = paired_difference([60.0], [40.0])
    assert d4 is not None and d4.interval is None and d4.mean == pytest.approx(20.0)
    assert paired_difference([], [40.0]) is None


def test_seed_pairs_cancel_a_shared_teacher() -> None:
    """Two rows whose seed i share a teacher: seed-level quality (here 20 / 50 / 80 % SR) moves
    both rows together. Resampling the seeds independently sees that spread as noise; resampling
    them as pairs leaves only the +10 points each student adds over its partner."""
    rng = np.random.default_rng(3)
    a, b = [], []
    for p in (0.2, 0.5, 0.8):
        base = rate(rng, p, n=100)
        b.append(table(base))
        a.append(table({room: [1.0 if i % 10 == 0 else v for i, v in enumerate(vs)]
                        for room, vs in base.items()}))  # fmt: skip
    pairs = [(0, 0), (1, 1), (2, 2)]
    indep = paired_difference(a, b)
    paired = paired_difference(a, b, seed_pairs=pairs)
    assert indep is not None and paired is not None and paired.seed_paired
    assert not indep.seed_paired and paired.mean == pytest.approx(indep.mean)
    assert 0 < paired.mean < 10
    assert width(paired.interval) < 0.25 * width(indep.interval)
    assert verdict(paired.mean, *paired.interval) == "holds"
    assert verdict(indep.mean, *indep.interval) == "not significant"
    # Shuffled partners are still pairs (the order of the runs does not matter)...
    assert paired_difference(a, b[::-1], seed_pairs=[(0, 2), (1, 1), (2, 0)]) == paired
    # ...but pairs that miss a seed, or repeat one, are not used.
    for bad in ([(0, 0), (1, 1)], [(0, 0), (1, 1), (1, 2)], []):
        d = paired_difference(a, b, seed_pairs=bad)
        assert d is not None and not d.seed_paired and d.interval == indep.interval


def test_shared_lineage_pairs_students_and_teachers(tmp_path: Path) -> None:
    def r(name: str, variant: str, pr: bool, teacher: Path | None) -> RunResult:
        x = run(tmp_path, variant, pr, 0, 0.5)
        x.path = (tmp_path / name).resolve()
        x.teacher_run = teacher
        return x

    t = [tmp_path / f"pr_s{i}" / "stage1" for i in range(3)]
    assert teacher_run(t[0] / "checkpoints" / "ckpt_000000000100.pt") == t[0].resolve()
    assert teacher_run(t[0]) == t[0].resolve() and teacher_run(None) is None
    teachers = [r(f"pr_s{i}/stage1", "gal_tvd", False, None) for i in range(3)]
    main = [r(f"pr_s{i}/stage2", "cogr_tvd", True, t[i].resolve()) for i in range(3)]
    shuffled = [r(f"pr_shuffled_s{i}/stage2", "cogr_tvd", True, t[i].resolve()) for i in (2, 0, 1)]
    assert shared_lineage(main, shuffled) == [(0, 1), (1, 2), (2, 0)]
    assert shared_lineage(main, teachers) == [(0, 0), (1, 1), (2, 2)]
    plain = [r(f"cogr_tvd_s{i}", "cogr_tvd", False, None) for i in range(3)]
    assert shared_lineage(main, plain) is None  # independent runs: nothing is shared
    assert shared_lineage(main, shuffled[:2]) is None  # every seed needs its partner


# -- claims from scored runs ---------------------------------------------------------------------


def records(success: list[float]) -> list[dict[str, Any]]:
    """One test record per value, the same episode ids for every run (the fixed list)."""
    out = []
    for i, s in enumerate(success):
        room = ROOMS[i % 2]
        out.append({"id": i, "scene": f"{room}1", "room_type": room, "target": "Mug",
                    "start": f"v{i}", "success": bool(s), "length": 6, "optimal_length": 5,
                    "spl": 0.8 * s})  # fmt: skip
    return out


def run(
    tmp: Path, variant: str, pr: bool, seed: int, p: float, prior: str = "gpt",
    source: str = "llm", base: str | None = None, noise: int = 0,
) -> RunResult:  # fmt: skip
    rng = np.random.default_rng(1000 * seed + noise)
    recs = records(list((rng.random(120) < p).astype(float)))
    name = f"{variant}{pr}{prior}{seed}".replace(" ", "_").replace(":", "")
    path = write_records(tmp / f"{name}.jsonl", recs)
    cs = variant.startswith("cogr")
    # Like real runs: a PR teacher (gal_tvd) records the prior its run was given, unused.
    return RunResult(
        path=tmp / name, family="ithor", model=model_name(variant, pr), variant=variant, pr=pr,
        prior=prior, seed=seed, data=tmp / "data", test=summarize(recs),
        test_file=path, best_checkpoint="c", prior_source=source if cs else "",
        prior_base=base,
    )  # fmt: skip


def scored_runs(tmp: Path) -> list[RunResult]:
    out = []
    for s in (0, 1, 2):
        out += [
            run(tmp, "baseline", False, s, 0.15, noise=1),
            run(tmp, "cogr", False, s, 0.75, noise=2),
            run(tmp, "cogr_tvd", False, s, 0.75, noise=2),  # the very same successes as COGR
            run(tmp, "gal_tvd", False, s, 0.9, noise=3),
            run(tmp, "cogr_tvd", True, s, 0.45, noise=4),
            run(tmp, "cogr_tvd", True, s, 0.1, prior="shuffled gpt (seed 0)", source="shuffled",
                base="gpt", noise=5),
            run(tmp, "cogr_tvd", True, s, 0.1, prior="uniform", source="uniform", noise=6),
        ]  # fmt: skip
    return out


def test_claims_from_runs(tmp_path: Path) -> None:
    claims = build_claims(scored_runs(tmp_path))
    got = {c["claim"]: c for c in claims}
    assert list(got) == [
        "COGR > Baseline (Table I row 2)",
        "COGR+TVD > COGR",
        "COGR+TVD+PR > COGR+TVD (Table II)",
        "COGR+TVD+PR > GAL+TVD teacher (Table II)",
        "real prior > shuffled prior (Table III, COGR+TVD+PR)",
        "real prior > zero (uniform) prior (Table III, COGR+TVD+PR)",
    ]
    assert {k: c["verdict"] for k, c in got.items()} == {
        "COGR > Baseline (Table I row 2)": "holds",
        "COGR+TVD > COGR": "not significant",
        "COGR+TVD+PR > COGR+TVD (Table II)": "reversed",
        "COGR+TVD+PR > GAL+TVD teacher (Table II)": "reversed",
        "real prior > shuffled prior (Table III, COGR+TVD+PR)": "holds",
        "real prior > zero (uniform) prior (Table III, COGR+TVD+PR)": "holds",
    }
    same = got["COGR+TVD > COGR"]
    assert same["difference"] == 0.0 and same["lo"] < 0 < same["hi"] and same["paired"]
    c = got["COGR > Baseline (Table I row 2)"]
    assert c["difference"] == pytest.approx(c["a"]["sr_all"] - c["b"]["sr_all"])
    assert c["a"]["seeds"] == 3 and c["episodes"] == 120 and c["family"] == "ithor"
    t = got["COGR+TVD+PR > GAL+TVD teacher (Table II)"]
    assert t["a"]["prior"] == "gpt" and t["b"]["prior"] is None  # the teacher used no prior
    assert got["COGR > Baseline (Table I row 2)"]["b"]["prior"] is None
    sh = got["real prior > shuffled prior (Table III, COGR+TVD+PR)"]
    assert sh["a"]["prior"] == "gpt" and sh["b"]["prior"] == "shuffled gpt (seed 0)"
    md = claims_markdown(claims)
    line = next(ln for ln in md.splitlines() if "COGR > Baseline" in ln)
    assert line.startswith("- AI2-Thor: COGR > Baseline (Table I row 2): +")
    assert f"[{c['lo']:+.2f}, {c['hi']:+.2f}]: **holds**" in line
    assert "paired over 120 episodes" in line
    assert len([ln for ln in md.splitlines() if ln.startswith("- ")]) == 6
    # Decided claims carry no projection; the zero-difference one cannot be projected either.
    assert all(c["seeds_to_resolve"] is None for c in claims)
    assert "seeds per row would decide it" not in md


def test_seeds_to_resolve_projects_a_not_significant_claim() -> None:
    # The second machine's COGR > Baseline: +1.27 [-2.07, +4.33] with 3 seeds: the half width
    # 3.20 must shrink 2.52x, i.e. 6.35x the seeds.
    assert seeds_to_resolve(1.27, -2.07, 4.33, 3) == 20
    assert seeds_to_resolve(-1.0, -2.1, 0.1, 3) == 4  # a near miss still needs one more seed
    assert seeds_to_resolve(3.6, 1.9, 5.3, 3) is None  # holds
    assert seeds_to_resolve(-5.6, -9.07, -2.07, 3) is None  # reversed
    assert seeds_to_resolve(0.0, -1.0, 1.0, 3) is None
    assert seeds_to_resolve(1.0, None, None, 3) is None
    c = {
        "claim": "COGR > Baseline (Table I row 2)", "family": "ithor", "difference": 1.27,
        "lo": -2.07, "hi": 4.33, "verdict": "not significant", "paired": True, "episodes": 1000,
        "seed_paired": False, "seeds_to_resolve": 20,
        "a": {"model": "COGR", "prior": "gpt", "seeds": 3, "sr_all": 76.33},
        "b": {"model": "Baseline", "prior": None, "seeds": 3, "sr_all": 75.07},
    }  # fmt: skip
    assert "about 20 seeds per row would decide it" in claims_markdown([c])


def test_claims_pair_seeds_that_share_teachers(tmp_path: Path) -> None:
    runs = scored_runs(tmp_path)
    teachers = {r.seed: r.path.resolve() for r in runs if r.model == "GAL+TVD"}
    for r in runs:
        if r.pr:
            r.teacher_run = teachers[r.seed]
    got = {c["claim"]: c for c in build_claims(runs)}
    for name in ("COGR+TVD+PR > GAL+TVD teacher (Table II)",
                 "real prior > shuffled prior (Table III, COGR+TVD+PR)",
                 "real prior > zero (uniform) prior (Table III, COGR+TVD+PR)"):  # fmt: skip
        assert got[name]["seed_paired"], name
    assert not got["COGR+TVD+PR > COGR+TVD (Table II)"]["seed_paired"]
    assert not got["COGR > Baseline (Table I row 2)"]["seed_paired"]
    md = claims_markdown(list(got.values()))
    line = next(ln for ln in md.splitlines() if "GAL+TVD teacher" in ln)
    assert "and over seeds (the rows share teachers)" in line


def test_claims_need_both_rows(tmp_path: Path) -> None:
    only = [run(tmp_path, "baseline", False, 0, 0.3), run(tmp_path, "cogr", False, 0, 0.6)]
    claims = build_claims(only)
    assert [c["claim"] for c in claims] == ["COGR > Baseline (Table I row 2)"]
    assert "No paper claim can be tested" in claims_markdown([])
    # Runs scored on different datasets are not paired by episode id.
    other = run(tmp_path, "cogr", False, 1, 0.6)
    other.data = tmp_path / "other-data"
    (c,) = build_claims([only[0], other])
    assert not c["paired"] and "not paired" in claims_markdown([c])


def test_write_report_has_claims(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import cogrnav.evaluate.report as report

    results = {}
    for r in scored_runs(tmp_path):
        d = tmp_path / "runs" / r.path.name
        d.mkdir(parents=True)
        (d / "run.json").write_text(json.dumps({"status": "done"}))
        (d / "config.json").write_text("{}")
        r.path = d
        results[d] = r
    monkeypatch.setattr(report, "load_run", lambda p, cfg: results[Path(p)])
    cfg = report.ReportConfig(
        runs=[tmp_path / "runs"], out=tmp_path / "rep", random=False, oracle=False, curves=False,
        trajectories=0, score_missing=False,
    )  # fmt: skip
    out = report.write_report(cfg)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "### Claims (test SR ALL)" in md
    assert md.index("### Claims") > md.index("Table III") and md.index("### Claims") < md.index(
        "### Per room type"
    )
    assert "real prior > zero (uniform) prior (Table III, COGR+TVD+PR)" in md
    stored = json.loads((tmp_path / "rep" / "report.json").read_text())["claims"]
    assert stored == json.loads(json.dumps(out["claims"])) and len(stored) == 6
    assert {"claim", "family", "difference", "lo", "hi", "verdict", "a", "b"} <= stored[0].keys()
