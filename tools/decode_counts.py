"""How many checkpoints score (almost) nothing greedy vs sampled? Count them from the selections.

    python tools/decode_counts.py runs/study_quick/runs

For every run folder under the given paths that has both ``eval/summary.json`` (greedy
selection) and ``eval/summary.sample.json`` (``cogrnav select --decode sample`` or ``cogrnav
report --decode sample``), counts the checkpoints taken after the run's imitation window
(``imitation_frames`` in config.json; all of them without one) and how many of those have val
SR below ``--below`` under each decoding. Used for docs/study.md ("The Done collapse"). A
developer's tool, not part of the package.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def val_sr(summary: Path) -> dict[int, float]:
    d = json.loads(summary.read_text())
    return {int(c["frames"]): float(c["val"]["overall"]["all"]["sr"]) for c in d["checkpoints"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--below", type=float, default=0.10, help="val SR threshold (fraction)")
    args = ap.parse_args()
    runs = sorted(
        {p.parent.parent for root in args.paths for p in root.rglob("eval/summary.sample.json")}
    )
    n = low_greedy = low_sampled = 0
    for run in runs:
        if not (run / "eval" / "summary.json").is_file():
            continue
        cfg = json.loads((run / "config.json").read_text())
        after = int(cfg.get("imitation_frames") or 0) if cfg.get("imitation_coef") else 0
        g, s = val_sr(run / "eval" / "summary.json"), val_sr(run / "eval" / "summary.sample.json")
        for frames in sorted(set(g) & set(s)):
            if frames <= after:
                continue
            n += 1
            low_greedy += g[frames] < args.below
            low_sampled += s[frames] < args.below
    print(
        f"{len(runs)} runs, {n} checkpoints after imitation; val SR < {100 * args.below:g} %: "
        f"{low_greedy} greedy, {low_sampled} sampled"
    )


if __name__ == "__main__":
    main()
