"""Compare two baked datasets array by array: every ResNet-18 map and every detection row.

    python tools/compare_bakes.py runs/quick/data runs/quick_fused/data

Prints the number of views compared and of arrays that differ; exits 1 if any differs or if
the two datasets do not hold the same scenes and keys.
"""

from __future__ import annotations

import sys
from pathlib import Path

import h5py
import numpy as np

FILES = ("resnet18_featuremap.hdf5", "detr_features_22cls.hdf5")


def _arrays(node: h5py.Group | h5py.Dataset, prefix: str = "") -> dict[str, np.ndarray]:
    if isinstance(node, h5py.Dataset):
        return {prefix: node[()]}
    out: dict[str, np.ndarray] = {}
    for k in node:
        out.update(_arrays(node[k], f"{prefix}/{k}"))
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__)
        return 2
    a, b = Path(argv[0]), Path(argv[1])
    scenes = sorted(p.name for p in a.iterdir() if (p / FILES[0]).exists())
    other = sorted(p.name for p in b.iterdir() if (p / FILES[0]).exists())
    if scenes != other:
        print(f"different scenes: {sorted(set(scenes) ^ set(other))}")
        return 1
    views = differ = 0
    for name in scenes:
        for fname in FILES:
            with h5py.File(a / name / fname) as fa, h5py.File(b / name / fname) as fb:
                if set(fa) != set(fb):
                    print(f"{name}/{fname}: different keys")
                    return 1
                for key in fa:
                    xa, xb = _arrays(fa[key]), _arrays(fb[key])
                    if fname == FILES[1]:
                        views += 1
                    if set(xa) != set(xb):
                        differ += 1
                        continue
                    differ += sum(not np.array_equal(xa[n], xb[n]) for n in xa)
    print(f"{len(scenes)} scenes, {views} views, {differ} arrays differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
