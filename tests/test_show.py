"""`cogrnav show` on the real smoke dataset: top-down map and first-person strip PNGs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cogrnav.errors import DataError, UsageError
from cogrnav.evaluate.show import main, replay
from cogrnav.offline.reader import OfflineDataset


def test_replay_follows_the_graph(smoke_root: Path) -> None:
    sc = OfflineDataset(smoke_root).scene("FloorPlan401")
    start = sc.keys[0]
    path = replay(sc.transitions, sc.index, sc.keys, start, [2, 2, 0, 5, 0])
    assert path[0] == start and len(path) == 4  # Done ends the path
    assert path[1].split("|")[2] == str((int(start.split("|")[2]) + 45) % 360)
    with pytest.raises(DataError, match="not a node"):
        replay(sc.transitions, sc.index, sc.keys, "9.99|9.99|0|0", [0])


def test_show_map_and_strip(smoke_root: Path, tmp_path: Path) -> None:
    sc = OfflineDataset(smoke_root).scene("FloorPlan426")
    ep = {
        "scene": "FloorPlan426",
        "target": "Sink",
        "start": sc.keys[3],
        "actions": [1, 1, 0, 2, 0, 5],
        "success": False,
        "spl": 0.0,
    }
    eps = tmp_path / "eps.jsonl"
    eps.write_text(json.dumps(ep) + "\n")
    out = tmp_path / "figs" / "ep"
    assert main(["--data", str(smoke_root), "--episodes", str(eps), "--out", str(out)]) == 0
    m = np.asarray(Image.open(f"{out}_map.png"))
    s = np.asarray(Image.open(f"{out}_strip.png"))
    assert m.shape[0] > 300 and m.shape[1] > 300 and m.std() > 10  # not a blank canvas
    assert s.shape[1] > 2 * s.shape[0]  # a horizontal strip of frames
    with pytest.raises(UsageError, match="out of range"):
        main(["--data", str(smoke_root), "--episodes", str(eps), "--index", "4"])
