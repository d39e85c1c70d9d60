"""Deterministic procedural scenes: AI2-Thor-like single rooms and RoboThor-like apartments.

``generate(name, seed=0, shift=None)`` dispatches on the scene name:

- ``FloorPlan1``-``30`` kitchens, ``201``-``230`` living rooms, ``301``-``330`` bedrooms,
  ``401``-``430`` bathrooms: one rectangular (sometimes L-shaped) room with a closed door,
  sized so that its reachable 0.25-m grid has about as many points as AI2-THOR's rooms
  (kitchens ~110, living rooms ~200-290, bedrooms ~100, bathrooms ~70).
- ``Train_i_j`` / ``Val_i_j`` / ``Test_i_j``: a 3-5 room apartment (living room, kitchen,
  bedroom, optionally an office and a second bedroom) on a 7.5-9.5 x 5.5-7 m footprint, joined
  by doorways (1 m, or a 1.75 m opening between kitchen and living room), with walkways kept
  free between the doorways of each room, all 12 RoboThor targets and the 10 RoboThor landmark
  categories (``ShelvingUnit`` is spelt ``Shelf`` there). ``scene.rooms`` lists the rooms
  (``Room.room_type`` in Kitchen / LivingRoom / Bedroom / Office), ``scene.room_type`` is
  ``"Apartment"``.

Rooms: an L-shaped room is two ``Room`` rectangles with the same ``name`` (no wall between
them); group ``scene.rooms`` by name to get rooms. Every attempt is validated (required
furniture present and reachable, reachable count in the room type's band) and redrawn from the
same stream if it fails, so the result stays deterministic; ``scene.meta["attempts"]`` and
``["rejected_attempts"]`` say how many draws it took and why the others were rejected.

Placement shifts (``shift=``, see ``cogrnav.scenes.shifts.SHIFTS``): ``"fig1"`` puts laptops on
beds rather than desks, remote controls on beds/dressers rather than sofas/coffee tables, cell
phones and books on kitchen counters (paper Fig. 1); ``"uniform"`` removes co-occurrence (any
allowed receptacle equally likely). ``scene.shift`` records the name.

Determinism: every random draw comes from ``numpy.random.Generator`` streams seeded with
SHA-256 of ``(name, seed, stream)``; Python's ``hash()`` is never used, so a scene is identical
across processes and machines. The furniture layout uses the ``layout`` stream and the small
objects the ``objects`` stream, so a placement ``shift`` (see ``cogrnav.scenes.shifts.SHIFTS``)
moves small objects around without changing the room.

Where the numbers come from: which furniture and small objects a room type holds, and which
receptacle each small object stands on, follow the derived ProcTHOR table
(``scenes/data/placement_table.json``; ``tools/derive_procthor_table.py``). ``scene.meta``
records the placement log (object id -> what it stands on and why), the door(s), the attempt
count and the table's provenance.
"""

from __future__ import annotations

import hashlib
import math
import re
from typing import Any

import numpy as np

from cogrnav.categories import (
    ITHOR_TARGETS,
    ROBOTHOR_CATEGORIES,
    ROBOTHOR_TARGETS,
    ithor_room_of,
    ithor_split_of,
    robothor_split_of,
)
from cogrnav.scenes import table
from cogrnav.scenes.builder import (
    VIEW_RADIUS,
    WALL_T,
    Builder,
    SmallObjectPlacer,
    nearest_reach,
    view_distance,
)
from cogrnav.scenes.geometry import Doorway, FloorPlan, WallRun, reachable_grid, rect_corners, snap
from cogrnav.scenes.model import Room, Scene, SceneObject
from cogrnav.scenes.palette import FLOOR_COLORS, WALL_COLORS
from cogrnav.scenes.rooms import RECIPES, desk_set, dining_set, floor_small, fsize, wall_decor
from cogrnav.scenes.shifts import Shift, get_shift

GENERATOR_VERSION = 1
AGENT_RADIUS = 0.2

# Reachable-point ranges accepted per room type (AI2-THOR's rooms: kitchens ~110, living rooms
# ~200-290, bedrooms ~100, bathrooms ~70), and the per-scene target drawn inside them.
REACH_RANGE: dict[str, tuple[int, int]] = {
    "Kitchen": (85, 140),
    "LivingRoom": (185, 300),
    "Bedroom": (75, 135),
    "Bathroom": (48, 95),
}
REACH_TARGET: dict[str, tuple[int, int]] = {
    "Kitchen": (95, 130),
    "LivingRoom": (200, 290),
    "Bedroom": (85, 122),
    "Bathroom": (55, 85),
}
# Initial guess of the reachable fraction of the floor area (refined per attempt).
FREE_FRACTION: dict[str, float] = {
    "Kitchen": 0.5,
    "LivingRoom": 0.55,
    "Bedroom": 0.45,
    "Bathroom": 0.4,
}
# Furniture a room of the type cannot lose (if it ends up out of reach, the attempt is redone).
MUST_HAVE: dict[str, set[str]] = {
    "Kitchen": {"Fridge", "CounterTop"},
    "LivingRoom": {"Sofa"},
    "Bedroom": {"Bed"},
    "Bathroom": {"Toilet", "Sink"},
    "Office": {"Desk"},
}
# Types placed by the recipes / wall stage, never by the small-object stage.
NOT_SMALL = {
    "CounterTop", "Sink", "StoveBurner", "Bathtub", "Mirror", "Window", "Blinds", "Painting",
    "Towel", "HandTowel", "Faucet", "ShowerCurtain", "ShowerHead", "Footstool",
}  # fmt: skip
MAX_ATTEMPTS = 30
ROOM_SCALE_RANGE = (0.25, 8.0)  # floor-area factors generate() accepts (bake checks it up front)
# Placed by the recipes (besides RECIPE_FURNITURE): fixtures on counters.
LAYOUT_TYPES = {"Sink", "StoveBurner", "CounterTop", "Fridge"}


def rng_for(name: str, seed: int, stream: str) -> np.random.Generator:
    """A generator stream derived from SHA-256 (stable across processes, unlike hash())."""
    h = hashlib.sha256(
        f"cogrnav.scenes|v{GENERATOR_VERSION}|{name}|{seed}|{stream}".encode()
    ).digest()
    return np.random.default_rng(int.from_bytes(h[:8], "little"))


def generate(name: str, seed: int = 0, shift: str | None = None, room_scale: float = 1.0) -> Scene:
    """The scene called ``name`` (``FloorPlanN`` or ``Train_i_j``/``Val_i_j``/``Test_i_j``).

    ``room_scale`` multiplies an AI2-Thor-like room's reachable-point target and accepted range
    (so its floor area) by that factor; the furniture recipes and the small-object placement are
    unchanged, so a larger room holds the same kinds of objects farther apart. 1 is the lineage's
    room size and draws exactly the scenes of earlier versions. Only ``FloorPlanN`` scenes take
    it: the apartments have their own footprints.
    """
    sh = get_shift(shift)
    lo, hi = ROOM_SCALE_RANGE
    if not lo <= room_scale <= hi:
        raise ValueError(f"room_scale must be in [{lo:g}, {hi:g}], got {room_scale}")
    if re.fullmatch(r"FloorPlan\d+", name):
        return _ithor_scene(name, seed, shift, sh, room_scale)
    if re.fullmatch(r"(Train|Val|Test)_\d+_\d+", name):
        if room_scale != 1.0:
            raise ValueError(
                f"{name}: room_scale applies to the AI2-Thor-like rooms (FloorPlanN) only; "
                "bake the RoboThor-like apartments with room_scale 1"
            )
        return _robothor_scene(name, seed, shift, sh)
    raise ValueError(
        f"unknown scene name {name!r}: expected FloorPlanN (N in 1-30, 201-230, 301-330, 401-430) or Train_i_j / Val_i_j / Test_i_j"
    )


# ----------------------------------------------------------------------------- shared stages
def _small_types(room_key: str, sh: Shift | None) -> list[str]:
    """Small object types a room of ``room_key`` may hold, largest footprint first (so big items
    such as laptops and microwaves find room before the clutter)."""
    freq = table.load_table()["room_frequency"].get(room_key, {})
    names = {t for t, f in freq.items() if f > 0}
    if sh is not None:
        names |= {t for t, p in sh.presence.get(room_key, {}).items() if p > 0}
    out = []
    for t in names:
        if t in NOT_SMALL or t in MUST_HAVE.get(room_key, set()):
            continue
        if t != "Television" and (table.flag(t, "on_floor") or table.flag(t, "on_wall")):
            continue
        if t in RECIPE_FURNITURE:
            continue
        out.append(t)
    med = table.load_table()["sizes"]

    def area(t: str) -> float:
        s = med.get(t, {}).get("median", [0.1, 0.1, 0.1])
        return float(s[0] * s[2])

    return sorted(out, key=lambda t: (-area(t), t))


# Furniture the recipes place (kept out of the small-object stage).
RECIPE_FURNITURE = {
    "ArmChair", "Bed", "Chair", "CoffeeTable", "CounterTop", "Desk", "DiningTable", "Dresser",
    "Fridge", "GarbageCan", "ShelvingUnit", "Shelf", "SideTable", "Sofa", "Stool", "TVStand",
    "Toilet", "Ottoman", "FloorLamp", "Box", "LaundryHamper", "BaseballBat", "BasketBall",
    "Plunger", "ScrubBrush", "TowelHolder", "HandTowelHolder", "ToiletPaperHanger", "LightSwitch",
}  # fmt: skip


def _presence(room_key: str, t: str, sh: Shift | None, required: bool = False) -> float:
    """Presence probability: the shift's override, else 1 for required types, else the table."""
    if sh is not None and t in sh.presence.get(room_key, {}):
        return sh.presence[room_key][t]
    return 1.0 if required else table.room_frequency(room_key, t)


def _place_television(
    placer: SmallObjectPlacer,
    receptacles: list[SceneObject],
    affinity: dict[str, float],
    b: Builder,
) -> SceneObject | None:
    """On a TV stand / dresser when there is one (80%), otherwise on a wall facing the room."""
    rng = placer.rng
    tv = None
    if rng.random() < 0.8:
        tv = placer.place("Television", receptacles, affinity, how="TV on furniture")
    if tv is None:
        rooms = [r for r, a in sorted(affinity.items()) if a > 0] or sorted(affinity)
        for k in rng.permutation(len(rooms)):
            s = table.sample_size("Television", rng)
            size = (s[0], s[1], min(s[2], 0.12))
            tv = b.on_wall(
                "Television",
                size,
                float(rng.uniform(1.2, 1.45)),
                rooms[int(k)],
                rng=rng,
                how="wall-mounted TV",
            )
            if tv is not None and view_distance(placer.reach, tv) > VIEW_RADIUS:
                b.remove(tv)
                tv = None
            if tv is not None:
                break
    if tv is None:
        tv = placer.place("Television", receptacles, affinity, required=True, how="TV fallback")
    return tv


def _small_objects(
    b: Builder,
    rng: np.random.Generator,
    reach: np.ndarray,
    sh: Shift | None,
    room_key: str,
    rooms: list[str],
    required: set[str],
    protect: tuple[str, ...] = (),
) -> None:
    """Draw the small objects of ``rooms`` (presence from ``room_key``'s frequencies) and put
    each on a receptacle (see SmallObjectPlacer)."""
    placer = SmallObjectPlacer(b, rng, reach, sh, protect=frozenset(protect))
    receptacles = [o for o in b.objects if o.receptacle and b.room_of[o.object_id] in rooms]
    # Required types first (stable sort keeps the largest-first order inside each group, so
    # appliances find counter space before the clutter).
    for t in sorted(_small_types(room_key, sh), key=lambda t: t not in required):
        p = _presence(room_key, t, sh, t in required)
        if rng.random() >= p:
            continue
        n = 2 if table.flag(t, "multiple_per_room") and rng.random() < 0.3 else 1
        affinity = _affinity(b, t, rooms, sh)
        for k in range(n):
            if t == "Television":
                _place_television(placer, receptacles, affinity, b)
            else:
                placer.place(t, receptacles, affinity, required=(t in required and k == 0))


def _affinity(b: Builder, t: str, rooms: list[str], sh: Shift | None = None) -> dict[str, float]:
    """How much a type belongs in each room: its AI2-THOR room frequency (1 for a single room;
    a shift's presence override for the room type replaces the frequency)."""
    if len(rooms) == 1:
        return {rooms[0]: 1.0}
    out = {}
    for r in rooms:
        rt = b.room_types[r]
        if sh is not None and t in sh.presence.get(rt, {}):
            out[r] = sh.presence[rt][t]
        elif rt == "Office":
            out[r] = max(table.room_frequency("LivingRoom", t), table.room_frequency("Bedroom", t))
        else:
            out[r] = table.room_frequency(rt, t)
    if sh is not None and sh.invert_rooms:
        out = {r: max(0.0, 1.0 - min(1.0, v)) for r, v in out.items()}
    if not any(v > 0 for v in out.values()):
        out = dict.fromkeys(rooms, 1.0)
    return out


def _prune_unreachable(b: Builder, plan: FloorPlan) -> tuple[list[tuple[float, float]], bool]:
    """Reachable grid; furniture out of reach is dropped (fails if a must-have piece is)."""
    for _ in range(6):
        reach = reachable_grid(plan, b.floor_objects(), AGENT_RADIUS, WALL_T)
        arr = np.array(reach, dtype=np.float64).reshape(-1, 2)
        bad = [
            o
            for o in b.objects
            if o.parent is None and nearest_reach(arr, o) > (0.6 if o.receptacle else 1.0)
        ]
        if not bad:
            return reach, True
        for o in bad:
            if o.type in MUST_HAVE.get(b.room_types[b.room_of[o.object_id]], set()):
                return reach, False
            b.remove(o)
    return reach, False


def _targets_visible(b: Builder, reach: np.ndarray, targets: tuple[str, ...]) -> None:
    """Drop target-category objects that ended up farther than VIEW_RADIUS from the grid."""
    for o in list(b.objects):
        if o.type in targets and view_distance(reach, o) > VIEW_RADIUS:
            b.remove(o)


def _floor_colors(rng: np.random.Generator, room_type: str) -> tuple[float, float, float]:
    opts = FLOOR_COLORS.get(room_type, FLOOR_COLORS["LivingRoom"])
    c = np.asarray(opts[int(rng.integers(len(opts)))]) + rng.uniform(-0.03, 0.03, 3)
    return (round(float(c[0]), 3), round(float(c[1]), 3), round(float(c[2]), 3))


def _wall_color(rng: np.random.Generator) -> tuple[float, float, float]:
    return WALL_COLORS[int(rng.integers(len(WALL_COLORS)))]


def _meta(b: Builder, attempts: int, extra: dict[str, Any]) -> dict[str, Any]:
    src = table.load_table()["source"]
    return {
        "generator": f"cogrnav.scenes v{GENERATOR_VERSION}",
        "placement_table": {
            "source": src["name"],
            "commit": src["commit"],
            "license": src["license"],
        },
        "attempts": attempts,
        "agent_radius": AGENT_RADIUS,
        "placement": b.log,
        **extra,
    }


# ----------------------------------------------------------------------------- AI2-Thor rooms
def _ithor_rooms(rng: np.random.Generator, room_type: str, area: float) -> list[Room]:
    """One rectangle (or an L of two) of about ``area`` m^2, corners on the 0.25-m grid."""
    aspect = float(rng.uniform(1.0, 1.6))
    l_shape = room_type in ("Kitchen", "LivingRoom", "Bedroom") and rng.random() < 0.2
    if l_shape:
        fx, fz = float(rng.uniform(0.3, 0.45)), float(rng.uniform(0.3, 0.45))
        area = area / (1 - fx * fz)
    w = max(1.75, snap(math.sqrt(area * aspect)))
    d = max(1.75, snap(area / w))
    if rng.random() < 0.5:
        w, d = d, w
    x0, z0 = snap(-w / 2), snap(-d / 2)
    x1, z1 = x0 + w, z0 + d
    if not l_shape:
        return [Room(room_type, room_type, x0, z0, x1, z1)]
    # Notch removed from the (+x, +z) corner: the room is the union of two rectangles.
    nx, nz = max(0.75, snap(w * fx)), max(0.75, snap(d * fz))
    return [
        Room(room_type, room_type, x0, z0, x1, z1 - nz),
        Room(room_type, room_type, x0, z1 - nz, x1 - nx, z1),
    ]


def _door(b: Builder, room: str, width: float) -> tuple[WallRun, float, float] | None:
    """A closed door: a keep-out zone in front of a wall spot (no furniture), for the switch."""
    runs = b.runs(room, width + 0.6)
    if not runs:
        return None
    run = runs[int(b.rng.integers(len(runs)))]
    u = float(
        b.rng.uniform(run.a + WALL_T / 2 + width / 2 + 0.1, run.b - WALL_T / 2 - width / 2 - 0.1)
    )
    cx, cz = run.point(u, 0.45)
    b.keepouts.append(rect_corners(cx, cz, width + 0.2, 0.9, run.heading))
    return run, u, width


def _ithor_scene(
    name: str, seed: int, shift: str | None, sh: Shift | None, room_scale: float = 1.0
) -> Scene:
    room_type, index = ithor_room_of(name)
    rng = rng_for(name, seed, "layout")
    lo, hi = (v * room_scale for v in REACH_RANGE[room_type])
    target = float(rng.uniform(*REACH_TARGET[room_type])) * room_scale
    free = FREE_FRACTION[room_type]
    # Targets every AI2-THOR room of this type has: those the layout places must be there (else
    # the attempt is redone); small ones are placed with a fallback receptacle.
    always = {t for t in ITHOR_TARGETS if table.room_frequency(room_type, t) >= 0.99}
    layout_required = {t for t in always if t in RECIPE_FURNITURE or t in LAYOUT_TYPES}
    rejects: dict[str, int] = {}
    best: tuple[float, Builder, list[tuple[float, float]], dict[str, Any], int] | None = None
    attempts = 0
    for attempts in range(1, MAX_ATTEMPTS + 1):
        area = target * 0.0625 / free
        rooms = _ithor_rooms(rng, room_type, area)
        plan = FloorPlan(rooms)
        b = Builder(plan, {room_type: room_type}, rng)
        door = _door(b, room_type, float(rng.uniform(0.85, 1.0)))
        ok = RECIPES[room_type](b, room_type)
        reach: list[tuple[float, float]] = []
        if ok:
            wall_decor(b, room_type, room_type, [door] if door is not None else [])
            reach, ok = _prune_unreachable(b, plan)
        if ok:
            _targets_visible(b, np.array(reach, dtype=np.float64).reshape(-1, 2), ITHOR_TARGETS)
            have = b.types()
            ok = all(t in have for t in layout_required)
        true_area = sum((r.x1 - r.x0) * (r.z1 - r.z0) for r in rooms)
        if reach:
            # Refine the free-fraction estimate, damped so one odd draw does not swing it.
            free = 0.5 * free + 0.5 * min(0.9, max(0.15, len(reach) * 0.0625 / true_area))
        if not ok:
            why = "recipe" if not reach else "layout"
            rejects[why] = rejects.get(why, 0) + 1
            continue
        err = abs(len(reach) - target) / target
        if not lo <= len(reach) <= hi:
            err += 1.0  # out of the accepted range: only if nothing better turns up
            rejects["size"] = rejects.get("size", 0) + 1
        extra: dict[str, Any] = {
            "door": None if door is None else _door_meta(door),
            "rejected_attempts": rejects,
        }
        if room_scale != 1.0:
            extra["room_scale"] = room_scale
        if best is None or err < best[0]:
            best = (err, b, reach, extra, attempts)
        if err <= 0.2:
            break
        rejects["size"] = rejects.get("size", 0) + 1
    if best is None:
        raise RuntimeError(
            f"{name}: no valid layout in {MAX_ATTEMPTS} attempts (seed {seed}); please report"
        )
    _, b, reach, extra, attempts = best
    wall_color = _wall_color(b.rng)
    arr = np.array(reach, dtype=np.float64).reshape(-1, 2)
    small_required = {t for t in always if t not in layout_required}
    objects_rng = rng_for(name, seed, "objects")
    _small_objects(b, objects_rng, arr, sh, room_type, [room_type], small_required, ITHOR_TARGETS)
    _targets_visible(b, arr, ITHOR_TARGETS)
    floor = _floor_colors(b.rng, room_type)
    rooms = [Room(r.name, r.room_type, r.x0, r.z0, r.x1, r.z1, floor) for r in b.plan.rooms]
    walls = b.plan.walls({room_type: wall_color})
    return Scene(
        name=name,
        family="ithor",
        room_type=room_type,
        split=ithor_split_of(index),
        seed=seed,
        rooms=rooms,
        walls=walls,
        objects=b.objects,
        reachable=reach,
        shift=shift,
        meta=_meta(b, attempts, extra),
    )


def _door_meta(door: tuple[WallRun, float, float]) -> dict[str, Any]:
    run, u, width = door
    x, z = run.point(u, 0.0)
    return {
        "axis": run.axis,
        "coord": run.coord,
        "u": round(u, 3),
        "width": round(width, 3),
        "x": round(x, 3),
        "z": round(z, 3),
        "heading": run.heading,
    }


# ----------------------------------------------------------------------------- RoboThor apartments
APARTMENT_TYPES = ["LivingRoom", "Bedroom", "Kitchen", "Office", "Bedroom"]


def _split(
    rng: np.random.Generator, lo: float, hi: float, k: int, min_w: float
) -> list[float] | None:
    """Edges splitting [lo, hi] into k grid-aligned parts of at least min_w (widths: min_w plus
    a Dirichlet share of the slack)."""
    slack = hi - lo - k * min_w
    if slack < 0:
        return None
    shares = rng.dirichlet(np.full(k, 2.0)) * slack
    edges = [lo]
    for i in range(k - 1):
        edges.append(max(edges[-1] + min_w, snap(edges[-1] + min_w + float(shares[i]))))
    edges.append(hi)
    if edges[-1] - edges[-2] < min_w - 1e-6:
        return None
    return edges


def _apartment_plan(rng: np.random.Generator) -> tuple[list[Room], list[Doorway]] | None:
    w = snap(float(rng.uniform(7.5, 9.5)))
    d = snap(float(rng.uniform(5.5, 7.0)))
    n = int(rng.choice([3, 4, 5], p=[0.25, 0.45, 0.3]))
    x0, z0 = snap(-w / 2), snap(-d / 2)
    x1, z1 = x0 + w, z0 + d
    zc = snap(z0 + d * float(rng.uniform(0.42, 0.58)))
    n_a = int(rng.integers(1, n)) if n > 2 else 1
    n_a = min(max(n_a, n - 3), 3)
    n_b = n - n_a
    rects: list[tuple[float, float, float, float]] = []
    for k, (za, zb) in ((n_a, (z0, zc)), (n_b, (zc, z1))):
        edges = _split(rng, x0, x1, k, 2.5)
        if edges is None:
            return None
        rects += [(edges[i], za, edges[i + 1], zb) for i in range(k)]
    # Rooms by decreasing area get living room, bedroom, kitchen, office, second bedroom (a bed
    # needs the space more than a kitchen run does).
    order = sorted(
        range(n), key=lambda i: (-(rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1]), i)
    )
    types = ["LivingRoom"] + [t for t in APARTMENT_TYPES[1:n]]
    rest = order[1:]
    names: dict[int, tuple[str, str]] = {order[0]: ("LivingRoom", "LivingRoom")}
    counts: dict[str, int] = {}
    for i, t in zip(rest, types[1:], strict=True):
        counts[t] = counts.get(t, 0) + 1
        names[i] = (t if counts[t] == 1 else f"{t}{counts[t]}", t)
    rooms = [Room(names[i][0], names[i][1], *rects[i]) for i in range(n)]
    # Doors: a random spanning tree over rooms sharing >= 1.5 m of wall, plus a few extra links.
    adj = []
    for i in range(n):
        for j in range(i + 1, n):
            a, bb = rooms[i], rooms[j]
            if abs(a.x1 - bb.x0) < 1e-6 or abs(bb.x1 - a.x0) < 1e-6:
                lo, hi = max(a.z0, bb.z0), min(a.z1, bb.z1)
                coord = a.x1 if abs(a.x1 - bb.x0) < 1e-6 else a.x0
                if hi - lo >= 1.5:
                    adj.append((i, j, "x", coord, lo, hi))
            if abs(a.z1 - bb.z0) < 1e-6 or abs(bb.z1 - a.z0) < 1e-6:
                lo, hi = max(a.x0, bb.x0), min(a.x1, bb.x1)
                coord = a.z1 if abs(a.z1 - bb.z0) < 1e-6 else a.z0
                if hi - lo >= 1.5:
                    adj.append((i, j, "z", coord, lo, hi))
    connected = {order[0]}
    chosen = []
    pool = list(adj)
    rng.shuffle(pool)
    while len(connected) < n:
        nxt = next((e for e in pool if (e[0] in connected) != (e[1] in connected)), None)
        if nxt is None:
            return None
        chosen.append(nxt)
        connected |= {nxt[0], nxt[1]}
    chosen += [e for e in pool if e not in chosen and rng.random() < 0.3]
    doors = []
    for i, j, axis, coord, lo, hi in chosen:
        types_ij = {rooms[i].room_type, rooms[j].room_type}
        width = 1.75 if types_ij == {"LivingRoom", "Kitchen"} and rng.random() < 0.6 else 1.0
        width = min(width, snap(hi - lo - 0.5))
        start = snap(float(rng.uniform(lo + 0.25, hi - 0.25 - width)))
        doors.append(Doorway(axis, coord, start, start + width, (rooms[i].name, rooms[j].name)))
    return rooms, doors


def _corridors(
    rooms: list[Room], doors: list[Doorway], rng: np.random.Generator, width: float = 0.75
) -> list[list[tuple[float, float]]]:
    """Walkways kept free of furniture between the doorways of each room (L-shaped, elbow side
    random), so that furniture never cuts a room on the way from one door to another in two."""
    out = []
    for name in sorted({r.name for r in rooms}):
        rects = [r for r in rooms if r.name == name]
        pts = []
        for d in doors:
            if name not in d.rooms:
                continue
            cx, cz = d.center()
            # Step 0.45 m from the doorway into this room.
            inside = [
                (cx + sx * 0.45, cz + sz * 0.45) for sx, sz in ((1, 0), (-1, 0), (0, 1), (0, -1))
            ]
            for px, pz in inside:
                if any(r.x0 < px < r.x1 and r.z0 < pz < r.z1 for r in rects):
                    pts.append((px, pz))
                    break
        for (ax, az), (bx, bz) in zip(pts, pts[1:], strict=False):
            ex, ez = (bx, az) if rng.random() < 0.5 else (ax, bz)  # the elbow
            for (x0, z0), (x1, z1) in (((ax, az), (ex, ez)), ((ex, ez), (bx, bz))):
                cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
                out.append(rect_corners(cx, cz, abs(x1 - x0) + width, abs(z1 - z0) + width, 0.0))
    return out


LANDMARKS = tuple(c for c in ROBOTHOR_CATEGORIES if c not in ROBOTHOR_TARGETS)
FLOOR_TARGETS = ("BaseballBat", "BasketBall", "GarbageCan")


def _furnish_apartment(b: Builder, rooms: list[Room]) -> bool:
    # Big, constrained rooms first; ties by name (never by set order, which is not stable).
    rank = {"LivingRoom": 0, "Kitchen": 1, "Bedroom": 2, "Office": 3}
    names = sorted({r.name for r in rooms}, key=lambda n: (rank.get(b.room_types[n], 9), n))
    for r in names:
        if not RECIPES[b.room_types[r]](b, r, key=b.room_types[r], apartment=True):
            b.reject = f"recipe {b.room_types[r]}"
            return False
    return _ensure_landmarks(b)


def _ensure_landmarks(b: Builder) -> bool:
    """Place the landmark categories and floor targets a recipe did not (or that were pruned)."""
    rank = {"LivingRoom": 0, "Kitchen": 1, "Bedroom": 2, "Office": 3}
    names = sorted(set(b.room_types), key=lambda n: (rank.get(b.room_types[n], 9), n))
    have = {o.type for o in b.objects}
    by_type: dict[str, str] = {}
    for r in names:
        by_type.setdefault(b.room_types[r], r)
    # Landmarks a recipe did not place go where they make sense, in this order of preference.
    where = {"Desk": ["Office", "Bedroom", "LivingRoom"], "Shelf": ["Office", "LivingRoom", "Bedroom"],
             "DiningTable": ["Kitchen", "LivingRoom"], "ArmChair": ["LivingRoom", "Bedroom", "Office"],
             "Dresser": ["Bedroom", "LivingRoom"], "SideTable": ["Bedroom", "LivingRoom"]}  # fmt: skip

    for t in LANDMARKS:
        if t in have:
            continue
        placed = None
        for rt in where.get(t, []):
            if rt not in by_type:
                continue
            room = by_type[rt]
            if t == "Desk":
                placed = desk_set(b, room)
            elif t == "DiningTable":
                placed = dining_set(b, room, clearance=0.6, fallback=True)
            else:
                placed = b.against_wall(t, fsize(t, b.rng), room, receptacle=True)
            if placed is not None:
                break
        if placed is None:
            b.reject = f"landmark {t}"
            return False
    for t in FLOOR_TARGETS:
        prefs = {
            "BaseballBat": ["Bedroom", "Office", "LivingRoom"],
            "BasketBall": ["Bedroom", "Office", "LivingRoom"],
            "GarbageCan": ["Kitchen", "Office", "LivingRoom"],
        }[t]
        if t in have:
            continue

        if not any(rt in by_type and floor_small(b, by_type[rt], t) is not None for rt in prefs):
            b.reject = f"floor {t}"
            return False
    return True


def _robothor_scene(name: str, seed: int, shift: str | None, sh: Shift | None) -> Scene:
    split = robothor_split_of(name)
    rng = rng_for(name, seed, "layout")
    result = None
    attempts = 0
    rejects: dict[str, int] = {}
    for attempt in range(1, MAX_ATTEMPTS + 1):
        attempts = attempt
        planned = _apartment_plan(rng)
        if planned is None:
            rejects["plan"] = rejects.get("plan", 0) + 1
            continue
        rooms, doors = planned
        plan = FloorPlan(rooms, doors)
        b = Builder(plan, {r.name: r.room_type for r in rooms}, rng)
        for dw in doors:
            cx, cz = dw.center()
            length = dw.hi - dw.lo + 0.3
            # Keep a passage through the doorway: no furniture 0.65 m either side of it.
            b.keepouts.append(
                rect_corners(cx, cz, 1.3, length, 0.0)
                if dw.axis == "x"
                else rect_corners(cx, cz, length, 1.3, 0.0)
            )
        b.keepouts += _corridors(rooms, doors, rng)
        if not _furnish_apartment(b, rooms):
            rejects[b.reject] = rejects.get(b.reject, 0) + 1
            continue
        reach, ok = _prune_unreachable(b, plan)
        pruned = not all(t in b.types() for t in (*LANDMARKS, *FLOOR_TARGETS))
        # Something was pruned as out of reach: put it elsewhere and check again.
        if ok and pruned and _ensure_landmarks(b):
            reach, ok = _prune_unreachable(b, plan)
        have = {o.type for o in b.objects}
        missing = [t for t in (*LANDMARKS, *FLOOR_TARGETS) if t not in have]
        if ok and not missing:
            result = (b, reach, doors)
            break
        why = "must-have out of reach" if not ok else f"pruned {missing[0]}"
        rejects[why] = rejects.get(why, 0) + 1
    if result is None:
        raise RuntimeError(
            f"{name}: no valid apartment in {MAX_ATTEMPTS} attempts (seed {seed}; rejected: {rejects}); please report"
        )
    b, reach, doors = result
    names = sorted({r.name for r in b.plan.rooms})
    wall_colors = {n: _wall_color(b.rng) for n in names}
    for n in names:
        door_runs = []
        for dw in doors:
            if n in dw.rooms:
                for run in b.runs(n):
                    if (
                        run.axis == dw.axis
                        and abs(run.coord - dw.coord) < 1e-6
                        and (abs(run.a - dw.hi) < 1e-6 or abs(run.b - dw.lo) < 1e-6)
                    ):
                        edge = run.a if abs(run.a - dw.hi) < 1e-6 else run.b
                        door_runs.append((run, edge, 0.0))
        wall_decor(b, n, b.room_types[n], door_runs)
    arr = np.array(reach, dtype=np.float64).reshape(-1, 2)
    objects_rng = rng_for(name, seed, "objects")
    required = set(ROBOTHOR_TARGETS)
    _small_objects(b, objects_rng, arr, sh, "RoboThor", names, required, ROBOTHOR_TARGETS)
    _targets_visible(b, arr, ROBOTHOR_TARGETS)
    floors = {n: _floor_colors(b.rng, b.room_types[n]) for n in names}
    rooms = [
        Room(r.name, r.room_type, r.x0, r.z0, r.x1, r.z1, floors[r.name]) for r in b.plan.rooms
    ]
    extra = {
        "doors": [
            {"axis": d.axis, "coord": d.coord, "lo": d.lo, "hi": d.hi, "rooms": list(d.rooms)}
            for d in doors
        ],
        "rejected_attempts": rejects,
    }
    return Scene(
        name=name,
        family="robothor",
        room_type="Apartment",
        split=split,
        seed=seed,
        rooms=rooms,
        walls=b.plan.walls(wall_colors),
        objects=b.objects,
        reachable=reach,
        shift=shift,
        meta=_meta(b, attempts, extra),
    )
