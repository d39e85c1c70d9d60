"""``cogrnav report``: runs -> the paper's Tables I-IV (Markdown + CSV), learning curves, trajectories.

Every run folder knows what it is (``run.json``: variant, PR teacher, prior provenance, seed,
family) and how it scored (``eval/summary.json`` from :mod:`cogrnav.evaluate.select`; runs
without one are scored first unless ``--no-score-missing``). Runs that differ only by seed are
one table row: the cell is the mean over seeds with a 95 % interval, by default a stratified
bootstrap over seeds and episodes (``--ci t``: the t-interval over seeds); both are in the CSV.
Runs that did not finish (killed, interrupted, diverged, still running) are left out, each with a
printed line. Every table and figure names the run's training aids (:mod:`cogrnav.train.aids`).

    cogrnav report runs/ --out report/
    cogrnav report runs/baseline runs/cogr runs/pr --out report/ --trajectories 4

report.md and report.json also carry one verdict per paper claim the runs can test (``Claims``:
test SR ALL of row A minus row B, the 95 % bootstrap interval of that difference paired over the
shared test episodes, and over seeds where the rows share PR teachers, and holds / reversed /
not significant; :func:`build_claims`).

Writes ``OUT/report.md`` (all tables, claims, figure links), ``OUT/table{1,2,3,4}.{md,csv}``,
``OUT/per_room.md``, ``OUT/report.json``, ``OUT/curves_{family}.png`` and
``OUT/trajectories_{family}.png``.

Table rows (model names): Baseline (Table I row 1), COGR, COGR+TVD, COGR+TVD+PR (= "Ours"),
GAL+TVD (the commonsense-free PR teacher, Table II row 1); Table III has one row per prior file
(its provenance label, e.g. the LLM) and model; Table IV adds the Random agent.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import tyro

log = logging.getLogger(__name__)
FAMILY_TITLES = {"ithor": "AI2-Thor", "robothor": "RoboThor"}
METRICS = (("sr", "all"), ("sr", "l5"), ("spl", "all"), ("spl", "l5"))


@dataclass
class ReportConfig:
    """Which runs to tabulate and where to write the report."""

    runs: tyro.conf.Positional[list[Path]] = field(default_factory=lambda: [Path("runs")])
    """Run folders, or folders searched recursively for runs (a run has run.json + config.json)."""
    out: Path = Path("report")
    """Output folder."""
    score_missing: bool = True
    """Score runs without eval/summary.json first (val selection, then test), as cogrnav eval
    select would."""
    random: bool = True
    """Add the Random agent row (Table IV), evaluated on each family's test episodes."""
    random_seed: int = 0
    """Seed of the Random agent."""
    oracle: bool = True
    """Add the shortest-path oracle row (Table IV): the ceiling of the same test episodes."""
    trajectories: int = 4
    """Test episodes of the best full model per family drawn as Fig. 5/6 (0: none)."""
    prior: str | None = None
    """Prior label whose COGR runs fill Tables I, II and IV (default: the most used one)."""
    curves: bool = True
    """Write learning curves (SR / SPL vs frames) from metrics.jsonl."""
    device: str = "cpu"
    """Device for scoring missing runs."""
    threads: int | None = None
    """torch intra-op threads while scoring (None: torch default)."""
    progress: bool = False
    """Show evaluation progress bars (stderr; off by default, ``--no-progress`` keeps them off)."""
    quiet: bool = False
    """Print only the report, warnings and errors: no progress bars."""
    decode: Literal["greedy", "sample"] | None = None
    """Score the checkpoints with this decoding instead of each run's own (``eval_decode`` in its
    config.json; ``greedy`` for runs from before the option): ``sample`` re-selects every run
    with actions drawn from pi(.|s) (SAVN's evaluation), kept apart from the greedy records."""
    ci: Literal["bootstrap", "t"] = "bootstrap"
    """Interval shown in the Markdown tables: ``bootstrap`` = 95 % percentile interval of a
    stratified bootstrap (seeds resampled, then each seed's test episodes resampled within room
    types; 2000 draws); ``t`` = mean ± 95 % t-interval half-width over seeds (needs >= 2 seeds).
    The CSV has both."""


@dataclass
class RunResult:
    """One scored run."""

    path: Path
    family: str
    model: str
    variant: str
    pr: bool
    prior: str
    seed: int
    data: Path
    test: dict[str, Any]  # metrics.summarize of the selected checkpoint on test
    test_file: Path | None
    best_checkpoint: str
    aids: dict[str, Any] = field(default_factory=dict)  # run.json "aids" (cogrnav.train.aids)
    prior_source: str = ""  # provenance "source" of the prior file ("" for none)
    prior_base: str | None = None  # shuffled prior: the label of the prior it was made from
    test_also: dict[str, Any] | None = None  # the same checkpoint on test, other decoding
    teacher_run: Path | None = None  # PR student: the run folder of its teacher's checkpoint


def model_name(variant: str, pr: bool) -> str:
    """The paper's row name of a variant (+PR when trained with a teacher)."""
    base = {
        "baseline": "Baseline",
        "gal_concat": "GAL+concat",
        "cogr": "COGR",
        "cogr_tvd": "COGR+TVD",
        "gal_tvd": "GAL+TVD",
    }.get(variant, variant)
    return base + ("+PR" if pr else "")


def prior_label(run_info: dict[str, Any]) -> str:
    p = run_info.get("prior") or {}
    if not isinstance(p, dict) or p.get("source") in (None, "none"):
        return "-"
    src = str(p.get("source"))
    if src == "shuffled":
        # Rows of another prior permuted across targets: named by that prior (and the seed).
        base = p.get("base")
        seed = p.get("seed")
        return f"shuffled {prior_label({'prior': base}) if isinstance(base, dict) else '?'}" + (
            f" (seed {seed})" if seed is not None else ""
        )
    if p.get("model"):
        # An LLM prior is named by its model (Table III); other sources say what they are.
        return str(p["model"]) if src == "llm" else f"{src}: {p['model']}"
    return str(p.get("label") or src)


def find_runs(paths: Sequence[Path]) -> list[Path]:
    """Run folders under ``paths`` (a run folder has run.json and config.json)."""
    found: list[Path] = []
    for p in paths:
        p = Path(p)
        if (p / "run.json").is_file() and (p / "config.json").is_file():
            found.append(p)
            continue
        for rj in sorted(p.rglob("run.json")):
            if (rj.parent / "config.json").is_file():
                found.append(rj.parent)
    return sorted(dict.fromkeys(found))


def unfinished_reason(info: dict[str, Any]) -> str | None:
    """None for a run whose run.json says ``done``; otherwise why it is not in the tables."""
    status = info.get("status")
    if status == "done":
        return None
    if status == "running":
        pid = info.get("pid")
        alive = False
        if isinstance(pid, int) and info.get("system", {}).get("hostname") in (None, _host()):
            try:
                import os

                os.kill(pid, 0)
                alive = True
            except (OSError, ValueError):
                alive = False
        return "still running" if alive else "killed (run.json says running, no process)"
    return str(status) if status else "no status in run.json"


def _host() -> str:
    import platform

    return platform.node()


def load_run(run: Path, cfg: ReportConfig) -> RunResult | None:
    """Read (scoring first if needed) one run; None when it has no checkpoint."""
    from cogrnav.evaluate.select import SelectConfig, select, stale_summary, summary_file
    from cogrnav.train.aids import aids_of_run
    from cogrnav.train.config import TrainConfig

    info = json.loads((run / "run.json").read_text())
    tcfg = TrainConfig.load(run / "config.json")
    decode = cfg.decode or tcfg.eval_decode
    summary_path = summary_file(run, decode)  # sampled apart: a greedy one stays valid beside it
    stale: list[str] = []
    if summary_path.is_file() and cfg.score_missing and (run / "checkpoints").is_dir():
        # Reuse a selection only while the checkpoints and the evaluation cap are unchanged.
        stale = stale_summary(run, tcfg.eval_episodes, tcfg.eval_max_steps, decode)
        if stale:
            log.warning(
                f"re-selecting {run}: eval/{summary_path.name} is stale ({'; '.join(stale)})"
            )
        elif tcfg.eval_also_decode not in ("none", decode) and "test_also" not in json.loads(
            summary_path.read_text()
        ):
            stale = [f"no {tcfg.eval_also_decode} scoring of the selected checkpoint yet"]
    if not summary_path.is_file() or stale:
        if not cfg.score_missing or not (run / "checkpoints").is_dir():
            return None
        select(
            SelectConfig(
                run=run, episodes=tcfg.eval_episodes, max_steps=tcfg.eval_max_steps, device=cfg.device,
                progress=cfg.progress, threads=cfg.threads, decode=decode,
                also_decode=tcfg.eval_also_decode,
            )
        )  # fmt: skip
    summary = json.loads(summary_path.read_text())
    pr = bool(info.get("pr", tcfg.teacher is not None))
    prov = info.get("prior") if isinstance(info.get("prior"), dict) else {}
    base = prov.get("base") if prov.get("source") == "shuffled" else None
    return RunResult(
        path=run,
        family=str(info.get("family", "?")),
        model=model_name(tcfg.variant, pr),
        variant=tcfg.variant,
        pr=pr,
        prior=prior_label(info),
        seed=int(info.get("seed", tcfg.seed)),
        data=Path(summary.get("data", tcfg.data)),
        test=summary["test"],
        test_file=run / summary["test_file"] if summary.get("test_file") else None,
        best_checkpoint=str(summary.get("best_checkpoint", "")),
        aids={**aids_of_run(run), "eval_decode": str(summary.get("decode", "greedy"))},
        test_also=summary.get("test_also"),
        prior_source=str(prov.get("source") or ""),
        prior_base=prior_label({"prior": base}) if isinstance(base, dict) else None,
        teacher_run=teacher_run(tcfg.teacher),
    )


def teacher_run(teacher: Path | str | None) -> Path | None:
    """The run folder a PR teacher came from: a checkpoint file's ``RUN/checkpoints/..`` parent,
    or the folder itself (resolved, so two students of one teacher name the same folder)."""
    if teacher is None:
        return None
    p = Path(teacher).expanduser().resolve()
    if p.suffix == ".pt":
        p = p.parent
        if p.name == "checkpoints":
            p = p.parent
    return p


def mean_ci(xs: Sequence[float]) -> tuple[float, float | None]:
    """Mean and the half-width of its 95 % t-interval (None for a single value)."""
    vals = [x for x in xs if x == x]
    if not vals:
        return math.nan, None
    m = sum(vals) / len(vals)
    if len(vals) < 2:
        return m, None
    from scipy import stats

    sd = math.sqrt(sum((x - m) ** 2 for x in vals) / (len(vals) - 1))
    return m, float(stats.t.ppf(0.975, len(vals) - 1)) * sd / math.sqrt(len(vals))


def metric(summary: dict[str, Any], name: str, subset: str) -> float:
    return float(summary["overall"][subset][name])


BOOTSTRAP_DRAWS = 2000


def _episode_value(r: dict[str, Any], name: str, subset: str) -> float | None:
    """One record's ``success`` (sr) or ``spl``; None when it is not in the subset (ALL / L>=5)."""
    from cogrnav.evaluate.metrics import L5, episode_spl

    if subset == "l5" and int(r["optimal_length"]) < L5:
        return None
    if name == "sr":
        return float(bool(r["success"]))
    if "spl" in r:
        return float(r["spl"])
    return episode_spl(bool(r["success"]), int(r["optimal_length"]), int(r["length"]))


def _episode_values(
    records: Sequence[dict[str, Any]], name: str, subset: str
) -> dict[str, list[float]]:
    """room type -> per-episode values (``success`` or ``spl``) of the subset (ALL / L>=5)."""
    out: dict[str, list[float]] = {}
    for r in records:
        v = _episode_value(r, name, subset)
        if v is not None:
            out.setdefault(str(r.get("room_type", "?")), []).append(v)
    return out


def _episode_key(r: dict[str, Any]) -> str:
    """What names an episode of the fixed list: its id, else (scene, target, start)."""
    if "id" in r:
        return f"id:{r['id']}"
    return f"{r.get('scene')}/{r.get('target')}/{r.get('start')}"


def _episode_table(
    records: Sequence[dict[str, Any]], name: str, subset: str
) -> dict[str, dict[str, float]] | None:
    """room type -> {episode key -> value}, as :func:`_episode_values` but keyed by episode, for
    pairing two runs over the same episodes; None when a key repeats (episodes not identifiable)."""
    out: dict[str, dict[str, float]] = {}
    for r in records:
        v = _episode_value(r, name, subset)
        if v is None:
            continue
        room = out.setdefault(str(r.get("room_type", "?")), {})
        key = _episode_key(r)
        if key in room:
            return None
        room[key] = v
    return out


def stratified_bootstrap(
    per_seed: Sequence[dict[str, list[float]] | float],
    draws: int = BOOTSTRAP_DRAWS,
    seed: int = 0,
) -> tuple[float, float] | None:
    """95 % percentile interval of the mean over seeds of each seed's mean metric.

    Two-stage, stratified (rliable-style): each draw resamples the seeds with replacement, and
    within each drawn seed resamples its episodes with replacement inside each room type (so
    every draw keeps the room-type counts). ``per_seed`` holds, per seed, ``room -> values`` or,
    when its episodes are not available, the seed's mean (then only seeds are resampled). Returns
    None when nothing can vary (one seed without episodes).
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    drawn = _bootstrap_draws(per_seed, draws, rng)
    if drawn is None or not drawn[1]:
        return None
    stat = drawn[0][np.isfinite(drawn[0])]
    if stat.size == 0:
        return None
    lo, hi = np.percentile(stat, [2.5, 97.5])
    return float(lo), float(hi)


def _bootstrap_draws(
    per_seed: Sequence[dict[str, list[float]] | float], draws: int, rng: Any
) -> tuple[Any, bool] | None:
    """The draws of :func:`stratified_bootstrap` (``(draws,)`` array, NaN where no seed drawn
    has episodes) and whether anything varies; None without seeds."""
    import numpy as np

    k = len(per_seed)
    if k == 0:
        return None
    means = np.empty((draws, k))  # (B, seeds): each seed's bootstrapped mean
    varies = k > 1
    for j, item in enumerate(per_seed):
        if isinstance(item, dict):
            groups = [np.asarray(v, dtype=float) for v in item.values() if len(v)]
            n = sum(len(g) for g in groups)
            if n == 0:
                means[:, j] = np.nan
                continue
            total = np.zeros(draws)
            for g in groups:
                idx = rng.integers(0, len(g), size=(draws, len(g)))
                total += g[idx].sum(axis=1)
            means[:, j] = total / n
            varies = varies or n > 1
        else:
            means[:, j] = float(item)
    if not varies:  # one seed with at most one episode: every draw is that seed's mean
        return means[:, 0].copy(), False
    pick = rng.integers(0, k, size=(draws, k))  # resample the seeds
    return np.nanmean(np.take_along_axis(means, pick, axis=1), axis=1), True


@dataclass
class Difference:
    """mean(A) - mean(B) of two table rows (in the values' unit) and its 95 % bootstrap interval."""

    mean: float
    interval: tuple[float, float] | None  # None when nothing can vary
    paired: bool  # episodes resampled jointly for both rows (same fixed test episode list)
    episodes: int  # episodes the two rows were paired over (0 when unpaired)
    seed_paired: bool = False  # seeds resampled jointly as pairs (rows that share a teacher)
    draws: Any = field(default=None, compare=False, repr=False)  # (draws,) bootstrap values


EpisodeTable = dict[str, dict[str, float]]  # room type -> {episode key -> value}


def paired_difference(
    a_per_seed: Sequence[EpisodeTable | float],
    b_per_seed: Sequence[EpisodeTable | float],
    draws: int = BOOTSTRAP_DRAWS,
    seed: int = 0,
    paired: bool = True,
    seed_pairs: Sequence[tuple[int, int]] | None = None,
) -> Difference | None:
    """mean(A) - mean(B) of two rows scored on the same fixed test episodes, with the 95 %
    percentile interval of a stratified bootstrap paired over episodes.

    Each item of ``a_per_seed`` / ``b_per_seed`` is one seed (one training run): room type ->
    {episode key -> value} (:func:`_episode_table`), or the seed's mean when its episodes are not
    available. A row's mean is the mean over its seeds of each seed's mean over episodes. Each
    draw resamples the seeds of each row independently (the seeds of different rows are different
    training runs) and, within each room type, resamples the episode keys once and applies the
    same resampled keys to every seed of both rows, so episode difficulty that both rows share
    cancels from the difference. Pairing uses the episodes all seeds of both rows have; with
    ``paired=False``, or when a seed has no episodes or no episode is shared, each row is
    resampled on its own as in :func:`stratified_bootstrap`. None when a row has no seeds or no
    values.

    ``seed_pairs`` (``(index in A, index in B)``, each seed of both rows exactly once) marks rows
    whose seeds are not independent: e.g. two PR students distilled from the same teacher run,
    or a student and that teacher. A draw then resamples the *pairs* (the same draw picks seed i
    of A and its partner of B), so the variation the pair shares (the teacher) cancels from the
    difference as the episodes' does. Only used with paired episodes.
    """
    import numpy as np

    if not a_per_seed or not b_per_seed:
        return None
    rng = np.random.default_rng(seed)
    items = [*a_per_seed, *b_per_seed]
    common: dict[str, list[str]] = {}
    if paired and all(isinstance(x, dict) for x in items):
        tables = [x for x in items if isinstance(x, dict)]
        for room in sorted({room for t in tables for room in t}):
            shared = set.intersection(*(set(t.get(room, {})) for t in tables))
            if shared:
                common[room] = sorted(shared)
    if common:
        ka, kb = len(a_per_seed), len(b_per_seed)
        n = sum(len(keys) for keys in common.values())
        sums = np.zeros((draws, ka + kb))  # (B, seeds of A then B): resampled episode sums
        point = np.zeros(ka + kb)
        for room, keys in common.items():
            vals = np.array([[t[room][k] for k in keys] for t in items if isinstance(t, dict)])
            m = len(keys)
            idx = rng.integers(0, m, size=(draws, m))  # one resample of the room's episodes
            flat = (idx + m * np.arange(draws)[:, None]).ravel()
            counts = np.bincount(flat, minlength=draws * m).reshape(draws, m)
            sums += counts @ vals.T  # the same resampled episodes for every seed of A and B
            point += vals.sum(axis=1)
        seed_means = sums / n
        pairs = _valid_pairs(seed_pairs, ka, kb)
        if pairs is not None:
            ia = np.array([i for i, _ in pairs])
            ib = np.array([ka + j for _, j in pairs])
            pick = rng.integers(0, len(pairs), size=(draws, len(pairs)))  # resample the pairs
            diff = (seed_means[:, ia][np.arange(draws)[:, None], pick]).mean(axis=1) - (
                seed_means[:, ib][np.arange(draws)[:, None], pick]
            ).mean(axis=1)
        else:
            pa = rng.integers(0, ka, size=(draws, ka))  # each row's seeds resampled on their own
            pb = rng.integers(0, kb, size=(draws, kb))
            diff = np.take_along_axis(seed_means[:, :ka], pa, axis=1).mean(
                axis=1
            ) - np.take_along_axis(seed_means[:, ka:], pb, axis=1).mean(axis=1)
        point /= n
        mean = float(point[:ka].mean() - point[ka:].mean())
        varies = n > 1 or ka > 1 or kb > 1
        lo, hi = np.percentile(diff, [2.5, 97.5])
        return Difference(
            mean, (float(lo), float(hi)) if varies else None, True, n, pairs is not None, diff
        )

    def flat_row(row: Sequence[EpisodeTable | float]) -> list[dict[str, list[float]] | float]:
        return [
            {room: list(v.values()) for room, v in x.items()} if isinstance(x, dict) else x
            for x in row
        ]

    def seed_mean(x: dict[str, list[float]] | float) -> float:
        if not isinstance(x, dict):
            return float(x)
        vs = [v for g in x.values() for v in g]
        return sum(vs) / len(vs) if vs else math.nan

    a, b = flat_row(a_per_seed), flat_row(b_per_seed)
    ma = [v for v in map(seed_mean, a) if v == v]
    mb = [v for v in map(seed_mean, b) if v == v]
    if not ma or not mb:
        return None
    mean = sum(ma) / len(ma) - sum(mb) / len(mb)
    da, db = _bootstrap_draws(a, draws, rng), _bootstrap_draws(b, draws, rng)
    if da is None or db is None or not (da[1] or db[1]):
        return Difference(mean, None, False, 0)
    d = da[0] - db[0]
    d = d[np.isfinite(d)]
    if d.size == 0:
        return Difference(mean, None, False, 0)
    lo, hi = np.percentile(d, [2.5, 97.5])
    return Difference(mean, (float(lo), float(hi)), False, 0, draws=d)


def _valid_pairs(
    pairs: Sequence[tuple[int, int]] | None, ka: int, kb: int
) -> list[tuple[int, int]] | None:
    """``pairs`` when they match every seed of A and of B exactly once, else None."""
    if not pairs or ka != kb or len(pairs) != ka:
        return None
    if sorted(i for i, _ in pairs) != list(range(ka)) or sorted(j for _, j in pairs) != list(
        range(kb)
    ):
        return None
    return list(pairs)


Verdict = Literal["holds", "reversed", "not significant"]


def verdict(diff_mean: float, lo: float | None, hi: float | None) -> Verdict:
    """A claim "A > B" from the 95 % interval [lo, hi] of mean(A) - mean(B): ``holds`` when the
    interval lies above 0, ``reversed`` when below 0, otherwise (or without an interval)
    ``not significant``."""
    if diff_mean != diff_mean or lo is None or hi is None:
        return "not significant"
    if lo > 0:
        return "holds"
    if hi < 0:
        return "reversed"
    return "not significant"


def seeds_to_resolve(
    diff_mean: float, lo: float | None, hi: float | None, seeds: int
) -> int | None:
    """Seeds per row at which a not-significant claim's interval would just exclude 0, if the
    observed difference were the true one and the interval narrowed as ``1/sqrt(seeds)``.

    A projection for planning, not a test: the bootstrap interval narrows that way only while
    the seeds' spread dominates it (the fixed episode list's share does not shrink with seeds),
    and the difference itself moves as seeds are added. ``None`` for a decided claim, a zero
    difference or a claim without an interval.
    """
    if lo is None or hi is None or diff_mean != diff_mean or seeds < 1:
        return None
    if lo > 0 or hi < 0 or diff_mean == 0:
        return None
    half = (hi - lo) / 2.0
    return max(seeds + 1, math.ceil(seeds * (half / abs(diff_mean)) ** 2))


_RECORDS: dict[Path, list[dict[str, Any]]] = {}


def _records(r: RunResult) -> list[dict[str, Any]] | None:
    from cogrnav.evaluate.metrics import read_records

    if r.test_file is None or not Path(r.test_file).is_file():
        return None
    if r.test_file not in _RECORDS:
        _RECORDS[r.test_file] = read_records(r.test_file)
    return _RECORDS[r.test_file]


CI_NOTES = {
    "bootstrap": "[a, b] is the 95 % stratified bootstrap interval (seeds resampled, then each "
    "seed's test episodes resampled within room types; 2000 draws)",
    "t": "± is the 95 % t-interval half-width over seeds when there are ≥ 2 seeds",
}


@dataclass
class Cell:
    """Aggregated metrics of one (row, family) over seeds."""

    n: int
    values: dict[str, tuple[float, float | None]]  # "sr_all" -> (mean, t-interval half-width) in %
    boot: dict[str, tuple[float, float] | None] = field(
        default_factory=dict
    )  # "sr_all" -> (lo, hi)

    def text(self, name: str, ci: str = "t") -> str:
        def one(subset: str) -> str:
            m, half = self.values[f"{name}_{subset}"]
            if m != m:
                return "-"
            if ci == "bootstrap":
                b = self.boot.get(f"{name}_{subset}")
                return f"{m:.2f}" + (f" [{b[0]:.2f}, {b[1]:.2f}]" if b is not None else "")
            return f"{m:.2f}" + (f"±{half:.2f}" if half is not None else "")

        return f"{one('all')}/{one('l5')}"


def aggregate(results: Sequence[RunResult]) -> Cell:
    vals = {}
    boot: dict[str, tuple[float, float] | None] = {}
    for name, subset in METRICS:
        key = f"{name}_{subset}"
        vals[key] = mean_ci([100.0 * metric(r.test, name, subset) for r in results])
        per_seed: list[dict[str, list[float]] | float] = []
        for r in results:
            recs = _records(r)
            if recs is not None:
                per_seed.append(
                    {
                        k: [100.0 * v for v in vs]
                        for k, vs in _episode_values(recs, name, subset).items()
                    }
                )
            else:
                per_seed.append(100.0 * metric(r.test, name, subset))
        boot[key] = stratified_bootstrap(per_seed)
    return Cell(len(results), vals, boot)


@dataclass
class Table:
    """A paper table: ``rows`` of (id, label columns, {family: Cell or None})."""

    key: str
    title: str
    label_headers: list[str]
    rows: list[tuple[str, list[str], dict[str, Cell | None]]]
    ci: str = "bootstrap"
    footnote: str = ""  # the training aids of the runs in the table

    def families(self) -> list[str]:
        fams: list[str] = []
        for _, _, cells in self.rows:
            for f, c in cells.items():
                if c is not None and f not in fams:
                    fams.append(f)
        return sorted(
            fams, key=lambda f: list(FAMILY_TITLES).index(f) if f in FAMILY_TITLES else 99
        )

    def markdown(self) -> str:
        fams = self.families()
        head = ["ID", *self.label_headers]
        for f in fams:
            t = FAMILY_TITLES.get(f, f)
            head += [f"{t} SR↑(%) ALL/L≥5", f"{t} SPL↑(%) ALL/L≥5", f"{t} seeds"]
        lines = [f"### {self.title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for rid, labels, cells in self.rows:
            row = [rid, *labels]
            for f in fams:
                c = cells.get(f)
                row += (
                    [c.text("sr", self.ci), c.text("spl", self.ci), str(c.n)]
                    if c
                    else ["-/-", "-/-", "0"]
                )
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
        lines.append(
            "Mean over the seeds that produced numbers (unfinished runs are left out); "
            + CI_NOTES.get(self.ci, self.ci)
            + "."
        )
        if self.footnote:
            lines += ["", self.footnote]
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf)
        cols = [f"{n}_{s}" for n, s in METRICS]
        w.writerow(["table", "id", *[h.lower() for h in self.label_headers], "family", "seeds"]
                   + [x for c in cols for x in (c, c + "_ci95")]
                   + [x for c in cols for x in (c + "_boot_lo", c + "_boot_hi")])  # fmt: skip
        for rid, labels, cells in self.rows:
            for f, c in cells.items():
                if c is None:
                    continue
                vals: list[Any] = []
                for col in cols:
                    m, ci = c.values[col]
                    vals += [f"{m:.4f}" if m == m else "", "" if ci is None else f"{ci:.4f}"]
                for col in cols:
                    b = c.boot.get(col)
                    vals += ["", ""] if b is None else [f"{b[0]:.4f}", f"{b[1]:.4f}"]
                w.writerow([self.key, rid, *labels, f, c.n, *vals])
        return buf.getvalue()


def _cells(
    results: Sequence[RunResult], families: Sequence[str], **match: Any
) -> dict[str, Cell | None]:
    out: dict[str, Cell | None] = {}
    for f in families:
        rs = [
            r
            for r in results
            if r.family == f and all(getattr(r, k) == v for k, v in match.items())
        ]
        out[f] = aggregate(rs) if rs else None
    return out


def primary_prior(results: Sequence[RunResult]) -> str | None:
    """The prior label most COGR runs use (ties: alphabetical); None without COGR runs."""
    counts: dict[str, int] = {}
    for r in results:
        if r.variant in ("cogr", "cogr_tvd"):
            counts[r.prior] = counts.get(r.prior, 0) + 1
    if not counts:
        return None
    return sorted(counts, key=lambda k: (-counts[k], k))[0]


def _footnote(results: Sequence[RunResult]) -> str:
    from cogrnav.train.aids import aids_footnote

    return aids_footnote([r.aids for r in results if r.aids])


def build_tables(
    results: Sequence[RunResult],
    random: dict[str, dict[str, Any]],
    prior: str | None = None,
    ci: str = "bootstrap",
    oracle: dict[str, dict[str, Any]] | None = None,
) -> list[Table]:
    """Tables I-IV from the scored runs (``random`` / ``oracle``: family -> the Random agent's /
    the shortest-path oracle's test summary; the oracle row closes Table IV as the ceiling).

    Tables I, II and IV use the COGR runs of one prior (``prior``, default
    :func:`primary_prior`), so different LLMs are never pooled; Table III has them all.
    """
    all_results = list(results)
    main_prior = prior if prior is not None else primary_prior(all_results)
    results = [
        r for r in all_results if r.variant not in ("cogr", "cogr_tvd") or r.prior == main_prior
    ]
    fams = sorted({r.family for r in all_results} | set(random))
    yes = "✓"
    note = f" (prior: {main_prior})" if main_prior else ""
    t1 = Table("table1", "Table I: ablation of the components" + note, ["COGR", "TVD", "PR"], [
        ("1", ["", "", ""], _cells(results, fams, model="Baseline")),
        ("2", [yes, "", ""], _cells(results, fams, model="COGR")),
        ("3", [yes, yes, ""], _cells(results, fams, model="COGR+TVD")),
        ("4", [yes, yes, yes], _cells(results, fams, model="COGR+TVD+PR")),
    ])  # fmt: skip
    t2 = Table("table2", "Table II: commonsense-free, commonsense-guided and PR models" + note, ["Model"], [
        ("1", ["GAL+TVD"], _cells(results, fams, model="GAL+TVD")),
        ("2", ["COGR+TVD"], _cells(results, fams, model="COGR+TVD")),
        ("3", ["COGR+TVD+PR"], _cells(results, fams, model="COGR+TVD+PR")),
    ])  # fmt: skip
    cs = [r for r in all_results if r.variant in ("cogr", "cogr_tvd")]
    order = ["COGR+TVD+PR", "COGR+TVD", "COGR+PR", "COGR"]
    keys = sorted(
        {(r.prior, r.model) for r in cs},
        key=lambda k: (order.index(k[1]) if k[1] in order else 9, k[0]),
    )
    t3 = Table("table3", "Table III: one row per prior (LLM) file", ["Prior", "Model"], [
        (str(i + 1), [p, m], _cells(all_results, fams, prior=p, model=m)) for i, (p, m) in enumerate(keys)
    ])  # fmt: skip
    rows4: list[tuple[str, list[str], dict[str, Cell | None]]] = []
    if random:
        rows4.append(
            (
                "I",
                ["Random"],
                {f: (aggregate_summary(random[f]) if f in random else None) for f in fams},
            )
        )
    for m in ("Baseline", "COGR", "GAL+TVD", "COGR+TVD", "COGR+PR", "COGR+TVD+PR"):
        cells = _cells(results, fams, model=m)
        if any(c is not None for c in cells.values()):
            rows4.append(("I", [m if m != "COGR+TVD+PR" else "Ours (COGR+TVD+PR)"], cells))
    for m in ("GAL+concat", "GAL+concat+PR"):  # not a paper row: the pre-issue-11 baseline
        cells = _cells(results, fams, model=m)
        if any(c is not None for c in cells.values()):
            rows4.append(("I", [m], cells))
    if oracle:
        rows4.append(
            (
                "I",
                ["Shortest-path oracle (ceiling)"],
                {f: (aggregate_summary(oracle[f]) if f in oracle else None) for f in fams},
            )
        )
    t4 = Table("table4", "Table IV: the agents we have" + note, ["Method"], rows4)
    for t, rs in ((t1, results), (t2, results), (t3, cs), (t4, results)):
        t.ci = ci
        t.footnote = _footnote(rs)
    return [t1, t2, t3, t4]


# The paper's claims that a report tests: (claim, row A's model, row B's model), all on the runs
# of the main prior (as Tables I and II); Table III's prior claims are added by build_claims.
CLAIMS = (
    ("COGR > Baseline (Table I row 2)", "COGR", "Baseline"),
    ("COGR+TVD > COGR", "COGR+TVD", "COGR"),
    ("COGR+TVD+PR > COGR+TVD (Table II)", "COGR+TVD+PR", "COGR+TVD"),
    ("COGR+TVD+PR > GAL+TVD teacher (Table II)", "COGR+TVD+PR", "GAL+TVD"),
)
ABLATION_PRIORS = ("shuffled", "uniform", "none")  # prior sources that carry no real relations


def _claim_inputs(rows: Sequence[RunResult]) -> list[EpisodeTable | float]:
    """Per seed: room -> {episode -> 100 * success} of the test records, else the test SR."""
    out: list[EpisodeTable | float] = []
    for r in rows:
        recs = _records(r)
        tab = _episode_table(recs, "sr", "all") if recs is not None else None
        if tab:
            out.append({room: {k: 100.0 * v for k, v in d.items()} for room, d in tab.items()})
        else:
            out.append(100.0 * metric(r.test, "sr", "all"))
    return out


def _claim(
    text: str, family: str, a: Sequence[RunResult], b: Sequence[RunResult]
) -> dict[str, Any] | None:
    if not a or not b:
        return None
    # Episode ids name episodes of one dataset's fixed list: pair only runs scored on one dataset.
    same_data = len({Path(r.data).expanduser().resolve() for r in [*a, *b]}) == 1
    d = paired_difference(
        _claim_inputs(a), _claim_inputs(b), paired=same_data, seed_pairs=shared_lineage(a, b)
    )
    if d is None:
        return None
    lo, hi = d.interval if d.interval is not None else (None, None)

    def row(rs: Sequence[RunResult]) -> dict[str, Any]:
        m, _ = mean_ci([100.0 * metric(r.test, "sr", "all") for r in rs])
        from cogrnav.models.config import ModelConfig

        # A commonsense-free row (baseline, GAL+TVD) used no prior, whatever its run recorded.
        uses = ModelConfig.preset(rs[0].variant).uses_commonsense
        prior = rs[0].prior if uses else None
        return {"model": rs[0].model, "prior": prior, "seeds": len(rs), "sr_all": m}

    return {
        "claim": text, "family": family, "metric": "sr_all", "a": row(a), "b": row(b),
        "difference": d.mean, "lo": lo, "hi": hi, "paired": d.paired, "episodes": d.episodes,
        "seed_paired": d.seed_paired,
        "verdict": verdict(d.mean, lo, hi),
        "seeds_to_resolve": seeds_to_resolve(d.mean, lo, hi, min(len(a), len(b))),
    }  # fmt: skip


def shared_lineage(a: Sequence[RunResult], b: Sequence[RunResult]) -> list[tuple[int, int]] | None:
    """Seed pairs ``(i, j)`` of rows whose runs are not independent: run i of A and run j of B
    share a PR teacher run, or one is the other's teacher. None unless every run of both rows
    has exactly one partner (the prior ablation's students of the main row's teachers, or the
    students against the teacher row)."""

    def roots(r: RunResult) -> set[Path]:
        out = {r.path.expanduser().resolve()}
        if r.teacher_run is not None:
            out.add(r.teacher_run)
        return out

    ra, rb = [roots(r) for r in a], [roots(r) for r in b]
    # Own paths alone are never shared between two different runs, so a link is a teacher.
    pairs = [(i, j) for i, x in enumerate(ra) for j, y in enumerate(rb) if x & y]
    if len(pairs) != len(a) or len(a) != len(b):
        return None
    if len({i for i, _ in pairs}) != len(a) or len({j for _, j in pairs}) != len(b):
        return None
    return pairs


def build_claims(results: Sequence[RunResult], prior: str | None = None) -> list[dict[str, Any]]:
    """One verdict per paper claim the runs can test, per family, on test SR (ALL).

    Tables I and II's claims (:data:`CLAIMS`) compare the rows of the main prior (``prior``,
    default :func:`primary_prior`, as :func:`build_tables`); with Table III rows, "real prior >
    shuffled prior" compares each shuffled prior's COGR+TVD+PR row with that of the prior it was
    shuffled from (the main prior when that has no row) and "real prior > zero (uniform) prior"
    the main prior's with the uniform prior's. Each claim is row A minus row B in points with its
    95 % paired bootstrap interval (:func:`paired_difference`) and :func:`verdict`. A claim one
    of whose rows has no runs is left out.
    """
    all_results = list(results)
    main_prior = prior if prior is not None else primary_prior(all_results)
    main = [
        r for r in all_results if r.variant not in ("cogr", "cogr_tvd") or r.prior == main_prior
    ]
    out: list[dict[str, Any]] = []
    for fam in sorted(
        {r.family for r in all_results},
        key=lambda f: (list(FAMILY_TITLES).index(f) if f in FAMILY_TITLES else 99, f),
    ):
        for text, ma, mb in CLAIMS:
            c = _claim(
                text,
                fam,
                [r for r in main if r.family == fam and r.model == ma],
                [r for r in main if r.family == fam and r.model == mb],
            )
            if c is not None:
                out.append(c)
        pr = [r for r in all_results if r.family == fam and r.model == "COGR+TVD+PR"]
        by_prior: dict[str, list[RunResult]] = {}
        for r in pr:
            by_prior.setdefault(r.prior, []).append(r)
        real = by_prior.get(main_prior or "", [])
        if not real or any(r.prior_source in ABLATION_PRIORS for r in real):
            continue
        for label, rs in sorted(by_prior.items()):
            src = rs[0].prior_source
            if src == "shuffled":
                base = rs[0].prior_base
                a = by_prior.get(base, real) if base and base != label else real
                what = "real prior > shuffled prior"
            elif src == "uniform":
                a, what = real, "real prior > zero (uniform) prior"
            else:
                continue
            if any(r.prior_source in ABLATION_PRIORS for r in a):
                a = real
            c = _claim(f"{what} (Table III, COGR+TVD+PR)", fam, a, rs)
            if c is not None:
                out.append(c)
    return out


def claims_markdown(claims: Sequence[dict[str, Any]]) -> str:
    """The report's "Claims" section: one line per claim (difference, interval, verdict)."""
    lines = ["### Claims (test SR ALL)", ""]
    if not claims:
        lines.append(
            "No paper claim can be tested from these runs (each needs both of its rows, with "
            "finished runs, in one family)."
        )
        return "\n".join(lines) + "\n"
    lines += [
        "Row A − row B of the test SR (ALL) in points, its 95 % interval and the verdict: holds "
        "(interval above 0), reversed (below 0), not significant (contains 0). Interval: "
        "stratified bootstrap, each row's seeds resampled on their own and, within room types, "
        "the test episodes resampled once per draw for both rows (paired over the shared fixed "
        "episode list). Rows whose runs share PR teachers (a student and its teacher, or students "
        "of one teacher) resample their seeds as pairs instead, so the teacher's share of the "
        f"variation cancels too ({BOOTSTRAP_DRAWS} draws).",
        "",
    ]
    for c in claims:
        a, b = c["a"], c["b"]
        iv = "no interval" if c["lo"] is None else f"[{c['lo']:+.2f}, {c['hi']:+.2f}]"
        rows = "; ".join(
            f"{x['model']}"
            + (f" [{x['prior']}]" if x["prior"] not in ("-", None) else "")
            + f" {x['sr_all']:.2f}, {x['seeds']} seed(s)"
            for x in (a, b)
        )
        how = f"paired over {c['episodes']} episodes" if c["paired"] else "not paired"
        if c.get("seed_paired"):
            how += " and over seeds (the rows share teachers)"
        more = c.get("seeds_to_resolve")
        proj = (
            f"; at this difference and spread about {more} seeds per row would decide it "
            "(a projection: the interval narrowing as 1/sqrt(seeds))"
            if more
            else ""
        )
        lines.append(
            f"- {FAMILY_TITLES.get(c['family'], c['family'])}: {c['claim']}: "
            f"{c['difference']:+.2f} points {iv}: **{c['verdict']}** ({rows}; {how}{proj})"
        )
    return "\n".join(lines) + "\n"


def aggregate_summary(summary: dict[str, Any]) -> Cell:
    vals: dict[str, tuple[float, float | None]] = {
        f"{n}_{s}": (100.0 * metric(summary, n, s), None) for n, s in METRICS
    }
    return Cell(1, vals)


def per_room_markdown(results: Sequence[RunResult]) -> str:
    """SR / SPL per room type and overall, per model and family (mean over seeds)."""
    from cogrnav.evaluate.metrics import format_pct

    lines = ["### Per room type (test split, selected checkpoints; mean over seeds)", ""]
    groups: dict[tuple[str, str, str], list[RunResult]] = {}
    for r in results:
        groups.setdefault((r.family, r.model, r.prior), []).append(r)
    for (fam, model, prior), rs in sorted(groups.items()):
        lines += [
            f"**{FAMILY_TITLES.get(fam, fam)} - {model}** (prior {prior}, {len(rs)} seed(s))",
            "",
        ]
        lines += ["| room type | SR ALL | SR L≥5 | SPL ALL | SPL L≥5 |", "|---|---|---|---|---|"]
        rooms = list(dict.fromkeys(room for r in rs for room in r.test["by_room"]))
        for room in [*rooms, "overall"]:
            cells = []
            for name, subset in METRICS:
                xs = []
                for r in rs:
                    blk = r.test["overall"] if room == "overall" else r.test["by_room"].get(room)
                    if blk is not None:
                        xs.append(float(blk[subset][name]))
                cells.append(format_pct(sum(xs) / len(xs)) if xs else "-")
            lines.append(f"| {room} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines) + "\n"


def decoding_markdown(results: Sequence[RunResult]) -> str:
    """The selected checkpoints on test under the other decoding (``eval_also_decode``), beside
    the decoding of the tables; empty when no run has one. Mean over seeds, in percent."""
    from cogrnav.evaluate.metrics import format_pct

    groups: dict[tuple[str, str], list[RunResult]] = {}
    for r in results:
        if r.test_also:
            groups.setdefault((FAMILY_TITLES.get(r.family, r.family), _row_label(r)), []).append(r)
    if not groups:
        return ""
    main = {str(r.aids.get("eval_decode", "greedy")) for rs in groups.values() for r in rs}
    also = {str(r.test_also["decode"]) for rs in groups.values() for r in rs if r.test_also}
    a, b = "/".join(sorted(main)), "/".join(sorted(also))
    lines = [
        f"### The same checkpoints under the other decoding ({a} in the tables, {b} here)",
        "",
        "Selection used the tables' decoding only; these numbers never chose a checkpoint.",
        "",
        f"| family | model | seeds | SR ALL ({a}) | SR ALL ({b}) | SPL ALL ({a}) | SPL ALL ({b}) |",
        "|---|---|---|---|---|---|---|",
    ]

    def mean(xs: list[float]) -> str:
        return format_pct(sum(xs) / len(xs))

    for (fam, label), rs in sorted(groups.items()):
        cols = []
        for name in ("sr", "spl"):
            cols.append(mean([metric(r.test, name, "all") for r in rs]))
            cols.append(
                mean([metric(r.test_also["summary"], name, "all") for r in rs if r.test_also])
            )
        lines.append(
            f"| {fam} | {label} | {len(rs)} | {cols[0]} | {cols[1]} | {cols[2]} | {cols[3]} |"
        )
    return "\n".join(lines) + "\n"


def _row_label(r: RunResult) -> str:
    """The model, and its prior when the model uses one (commonsense-free rows ignore theirs)."""
    from cogrnav.models.config import ModelConfig

    uses = ModelConfig.preset(r.variant).uses_commonsense
    return f"{r.model} [{r.prior}]" if uses and r.prior not in ("-", "") else r.model


def _val_points(run: Path, decode: str = "greedy") -> list[tuple[int, float]]:
    """(frames, val SR) of every checkpoint the run's selection scored (eval/summary.json)."""
    from cogrnav.evaluate.select import summary_file

    try:
        d = json.loads(summary_file(run, decode).read_text())
    except (OSError, ValueError):
        return []
    out = []
    for c in d.get("checkpoints") or []:
        try:
            out.append((int(c["frames"]), float(c["val"]["overall"]["all"]["sr"])))
        except (KeyError, TypeError, ValueError):
            continue
    return out


def random_summaries(
    results: Sequence[RunResult], cfg: ReportConfig, agent: str = "random"
) -> dict[str, dict[str, Any]]:
    """Evaluate the Random agent (``agent="oracle"``: the shortest-path oracle) on each family's
    test episodes (as many as the runs used, with their episode cap)."""
    from cogrnav.evaluate.agents import OracleAgent, RandomAgent
    from cogrnav.evaluate.metrics import read_records, summarize
    from cogrnav.evaluate.runner import evaluate
    from cogrnav.evaluate.select import fixed_episodes
    from cogrnav.train.config import TrainConfig

    out: dict[str, dict[str, Any]] = {}
    for fam in sorted({r.family for r in results}):
        rs = [r for r in results if r.family == fam]
        data = rs[0].data
        n = max(
            (len(read_records(r.test_file)) for r in rs if r.test_file and r.test_file.is_file()),
            default=None,
        )
        eps = fixed_episodes(data, "test", n)
        # Same episode cap as the runs were scored with.
        max_steps = TrainConfig.load(rs[0].path / "config.json").eval_max_steps
        recs = evaluate(
            data,
            "test",
            RandomAgent(cfg.random_seed) if agent == "random" else OracleAgent(),
            episodes=eps,
            max_steps=max_steps,
            progress=cfg.progress,
        )
        out[fam] = summarize(recs)
    return out


def write_report(cfg: ReportConfig) -> dict[str, Any]:
    """Build everything; returns the report dict also written to ``OUT/report.json``."""
    from cogrnav.evaluate import figures
    from cogrnav.evaluate.metrics import read_records
    from cogrnav.train.run import read_metrics

    runs = find_runs(cfg.runs)
    if not runs:
        raise FileNotFoundError(
            f"no run folders (run.json + config.json) under {[str(p) for p in cfg.runs]}"
        )
    left_out: list[tuple[Path, str]] = []
    finished: list[Path] = []
    for p in runs:
        why = unfinished_reason(json.loads((p / "run.json").read_text()))
        if why is None:
            finished.append(p)
        else:
            left_out.append((p, why))
            log.warning(f"cogrnav report: left out {p}: {why}")
    results = []
    for p in finished:
        r = load_run(p, cfg)
        if r is None:
            left_out.append((p, "no checkpoint / no evaluation"))
            log.warning(f"cogrnav report: left out {p}: no checkpoint / no evaluation")
        else:
            results.append(r)
    if not results:
        raise FileNotFoundError(
            f"none of the {len(runs)} runs is finished with a checkpoint to report"
            + (f" (left out: {', '.join(f'{p} ({w})' for p, w in left_out)})" if left_out else "")
        )
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    random = random_summaries(results, cfg) if cfg.random else {}
    oracle = random_summaries(results, cfg, "oracle") if cfg.oracle else {}
    tables = build_tables(results, random, cfg.prior, ci=cfg.ci, oracle=oracle)
    md = [
        "# cogrnav report",
        "",
        f"{len(results)} run(s): " + ", ".join(f"`{r.path}`" for r in results),
        "",
    ]
    if left_out:
        md += ["**Left out (not finished):** "
               + "; ".join(f"`{p}` ({w})" for p, w in left_out), ""]  # fmt: skip
    for t in tables:
        (out / f"{t.key}.md").write_text(t.markdown())
        (out / f"{t.key}.csv").write_text(t.csv())
        md.append(t.markdown())
    claims = build_claims(results, cfg.prior)
    md.append(claims_markdown(claims))
    per_room = per_room_markdown(results)
    (out / "per_room.md").write_text(per_room)
    md.append(per_room)
    decoding = decoding_markdown(results)
    if decoding:
        (out / "decoding.md").write_text(decoding)
        md.append(decoding)
    figs: dict[str, str] = {}
    for fam in sorted({r.family for r in results}):
        title = FAMILY_TITLES.get(fam, fam)
        fr = [r for r in results if r.family == fam]
        if cfg.curves:
            series = [(f"{r.model} [{r.prior}] s{r.seed}", read_metrics(r.path)) for r in fr]
            p = figures.learning_curves(
                series, out / f"curves_{fam}.png", title=f"{title}: training curves",
                footnote=_footnote(fr),
            )  # fmt: skip
            figs[f"curves_{fam}"] = p.name
            vals = [
                (r.model, r.seed, _val_points(r.path, str(r.aids.get("eval_decode", "greedy"))))
                for r in fr
            ]
            if any(pts for _, _, pts in vals):
                p = figures.val_curves(
                    vals, out / f"val_curves_{fam}.png", title=f"{title}: val SR per checkpoint",
                    footnote=_footnote(fr),
                )  # fmt: skip
                figs[f"val_curves_{fam}"] = p.name
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in fr:
            groups.setdefault(_row_label(r), []).append(r.test)
        p3 = figures.room_bars(
            groups, out / f"per_room_{fam}.png", title=f"{title}: test SR per room type",
            footnote=_footnote(fr),
        )  # fmt: skip
        figs[f"per_room_{fam}"] = p3.name
        if cfg.trajectories > 0:
            pref = ["COGR+TVD+PR", "COGR+TVD", "COGR", "GAL+TVD", "Baseline"]
            best = sorted(
                fr,
                key=lambda r: (
                    pref.index(r.model) if r.model in pref else 9,
                    -metric(r.test, "sr", "all"),
                ),
            )[0]
            if best.test_file and best.test_file.is_file():
                recs = read_records(best.test_file)
                # Prefer successful, longer episodes (the paper's figures show those).
                recs.sort(
                    key=lambda r: (not r["success"], -int(r["optimal_length"]), r.get("id", 0))
                )
                chosen = recs[: cfg.trajectories]
                p2 = figures.trajectory_grid(best.data, chosen, out / f"trajectories_{fam}.png",
                                             labels=[f"{best.model}: {r['target']} ({'ok' if r['success'] else 'fail'}, {r['length']}/{r['optimal_length']})" for r in chosen],
                                             footnote=_footnote([best]))  # fmt: skip
                if p2 is not None:
                    figs[f"trajectories_{fam}"] = p2.name
    if figs:
        md += ["### Figures", ""] + [f"![{k}]({v})" for k, v in figs.items()] + [""]
    (out / "report.md").write_text("\n".join(md))
    report = {
        "runs": [
            {"path": str(r.path), "family": r.family, "model": r.model, "prior": r.prior, "seed": r.seed,
             "best_checkpoint": r.best_checkpoint, "test": r.test, "aids": r.aids,
             "test_also": r.test_also}
            for r in results
        ],
        "left_out": [{"path": str(p), "reason": w} for p, w in left_out],
        "ci": cfg.ci,
        "claims": claims,
        "random": random,
        "oracle": oracle,
        "figures": figs,
    }  # fmt: skip
    (out / "report.json").write_text(json.dumps(report, indent=1))
    return report


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(ReportConfig, args=argv, prog="cogrnav report", description=__doc__)
    from cogrnav.cli import apply_quiet

    apply_quiet(cfg)
    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)
    try:
        write_report(cfg)
    except (FileNotFoundError, ValueError) as e:
        print(f"cogrnav report: {e}", file=sys.stderr)
        return 2
    print((Path(cfg.out) / "report.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
