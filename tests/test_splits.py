"""Scene splits (issue 11): the contiguous val/test assignment by default, odd/even by name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cogrnav.categories import SPLIT_SCHEMES, ithor_room_of, ithor_split_of
from cogrnav.offline.reader import GRAPH, lineage_meta
from cogrnav.sources.bake import BakeConfig, _load_or_init_meta, resolve


def _split_by_number(numbers: range, scheme: str) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {"train": [], "val": [], "test": []}
    for n in numbers:
        room, index = ithor_room_of(f"FloorPlan{n}")
        out[ithor_split_of(index, scheme)].append(n)
    return out


@pytest.mark.parametrize("offset", [0, 200])
def test_contiguous_split_is_the_default(offset: int) -> None:
    numbers = range(offset + 1, offset + 31)
    default = {
        s: [n for n in numbers if ithor_split_of(ithor_room_of(f"FloorPlan{n}")[1]) == s]
        for s in ("train", "val", "test")
    }
    assert default == _split_by_number(numbers, "contiguous")
    assert default == {
        "train": list(range(offset + 1, offset + 21)),
        "val": list(range(offset + 21, offset + 26)),
        "test": list(range(offset + 26, offset + 31)),
    }


@pytest.mark.parametrize("offset", [0, 200])
def test_odd_even_split_is_a_named_option(offset: int) -> None:
    got = _split_by_number(range(offset + 1, offset + 31), "odd_even")
    assert got["train"] == list(range(offset + 1, offset + 21))
    assert got["val"] == [offset + i for i in (21, 23, 25, 27, 29)]
    assert got["test"] == [offset + i for i in (22, 24, 26, 28, 30)]


def test_unknown_scheme_and_index_are_errors() -> None:
    assert set(SPLIT_SCHEMES) == {"contiguous", "odd_even"}
    with pytest.raises(ValueError, match="split scheme"):
        ithor_split_of(21, "random")
    with pytest.raises(ValueError, match="outside"):
        ithor_split_of(31)


def test_lineage_data_uses_the_contiguous_split(tmp_path: Path) -> None:
    for n in [*range(1, 31), *range(201, 231)]:
        d = tmp_path / f"FloorPlan{n}"
        d.mkdir()
        (d / GRAPH).write_text("{}")
    splits = lineage_meta(tmp_path)["splits"]
    assert sorted(splits["val"]) == sorted(
        [f"FloorPlan{n}" for n in [*range(21, 26), *range(221, 226)]]
    )
    assert sorted(splits["test"]) == sorted(
        [f"FloorPlan{n}" for n in [*range(26, 31), *range(226, 231)]]
    )
    assert len(splits["train"]) == 40


def test_bake_presets_follow_the_scheme(tmp_path: Path) -> None:
    ((_, _, quick, _),) = resolve(BakeConfig(out=tmp_path, preset="quick"))
    assert "FloorPlan21" in quick["val"] and "FloorPlan26" in quick["test"]
    assert "FloorPlan22" not in quick["test"]
    ((_, _, old, _),) = resolve(BakeConfig(out=tmp_path, preset="quick", split_scheme="odd_even"))
    assert "FloorPlan21" in old["val"] and "FloorPlan22" in old["test"]
    ((_, _, paper, _),) = resolve(BakeConfig(out=tmp_path, preset="paper", family="ithor"))
    assert sorted(ithor_room_of(s)[1] for s in paper["val"]) == sorted([*range(21, 26)] * 4)
    assert all(ithor_room_of(s)[1] >= 26 for s in paper["test"]) and len(paper["test"]) == 20
    # study: the paper's scenes at quick's 224 px with oracle detections
    ((_, fam, study, size),) = resolve(BakeConfig(out=tmp_path, preset="study"))
    assert fam == "ithor" and size == 224 and study == paper
    ((_, fam, apts, _),) = resolve(BakeConfig(out=tmp_path, preset="study", family="robothor"))
    assert fam == "robothor" and [len(apts[k]) for k in ("train", "val", "test")] == [60, 5, 10]
    ((_, _, smoke, _),) = resolve(BakeConfig(out=tmp_path, preset="smoke"))
    for split, names in smoke.items():
        assert all(ithor_split_of(ithor_room_of(s)[1]) == split for s in names)


def test_resuming_a_bake_under_another_scheme_is_refused(tmp_path: Path) -> None:
    # A dataset baked before split schemes existed (no field) used odd/even.
    (tmp_path / "dataset.json").write_text(
        json.dumps({"format": "cogrnav-offline/1", "family": "ithor", "seed": 0,
                    "image_size": [8, 8], "shift": None,
                    "splits": {"train": [], "val": [], "test": []}, "scene_room_types": {}})
    )  # fmt: skip
    fresh = {"format": "cogrnav-offline/1", "family": "ithor", "seed": 0, "image_size": [8, 8],
             "shift": None,
             "split_scheme": "contiguous", "splits": {"train": [], "val": [], "test": []},
             "scene_room_types": {}}  # fmt: skip
    with pytest.raises(SystemExit, match="--split-scheme odd_even"):
        _load_or_init_meta(tmp_path, fresh)
    assert _load_or_init_meta(tmp_path, {**fresh, "split_scheme": "odd_even"})["split_scheme"] == (
        "odd_even"
    )
