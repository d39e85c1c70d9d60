"""Balanced episode subsets (issue 11): N episodes span every room type and scene."""

from __future__ import annotations

import collections
import json
from pathlib import Path

from cogrnav.envs.episodes import Episode
from cogrnav.evaluate.select import episode_subset


def _list(rooms: dict[str, list[str]], per_scene: int) -> list[Episode]:
    """Grouped like the baked lists: room type after room type, scene after scene."""
    eps: list[Episode] = []
    for room, scenes in rooms.items():
        for sc in scenes:
            for _ in range(per_scene):
                eps.append(Episode(len(eps), sc, room, "Sink", "0.00|0.00|0|0", 3))
    return eps


ROOMS = {
    "Kitchen": ["FloorPlan21", "FloorPlan22"],
    "LivingRoom": ["FloorPlan221"],
    "Bedroom": ["FloorPlan321", "FloorPlan322", "FloorPlan323"],
    "Bathroom": ["FloorPlan421"],
}


def test_first_n_is_balanced_over_room_types_and_scenes() -> None:
    eps = _list(ROOMS, per_scene=50)
    assert {e.room_type for e in eps[:100]} == {"Kitchen"}  # the naive cut: all kitchens
    sub = episode_subset(eps, 200)
    rooms = collections.Counter(e.room_type for e in sub)
    assert rooms == {"Kitchen": 50, "LivingRoom": 50, "Bedroom": 50, "Bathroom": 50}
    scenes = collections.Counter(e.scene for e in sub if e.room_type == "Bedroom")
    assert max(scenes.values()) - min(scenes.values()) <= 1 and len(scenes) == 3
    assert [e.id for e in sub] == sorted(e.id for e in sub) and len(set(sub)) == 200
    # A cut that does not divide evenly differs by at most one between room types.
    odd = collections.Counter(e.room_type for e in episode_subset(eps, 10))
    assert max(odd.values()) - min(odd.values()) <= 1 and len(odd) == 4
    # A room type with few episodes gives all it has; the others fill the rest.
    small = _list({"Kitchen": ["FloorPlan21"], "Bathroom": ["FloorPlan421"]}, 50)[:55]
    got = collections.Counter(e.room_type for e in episode_subset(small, 20))
    assert got == {"Kitchen": 15, "Bathroom": 5}
    assert episode_subset(eps, None) == eps and episode_subset(eps, 10_000) == eps


def test_eval_max_episodes_is_balanced(tmp_path: Path) -> None:
    from tests.test_train_helpers import make_data

    from cogrnav.cli import main

    root, _ = make_data(tmp_path / "d")
    lines = (root / "episodes" / "test.jsonl").read_text().splitlines()
    rooms_all = {json.loads(x)["room_type"] for x in lines}
    out = tmp_path / "eps.jsonl"
    n = 2 * len(rooms_all)
    assert main(["eval", "--agent", "random", "--data", str(root), "--split", "test",
                 "--max-episodes", str(n), "--episodes-out", str(out)]) == 0  # fmt: skip
    got = collections.Counter(json.loads(x)["room_type"] for x in out.read_text().splitlines())
    assert set(got) == rooms_all and sum(got.values()) == n
