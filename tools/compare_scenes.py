"""Regenerate the scenes of baked datasets and compare them with their scene.json (docs/study.md).

    python tools/compare_scenes.py runs/quick/data runs/study_data

The bake adds ``meta.visible_types`` / ``meta.never_visible_types`` to scene.json; those are
left out. Any other difference means the generator no longer draws the scenes it baked (e.g.
after a change meant to keep ``room_scale=1`` identical). Exit status 1 when any scene differs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cogrnav.scenes import generate

BAKE_ONLY = ("visible_types", "never_visible_types")


def main(roots: list[str]) -> int:
    n, bad = 0, []
    for root in roots:
        meta = json.loads((Path(root) / "dataset.json").read_text())
        for f in sorted(Path(root).glob("*/scene.json")):
            old = json.loads(f.read_text())
            for k in BAKE_ONLY:
                old["meta"].pop(k, None)
            scale = meta.get("room_scale", 1.0)
            shift = old.get("shift")
            new = generate(f.parent.name, seed=old.get("seed", 0), shift=shift, room_scale=scale)
            n += 1
            if json.dumps(old, sort_keys=True) != json.dumps(
                json.loads(json.dumps(new.to_json())), sort_keys=True
            ):
                bad.append(str(f))
    print(f"{n} scenes regenerated; {len(bad)} differ")
    for f in bad:
        print(f"  differs: {f}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
