"""Per-category ground-truth box sizes of a baked dataset, per split (what a detector faces).

    python tools/box_sizes.py --data runs/quick/data --splits train test

Counts the gt boxes the detector is trained and scored on (dataset categories, >=
``visibility_min_pixels`` pixels, any distance) and prints, per category, their number and the
median and 10th percentile of the box side sqrt(w * h) in pixels of the stored image, plus the
mean number of such boxes per view.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from cogrnav.perception.data import SceneImages, min_pixels_of


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--splits", nargs="+", default=["train", "test"])
    args = ap.parse_args(argv)
    meta = json.loads((args.data / "dataset.json").read_text())
    cats = list(meta["categories"])
    min_px = min_pixels_of(meta)
    for split in args.splits:
        sides: dict[str, list[float]] = defaultdict(list)
        per_view = []
        for scene in meta["splits"][split]:
            with SceneImages(args.data / scene) as s:
                for k in s.keys:
                    g = s.boxes(k, cats, min_px)
                    per_view.append(len(g.labels))
                    for lab, b in zip(g.labels, g.boxes, strict=True):
                        sides[cats[lab]].append(float(np.sqrt((b[2] - b[0]) * (b[3] - b[1]))))
        print(f"{split}: {len(per_view)} views, {np.mean(per_view):.2f} gt boxes a view")
        print("| category | boxes | median side (px) | p10 side (px) |\n|---|---:|---:|---:|")
        for c in cats:
            a = np.array(sides[c])
            med, p10 = (np.median(a), np.percentile(a, 10)) if len(a) else (0.0, 0.0)
            print(f"| {c} | {len(a)} | {med:.1f} | {p10:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
