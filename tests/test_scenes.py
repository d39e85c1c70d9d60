"""Scene generators: determinism, JSON round trip, room sizes, invariants, categories, shifts."""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from cogrnav.categories import (
    ITHOR_TARGETS,
    ROBOTHOR_CATEGORIES,
    ROBOTHOR_TARGETS,
    ROOM_TYPES,
    ithor_room_of,
    ithor_scene_names,
    ithor_split_of,
    robothor_scene_names,
)
from cogrnav.scenes import SHIFTS, Scene, generate, table
from cogrnav.scenes.checks import scene_problems
from cogrnav.scenes.palette import BASE_COLORS, base_color, instance_color

ROOT = Path(__file__).resolve().parents[1]
PROCTHOR = Path("/work/shared/data/procthor")
LANDMARKS = [c for c in ROBOTHOR_CATEGORIES if c not in ROBOTHOR_TARGETS]
# Reachable 0.25-m points per room type: AI2-THOR's rooms have kitchens ~110, living rooms
# ~200-290, bedrooms ~100, bathrooms ~70; we accept a band around those.
RANGES = {
    "Kitchen": (80, 145),
    "LivingRoom": (180, 310),
    "Bedroom": (70, 140),
    "Bathroom": (45, 100),
}


def _digest(scene: Scene) -> str:
    return hashlib.sha256(json.dumps(scene.to_json(), sort_keys=True).encode()).hexdigest()


@pytest.fixture(scope="module")
def ithor_scenes() -> dict[str, Scene]:
    return {n: generate(n) for rt in ROOM_TYPES for n in ithor_scene_names(rt)}


@pytest.fixture(scope="module")
def robothor_scenes() -> dict[str, Scene]:
    return {n: generate(n) for sp in ("train", "val", "test") for n in robothor_scene_names(sp)}


# ----------------------------------------------------------------------------- names and splits
def test_names_and_splits(
    ithor_scenes: dict[str, Scene], robothor_scenes: dict[str, Scene]
) -> None:
    for rt in ROOM_TYPES:
        names = ithor_scene_names(rt)
        assert len(names) == 30
        splits = Counter(ithor_scenes[n].split for n in names)
        assert splits == {"train": 20, "val": 5, "test": 5}
        for n in names:
            s = ithor_scenes[n]
            assert (s.family, s.room_type) == ("ithor", rt)
            assert s.split == ithor_split_of(ithor_room_of(n)[1])
    counts = Counter(s.split for s in robothor_scenes.values())
    assert counts == {"train": 60, "val": 5, "test": 10}
    assert all(
        s.family == "robothor" and s.room_type == "Apartment" for s in robothor_scenes.values()
    )


def test_unknown_name_and_shift_raise() -> None:
    with pytest.raises(ValueError, match="unknown scene name"):
        generate("Kitchen_7")
    with pytest.raises(ValueError):
        generate("FloorPlan99")  # between the room-type blocks
    with pytest.raises(KeyError, match="fig1"):
        generate("FloorPlan1", shift="no-such-shift")


# ----------------------------------------------------------------------------- determinism
def test_deterministic_and_seeded() -> None:
    for name in ("FloorPlan7", "FloorPlan412", "Train_3_2"):
        a, b = generate(name), generate(name)
        assert json.dumps(a.to_json()) == json.dumps(b.to_json())
        c = generate(name, seed=1)
        assert _digest(c) != _digest(a)
        assert c.seed == 1


def test_deterministic_across_processes() -> None:
    """Same scenes in a fresh interpreter with another string-hash seed (catches any reliance on
    set order or Python's hash())."""
    names = ["FloorPlan3", "FloorPlan305", "Val_1_2", "Train_2_5"]
    code = (
        "import hashlib, json, sys\n"
        "from cogrnav.scenes import generate\n"
        "for n in sys.argv[1:]:\n"
        "    s = generate(n)\n"
        "    print(hashlib.sha256(json.dumps(s.to_json(), sort_keys=True).encode()).hexdigest())\n"
    )
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run(
        [sys.executable, "-c", code, *names],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    assert out.stdout.split() == [_digest(generate(n)) for n in names]


def test_json_round_trip(tmp_path: Path) -> None:
    for name in ("FloorPlan12", "FloorPlan224", "Test_2_1"):
        s = generate(name)
        back = Scene.from_json(json.loads(json.dumps(s.to_json())))
        assert back == s
        s.save(tmp_path / "scene.json")
        assert Scene.load(tmp_path / "scene.json") == s


# ----------------------------------------------------------------------------- sizes and invariants
def test_reachable_counts_per_room_type(
    ithor_scenes: dict[str, Scene], robothor_scenes: dict[str, Scene]
) -> None:
    lines = []
    for rt in ROOM_TYPES:
        counts = np.array([len(ithor_scenes[n].reachable) for n in ithor_scene_names(rt)])
        lo, hi = RANGES[rt]
        assert counts.min() >= lo and counts.max() <= hi, (rt, counts.tolist())
        assert counts.std() > 5, f"{rt}: room sizes should vary between scenes"
        lines.append(f"{rt}: mean {counts.mean():.1f} min {counts.min()} max {counts.max()}")
    apt = np.array([len(s.reachable) for s in robothor_scenes.values()])
    lines.append(f"Apartment: mean {apt.mean():.1f} min {apt.min()} max {apt.max()}")
    assert apt.min() >= 150
    print("\n".join(lines))
    # The mean of every room type sits near AI2-THOR's (kitchen ~110, living room ~200-290, ...).
    means = {
        rt: np.mean([len(ithor_scenes[n].reachable) for n in ithor_scene_names(rt)])
        for rt in ROOM_TYPES
    }
    assert 95 <= means["Kitchen"] <= 125 and 210 <= means["LivingRoom"] <= 280
    assert 88 <= means["Bedroom"] <= 115 and 60 <= means["Bathroom"] <= 80


def test_every_scene_satisfies_invariants(
    ithor_scenes: dict[str, Scene], robothor_scenes: dict[str, Scene]
) -> None:
    """Connected grid, ids, objects on top of their receptacles, inside the rooms, clear of the
    agent, every target within 1.3 m of a reachable point."""
    problems = [
        p
        for s in itertools.chain(ithor_scenes.values(), robothor_scenes.values())
        for p in scene_problems(s)
    ]
    assert problems == []


def test_checks_detect_violations() -> None:
    s = generate("FloorPlan2")
    child = next(o for o in s.objects if o.parent is not None)
    child.center = (child.center[0], child.center[1] + 0.2, child.center[2])
    furniture = next(o for o in s.objects if o.on_floor and o.parent is None)
    s.reachable.append(
        (round(furniture.center[0] / 0.25) * 0.25, round(furniture.center[2] / 0.25) * 0.25)
    )
    s.reachable.append((30.0, 30.0))
    text = "\n".join(scene_problems(s))
    assert "not on top of" in text
    assert "not 4-connected" in text
    assert "within the agent radius" in text


def test_walls_and_doorways() -> None:
    s = generate("Train_1_1")
    assert 3 <= len({r.name for r in s.rooms}) <= 5
    assert {r.room_type for r in s.rooms} >= {"LivingRoom", "Kitchen", "Bedroom"}
    assert len(s.meta["doors"]) >= len({r.name for r in s.rooms}) - 1
    # Some reachable points lie on an interior wall line: they are the doorways.
    xs = {round(r.x1, 2) for r in s.rooms} & {round(r.x0, 2) for r in s.rooms}
    zs = {round(r.z1, 2) for r in s.rooms} & {round(r.z0, 2) for r in s.rooms}
    on_lines = [p for p in s.reachable if p[0] in xs or p[1] in zs]
    assert on_lines
    single = generate("FloorPlan205")
    assert len(single.walls) >= 4 and single.meta["door"] is not None


# ----------------------------------------------------------------------------- categories
def test_ithor_targets_where_ai2thor_has_them(ithor_scenes: dict[str, Scene]) -> None:
    seen_in: dict[str, set[str]] = {t: set() for t in ITHOR_TARGETS}
    for s in ithor_scenes.values():
        types = s.types()
        present = [t for t in ITHOR_TARGETS if t in types]
        assert len(present) >= 3, (s.name, present)
        for t in present:
            seen_in[t].add(s.room_type)
    for t in ITHOR_TARGETS:
        usual = {rt for rt in ROOM_TYPES if table.room_frequency(rt, t) >= 0.3}
        never = {rt for rt in ROOM_TYPES if table.room_frequency(rt, t) == 0.0}
        assert usual <= seen_in[t], (t, usual, seen_in[t])
        assert not (never & seen_in[t]), (t, never & seen_in[t])
    assert seen_in["Toaster"] == {"Kitchen"} and seen_in["AlarmClock"] == {"Bedroom"}
    assert seen_in["Sink"] == {"Kitchen", "Bathroom"}
    assert seen_in["LightSwitch"] == set(ROOM_TYPES) and seen_in["GarbageCan"] == set(ROOM_TYPES)
    assert "LivingRoom" in seen_in["RemoteControl"] and "LivingRoom" in seen_in["Television"]
    # Each room type's always-present targets are in every scene of that type.
    for rt in ROOM_TYPES:
        always = {t for t in ITHOR_TARGETS if table.room_frequency(rt, t) >= 0.99}
        for n in ithor_scene_names(rt):
            assert always <= ithor_scenes[n].types(), (n, always - ithor_scenes[n].types())


def test_robothor_targets_in_every_apartment(robothor_scenes: dict[str, Scene]) -> None:
    for s in robothor_scenes.values():
        types = s.types()
        assert set(ROBOTHOR_TARGETS) <= types, (s.name, set(ROBOTHOR_TARGETS) - types)
        assert set(LANDMARKS) <= types, (s.name, set(LANDMARKS) - types)
        assert "ShelvingUnit" not in types  # RoboThor spells it Shelf


def test_small_objects_have_distractors_and_walls(ithor_scenes: dict[str, Scene]) -> None:
    all_types = set().union(*(s.types() for s in ithor_scenes.values()))
    assert {"Pillow", "Vase", "Painting", "HousePlant", "Towel", "SoapBottle"} <= all_types
    switches = [o for s in ithor_scenes.values() for o in s.objects if o.type == "LightSwitch"]
    assert switches and all(o.on_wall and 1.1 <= o.center[1] <= 1.35 for o in switches)
    # Co-occurrence follows ProcTHOR: pillows are on beds/sofas, toasters on counters.
    parents: Counter[tuple[str, str]] = Counter()
    for s in ithor_scenes.values():
        by_id = {o.object_id: o for o in s.objects}
        for o in s.objects:
            if o.parent and o.type in ("Pillow", "Toaster"):
                parents[(o.type, by_id[o.parent].type)] += 1
    assert parents[("Toaster", "CounterTop")] >= 25
    assert parents[("Pillow", "Bed")] + parents[("Pillow", "Sofa")] >= 0.7 * sum(
        v for (t, _), v in parents.items() if t == "Pillow"
    )


# ----------------------------------------------------------------------------- shifts
def _laptops_on(scenes: list[Scene], receptacle: str) -> float:
    on = total = 0
    for s in scenes:
        by_id = {o.object_id: o for o in s.objects}
        for o in s.objects:
            if o.type == "Laptop" and o.parent:
                total += 1
                on += by_id[o.parent].type == receptacle
    return on / max(total, 1)


def test_fig1_shift_moves_laptops_to_beds(ithor_scenes: dict[str, Scene]) -> None:
    names = ithor_scene_names("Bedroom")
    base = [ithor_scenes[n] for n in names]
    shifted = [generate(n, shift="fig1") for n in names]
    assert all(s.shift == "fig1" for s in shifted) and all(s.shift is None for s in base)
    assert _laptops_on(shifted, "Bed") > _laptops_on(base, "Bed") + 0.3
    assert _laptops_on(shifted, "Desk") < _laptops_on(base, "Desk")
    # The furniture layout is unchanged: only small objects move.
    for a, b in zip(base, shifted, strict=True):
        assert a.reachable == b.reachable
        floor = [o.object_id for o in a.objects if o.parent is None and not o.on_wall]
        assert floor == [o.object_id for o in b.objects if o.parent is None and not o.on_wall]
    kitchens = ithor_scene_names("Kitchen")
    phones = sum("CellPhone" in ithor_scenes[n].types() for n in kitchens)
    phones_fig1 = sum("CellPhone" in generate(n, shift="fig1").types() for n in kitchens)
    assert phones_fig1 > phones + 8


def _laptop_rooms(
    ithor_scenes: dict[str, Scene], shift: str
) -> tuple[list[Scene], list[Scene], str]:
    """Living rooms and bedrooms without and with ``shift``, and the laptops' usual receptacle;
    asserts the shift kept the furniture."""
    names = ithor_scene_names("LivingRoom") + ithor_scene_names("Bedroom")
    base = [ithor_scenes[n] for n in names]
    shifted = [generate(n, shift=shift) for n in names]
    for a, b in zip(base, shifted, strict=True):
        assert a.reachable == b.reachable
    usual = max(("Desk", "Bed", "Sofa", "DiningTable", "CoffeeTable"),
                key=lambda r: _laptops_on(base, r))  # fmt: skip
    return base, shifted, usual


def test_inverted_shift_moves_laptops_off_their_usual_receptacles(
    ithor_scenes: dict[str, Scene],
) -> None:
    base, inv, usual = _laptop_rooms(ithor_scenes, "inverted")
    assert _laptops_on(inv, usual) < _laptops_on(base, usual) - 0.1
    # ... and rare places become common (side tables: none of 60 laptops before).
    assert _laptops_on(inv, "SideTable") > _laptops_on(base, "SideTable") + 0.15


def test_sharp_shift_concentrates_laptops_on_their_usual_receptacle(
    ithor_scenes: dict[str, Scene],
) -> None:
    base, sharp, usual = _laptop_rooms(ithor_scenes, "sharp")
    assert _laptops_on(sharp, usual) > _laptops_on(base, usual) + 0.08


def test_inverted_rooms_shift_moves_small_objects_to_other_room_types() -> None:
    def kitchen_share(shift: str | None) -> float:
        n = k = 0
        for name in ("Test_1_1", "Test_2_1", "Test_3_1", "Test_4_1"):
            sc = generate(name, shift=shift)
            for o in sc.objects:
                if o.type in ("Apple", "SprayBottle", "Mug"):  # kitchen objects in AI2-THOR
                    n += 1
                    x, z = o.center[0], o.center[2]
                    k += any(r.room_type == "Kitchen" and r.x0 <= x <= r.x1 and r.z0 <= z <= r.z1
                             for r in sc.rooms)  # fmt: skip
        return k / max(n, 1)

    assert kitchen_share(None) > 0.7 and kitchen_share("inverted_rooms") < 0.4


def test_shift_registry() -> None:
    assert {"fig1", "uniform", "inverted"} <= set(SHIFTS)
    for s in SHIFTS.values():
        assert s.description
    assert SHIFTS["fig1"].factor("Laptop", "Bed") > 1 > SHIFTS["fig1"].factor("Laptop", "Desk")


# ----------------------------------------------------------------------------- colours and table
def test_palette_distinct() -> None:
    cats = list(dict.fromkeys(ITHOR_TARGETS + ROBOTHOR_CATEGORIES))
    assert all(c in BASE_COLORS for c in cats)
    lin = np.array([base_color(c) for c in cats])
    # Compare in (display) sRGB, closer to what a detector sees than linear RGB.
    srgb = np.where(lin <= 0.0031308, lin * 12.92, 1.055 * lin ** (1 / 2.4) - 0.055)
    d = np.linalg.norm(srgb[:, None] - srgb[None], axis=-1) + np.eye(len(cats)) * 9
    assert d.min() > 0.12
    rng = np.random.default_rng(0)
    for c in cats[:5]:
        inst = np.array(instance_color(c, rng))
        assert np.abs(inst - np.array(base_color(c))).max() <= 0.04 + 1e-9


def test_scene_colors_follow_palette(ithor_scenes: dict[str, Scene]) -> None:
    s = ithor_scenes["FloorPlan1"]
    for o in s.objects:
        assert np.abs(np.array(o.color) - np.array(base_color(o.type))).max() <= 0.04 + 1e-3
    assert all(r.floor_color for r in s.rooms) and all(w.color for w in s.walls)


def test_placement_table_is_derived_from_procthor(tmp_path: Path) -> None:
    t = table.load_table()
    assert t["source"]["license"] == "Apache-2.0"
    assert t["room_frequency"]["Kitchen"]["Toaster"] == 1.0
    assert t["receptacles"]["Bed"]["Pillow"] == 1.0
    if not (PROCTHOR / "receptacles.json").is_file():
        pytest.skip("ProcTHOR source files not available here")
    out = tmp_path / "table.json"
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools/derive_procthor_table.py"),
            "--src",
            str(PROCTHOR),
            "--out",
            str(out),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    assert json.loads(out.read_text()) == t


def test_generation_speed() -> None:
    """All 195 scenes take a few seconds (loose bound: the CI machine is shared)."""
    names = [n for rt in ROOM_TYPES for n in ithor_scene_names(rt)[:5]] + robothor_scene_names(
        "val"
    )
    t0 = time.perf_counter()
    for n in names:
        generate(n, seed=3)
    per_scene = (time.perf_counter() - t0) / len(names)
    print(f"{per_scene * 1000:.0f} ms per scene")
    assert per_scene < 1.0


# ----------------------------------------------------------------------------- room scale
def test_room_scale_enlarges_ithor_rooms_and_keeps_scale_one() -> None:
    """``room_scale`` (the diagnostics' search world) multiplies the reachable area; 1.0 is the
    lineage-sized room, draw for draw."""
    names = ["FloorPlan27", "FloorPlan228", "FloorPlan329", "FloorPlan430"]
    for n in names:
        base = generate(n)
        assert _digest(generate(n, room_scale=1.0)) == _digest(base)
        assert "room_scale" not in base.meta
        big = generate(n, room_scale=3.0)
        assert big.meta["room_scale"] == 3.0
        assert 2.2 * len(base.reachable) <= len(big.reachable) <= 4.0 * len(base.reachable), n
        assert scene_problems(big) == []
        # Same recipes: the large room keeps the room type's must-have furniture and targets.
        assert big.room_type == base.room_type
        assert {"Fridge", "Sofa", "Bed", "Toilet"} & big.types() == (
            {"Fridge", "Sofa", "Bed", "Toilet"} & base.types()
        )
    assert _digest(generate("FloorPlan27", room_scale=3.0)) == _digest(
        generate("FloorPlan27", room_scale=3.0)
    )
    with pytest.raises(ValueError, match="FloorPlanN"):
        generate("Test_1_1", room_scale=2.0)
    with pytest.raises(ValueError, match="room_scale"):
        generate("FloorPlan1", room_scale=20.0)
