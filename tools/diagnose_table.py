"""One Markdown table from several ``cogrnav study diagnose`` outputs (docs/study.md).

    python tools/diagnose_table.py runs/world/diag_ithor runs/world/diag_ithor_2m ...

Each folder holds a diagnostics.json; a row per folder (its perception setting) with the SR/SPL of
the scripted agents on all episodes and on the hidden-start ones, and the paired gaps of the
scene-statistics prior and of the positive control over a random choice of seen object; then a
row per folder with the SPL gaps of the training rooms' prior, the ceiling prior (read from the
evaluated rooms) and the positive control on the hidden-start episodes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

AGENTS = ("walk", "cooc[uniform]", "cooc[scenes]", "cooc[test-rooms]", "cooc[nearest]")


def gap(d: dict, key: str) -> str:
    g = d["gaps"].get(key)
    if g is None:
        return "-"
    return f"{g['diff']:+.1f} [{g['lo']:+.1f}, {g['hi']:+.1f}]"


def hidden_gaps(d: dict, *cols: tuple[str, str]) -> str:
    """The rest of a table row: the (metric, agent) - cooc[uniform] gaps on hidden starts."""
    return (
        " | ".join(gap(d, f"{m}: cooc[{a}] - cooc[uniform] (hidden start)") for m, a in cols) + " |"
    )


def main(folders: list[str]) -> None:
    ds = [(Path(f).name, json.loads((Path(f) / "diagnostics.json").read_text())) for f in folders]
    print("| perception | hidden-start episodes | " + " | ".join(AGENTS) + " |")
    print("|---|---|" + "---|" * len(AGENTS))
    for _, d in ds:
        a = d["agents"]
        cells = [
            f"{a[k]['sr_all']:.1f} / {a[k]['sr_hidden']:.1f}" if k in a else "-" for k in AGENTS
        ]
        n = a["walk"]["n_hidden"]
        print(f"| {d['detections']} | {n} of {d['episodes']} | " + " | ".join(cells) + " |")
    print()
    print("| perception | SR gap scenes - uniform (hidden) | SPL gap (hidden) | "
          "SR gap nearest - uniform (hidden) | SPL gap (hidden) |")  # fmt: skip
    print("|---|---|---|---|---|")
    for _, d in ds:
        print(
            f"| {d['detections']} | "
            + hidden_gaps(
                d, ("SR", "scenes"), ("SPL", "scenes"), ("SR", "nearest"), ("SPL", "nearest")
            )
        )
    print()
    # One row per folder (its name says the world), the three priors' SPL gaps side by side:
    # the training rooms' prior, the ceiling read from the evaluated rooms, the positive control.
    print("| folder | episodes | hidden start | SPL: scenes - uniform | SPL: test-rooms - uniform | "
          "SPL: nearest - uniform |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for name, d in ds:
        print(
            f"| {name} | {d['episodes']} | {d['agents']['walk']['n_hidden']} | "
            + hidden_gaps(d, ("SPL", "scenes"), ("SPL", "test-rooms"), ("SPL", "nearest"))
        )
    print()
    for name, d in ds:
        print(f"- {name}: {d['wall_s']:.0f} s on {d['machine']}")


if __name__ == "__main__":
    main(sys.argv[1:])
