"""Test SR of the same models trained on two datasets that share their test episodes: arm A
minus arm B per model, with the report's paired stratified bootstrap.

    python tools/compare_arms.py --a runs/quick1p2/runs runs/quick1p23/runs \
        --b runs/quickcn/runs runs/quickcn23/runs

For two bakes that differ in one thing only (docs/perception.md, "One pass": the same world,
detector and detections, other ResNet-18 maps), each model's rows are its runs under ``--a`` and
under ``--b``. The episodes are paired (resampled jointly) only when both datasets'
``episodes/test.jsonl`` are byte-identical; the seeds of the two arms are different training
runs, so each arm's seeds are resampled on their own (``cogrnav.evaluate.report.
paired_difference``, as ``cogrnav report``'s claims). Runs must be scored already
(``eval/summary.json``, as ``cogrnav run`` leaves them).
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

from cogrnav.evaluate.report import (
    ReportConfig,
    RunResult,
    _claim_inputs,
    find_runs,
    load_run,
    paired_difference,
    verdict,
)

ORDER = ("Baseline", "COGR", "GAL+TVD", "COGR+TVD", "COGR+TVD+PR")


def _arm(paths: list[Path]) -> dict[str, list[RunResult]]:
    cfg = ReportConfig(runs=paths, score_missing=False)
    rows: dict[str, list[RunResult]] = {}
    for run in find_runs(paths):
        r = load_run(run, cfg)
        if r is not None:
            rows.setdefault(r.model, []).append(r)
    return {m: sorted(rs, key=lambda r: r.seed) for m, rs in rows.items()}


def _episodes_sha(rows: dict[str, list[RunResult]]) -> set[str]:
    return {
        hashlib.sha256((Path(r.data) / "episodes" / "test.jsonl").read_bytes()).hexdigest()
        for rs in rows.values()
        for r in rs
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--a", nargs="+", type=Path, required=True, help="arm A's run folders")
    ap.add_argument("--b", nargs="+", type=Path, required=True, help="arm B's run folders")
    args = ap.parse_args()
    a, b = _arm(args.a), _arm(args.b)
    shas = _episodes_sha(a) | _episodes_sha(b)
    paired = len(shas) == 1
    print(
        "episodes: "
        + ("the same test list in both arms (paired)" if paired else "different lists (unpaired)")
    )
    print("| model | A: SR ALL (seeds) | B: SR ALL (seeds) | A − B [95 % interval] | verdict |")
    print("|---|---:|---:|---:|---|")
    for model in [m for m in ORDER if m in a and m in b] + sorted(set(a) & set(b) - set(ORDER)):
        ra, rb = a[model], b[model]
        d = paired_difference(_claim_inputs(ra), _claim_inputs(rb), paired=paired)
        if d is None:
            continue
        lo, hi = d.interval if d.interval is not None else (None, None)

        def sr(rs: list[RunResult]) -> str:
            v = [100.0 * float(r.test["overall"]["all"]["sr"]) for r in rs]
            return f"{sum(v) / len(v):.2f} ({', '.join(f'{x:.1f}' for x in v)})"

        band = f"[{lo:+.2f}, {hi:+.2f}]" if lo is not None and hi is not None else "[–]"
        print(
            f"| {model} | {sr(ra)} | {sr(rb)} | {d.mean:+.2f} {band} | {verdict(d.mean, lo, hi)} |"
        )


if __name__ == "__main__":
    main()
