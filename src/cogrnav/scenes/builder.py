"""Placing objects into a floor plan: furniture against walls / in the open, wall-mounted objects,
and small objects on receptacle tops drawn from the ProcTHOR co-occurrence table.

Conventions (see ``SceneObject``): ``size`` is (width along local x, height, depth along local
z); the object's *front* is its local +z, so ``yaw`` is the heading its front faces. Furniture
against a wall gets the heading of the wall's inward normal, i.e. its back touches the wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cogrnav.categories import make_object_id
from cogrnav.scenes import table
from cogrnav.scenes.geometry import (
    FloorPlan,
    WallRun,
    box_distance,
    footprints_overlap,
    rect_corners,
)
from cogrnav.scenes.model import SceneObject
from cogrnav.scenes.palette import instance_color
from cogrnav.scenes.shifts import Shift

WALL_T = 0.1  # wall thickness (m)
VIEW_RADIUS = 1.3  # every target must lie within this xz distance of a reachable point

# Television is a floor object in ProcTHOR's annotations but in AI2-THOR living rooms it stands
# on a TV stand, dresser or side table, or hangs on the wall; ProcTHOR's receptacle table has no
# row for it, so these weights are ours.
TELEVISION_ON: dict[str, float] = {
    "TVStand": 1.0,
    "Dresser": 0.5,
    "SideTable": 0.1,
    "ShelvingUnit": 0.2,
    "Shelf": 0.2,
}
# Receptacles whose children may overhang (a pan is wider than one stove burner).
OVERHANG_OK = {"StoveBurner"}
# Objects whose front faces the same way as the receptacle's front (appliances, screens).
FRONT_FACING = {
    "Microwave",
    "Toaster",
    "CoffeeMachine",
    "Television",
    "Laptop",
    "AlarmClock",
    "DeskLamp",
}
# Wall-mounted targets nothing on a counter may stand in front of (a painting or a window behind
# a kettle is fine; a light switch hidden behind a coffee machine could never be seen).
KEEP_CLEAR = {"LightSwitch", "Television"}
# Receptacles that hold at most one child.
SINGLE_CHILD = {"StoveBurner"}


def heading_vec(h: float) -> tuple[float, float]:
    """Unit (x, z) vector of a heading in degrees (0 = +z, 90 = +x)."""
    r = math.radians(h)
    return (math.sin(r), math.cos(r))


def side_vec(h: float) -> tuple[float, float]:
    """World direction of an object's local +x for yaw h (see SceneObject.corners_xz)."""
    r = math.radians(h)
    return (math.cos(r), -math.sin(r))


def _aabb(corners: list[tuple[float, float]]) -> tuple[float, float, float, float]:
    xs = [p[0] for p in corners]
    zs = [p[1] for p in corners]
    return (min(xs), min(zs), max(xs), max(zs))


def _is_aligned(c: list[tuple[float, float]]) -> bool:
    """Footprint edges parallel to the axes (yaw a multiple of 90 deg)."""
    return abs(c[0][0] - c[1][0]) < 1e-6 or abs(c[0][1] - c[1][1]) < 1e-6


def _boxes_near(
    a: tuple[float, float, float, float], b: tuple[float, float, float, float], margin: float
) -> bool:
    """Axis-aligned boxes closer than ``margin`` (overlapping when margin is 0)."""
    return (
        a[0] < b[2] + margin - 1e-6
        and b[0] < a[2] + margin - 1e-6
        and a[1] < b[3] + margin - 1e-6
        and b[1] < a[3] + margin - 1e-6
    )


def top_y(o: SceneObject) -> float:
    return o.center[1] + o.size[1] / 2


@dataclass
class Builder:
    """Accumulates the objects of one scene while keeping them collision-free."""

    plan: FloorPlan
    room_types: dict[str, str]  # room name -> room type
    rng: np.random.Generator  # layout stream (furniture, wall objects)
    objects: list[SceneObject] = field(default_factory=list)
    keepouts: list[list[tuple[float, float]]] = field(default_factory=list)  # no furniture here
    wall_slot: dict[str, tuple[WallRun, float]] = field(default_factory=dict)  # id -> (run, u)
    room_of: dict[str, str] = field(default_factory=dict)  # id -> room name
    log: list[dict[str, Any]] = field(default_factory=list)
    reject: str = ""  # why the recipe gave up (diagnostics for the retry loop)
    _ids: set[str] = field(default_factory=set)
    _wall_quads: list[list[tuple[float, float]]] = field(default_factory=list)
    _corners: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    # Keep-clear volumes in front of wall-mounted objects: (footprint, bottom y); small objects
    # on counters must not stand in them, or they would hide a light switch or a painting.
    _wall_keep: list[tuple[list[tuple[float, float]], float]] = field(default_factory=list)
    _boxes: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    _wall_boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    _wall_arr: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def __post_init__(self) -> None:
        for w in self.plan.walls({}):
            dx, dz = w.x1 - w.x0, w.z1 - w.z0
            length = math.hypot(dx, dz)
            cx, cz = (w.x0 + w.x1) / 2, (w.z0 + w.z1) / 2
            yaw = math.degrees(math.atan2(dx, dz))  # slab's local z along the wall
            self._wall_quads.append(rect_corners(cx, cz, WALL_T, length, yaw))
            self._wall_boxes.append(_aabb(self._wall_quads[-1]))
        # (W, 4) xmin, zmin, xmax, zmax of the wall slabs, for a vectorised first test.
        self._wall_arr = np.array(self._wall_boxes, dtype=np.float64).reshape(-1, 4)

    # ---------------------------------------------------------------- objects
    def add(
        self,
        obj_type: str,
        center: tuple[float, float, float],
        size: tuple[float, float, float],
        yaw: float,
        room: str,
        *,
        rng: np.random.Generator | None = None,
        parent: SceneObject | None = None,
        receptacle: bool = False,
        on_wall: bool = False,
        on_floor: bool = True,
        how: str = "",
    ) -> SceneObject:
        """Create the object with a unique AI2-THOR-style id and a category colour."""
        x, y, z = (round(float(v), 3) for v in center)
        oid = make_object_id(obj_type, x, y, z)
        while oid in self._ids:  # two instances within 5 mm: nudge so the id stays positional
            x = round(x + 0.01, 3)
            oid = make_object_id(obj_type, x, y, z)
        self._ids.add(oid)
        o = SceneObject(
            object_id=oid,
            type=obj_type,
            center=(x, y, z),
            size=tuple(round(float(s), 3) for s in size),  # type: ignore[arg-type]
            yaw=round(float(yaw) % 360, 2),
            color=instance_color(obj_type, rng if rng is not None else self.rng),
            parent=parent.object_id if parent is not None else None,
            receptacle=receptacle,
            on_wall=on_wall,
            on_floor=on_floor,
        )
        self.objects.append(o)
        self.room_of[oid] = room
        self.log.append(
            {
                "id": oid,
                "on": parent.object_id if parent else ("wall" if on_wall else "floor"),
                "room": room,
                "how": how,
            }
        )
        return o

    def remove(self, o: SceneObject) -> None:
        """Drop an object and everything standing on it."""
        doomed = {o.object_id}
        changed = True
        while changed:
            changed = False
            for c in self.objects:
                if c.parent in doomed and c.object_id not in doomed:
                    doomed.add(c.object_id)
                    changed = True
        self.objects = [c for c in self.objects if c.object_id not in doomed]
        for d in doomed:
            self._corners.pop(d, None)
            self._boxes.pop(d, None)
        self.log = [e for e in self.log if e["id"] not in doomed]
        self._ids -= doomed

    def object(self, object_id: str) -> SceneObject:
        for o in self.objects:
            if o.object_id == object_id:
                return o
        raise KeyError(f"no object {object_id!r}")

    def floor_objects(self) -> list[SceneObject]:
        return [o for o in self.objects if o.on_floor and o.parent is None and not o.on_wall]

    def in_room(self, room: str) -> list[SceneObject]:
        return [o for o in self.objects if self.room_of[o.object_id] == room]

    def types(self) -> set[str]:
        return {o.type for o in self.objects}

    def has(self, room: str, obj_type: str) -> list[SceneObject]:
        return [o for o in self.in_room(room) if o.type == obj_type]

    # ---------------------------------------------------------------- floor
    def floor_free(
        self,
        room: str,
        corners: list[tuple[float, float]],
        margin: float = 0.02,
        ignore: tuple[str, ...] = (),
        keepouts: bool = True,
    ) -> bool:
        """Footprint inside ``room``, clear of walls, door zones and other floor objects."""
        cx = sum(p[0] for p in corners) / 4
        cz = sum(p[1] for p in corners) / 4
        for px, pz in [*corners, (cx, cz)]:
            # Corners pulled 1 cm towards the centre so a footprint flush with a wall counts as in.
            qx, qz = px + 0.01 * np.sign(cx - px), pz + 0.01 * np.sign(cz - pz)
            if self.plan.room_at(qx, qz) != room:
                return False
        box = _aabb(corners)
        aligned = _is_aligned(corners)
        # Bounding boxes first (cheap); the exact separating-axis test only for near pairs where
        # one footprint is rotated off the axes (for two axis-aligned ones the boxes are exact).
        wb = self._wall_arr
        near = (
            (wb[:, 0] < box[2] - 1e-6)
            & (box[0] < wb[:, 2] - 1e-6)
            & (wb[:, 1] < box[3] - 1e-6)
            & (box[1] < wb[:, 3] - 1e-6)
        )
        if near.any() and (
            aligned
            or any(
                footprints_overlap(corners, self._wall_quads[int(i)]) for i in np.flatnonzero(near)
            )
        ):
            return False
        if keepouts:
            for q in self.keepouts:
                if _boxes_near(box, _aabb(q), 0.0) and (
                    aligned and _is_aligned(q) or footprints_overlap(corners, q)
                ):
                    return False
        for o in self.objects:
            if o.parent is not None or o.on_wall or not o.on_floor or o.object_id in ignore:
                continue
            oc = self.corners(o)
            if _boxes_near(box, self._boxes[o.object_id], margin) and (
                aligned and _is_aligned(oc) or footprints_overlap(corners, oc, margin)
            ):
                return False
        return True

    def _box(self, o: SceneObject) -> tuple[float, float, float, float]:
        self.corners(o)
        return self._boxes[o.object_id]

    def corners(self, o: SceneObject) -> list[tuple[float, float]]:
        """Cached ``o.corners_xz()`` (objects never move once added)."""
        c = self._corners.get(o.object_id)
        if c is None:
            c = self._corners[o.object_id] = o.corners_xz()
            self._boxes[o.object_id] = _aabb(c)
        return c

    def runs(self, room: str, min_len: float = 0.0) -> list[WallRun]:
        return [r for r in self.plan.wall_runs(room) if r.length >= min_len]

    def against_wall(
        self,
        obj_type: str,
        size: tuple[float, float, float],
        room: str,
        *,
        runs: list[WallRun] | None = None,
        u: float | None = None,
        gap: float = 0.01,
        tries: int = 30,
        corner: bool = False,
        receptacle: bool = False,
        margin: float = 0.05,
        sideways: bool = False,
        how: str = "wall",
    ) -> SceneObject | None:
        """Back against a wall of ``room``; optional fixed ``u`` along the run or a corner spot.
        ``sideways`` puts the object's side against the wall instead (a bed in a small room)."""
        w, h, d = (size[2], size[1], size[0]) if sideways else size
        cands = [
            r
            for r in (runs if runs is not None else self.runs(room))
            if r.length >= w + WALL_T + 0.02
        ]
        if not cands:
            return None
        lengths = np.array([r.length for r in cands])
        for _ in range(tries):
            run = cands[int(self.rng.choice(len(cands), p=lengths / lengths.sum()))]
            lo, hi = run.a + WALL_T / 2 + w / 2 + 0.005, run.b - WALL_T / 2 - w / 2 - 0.005
            if hi < lo:
                continue
            if u is not None:
                uu = float(np.clip(u, lo, hi))
            elif corner:
                uu = lo if self.rng.random() < 0.5 else hi
            else:
                uu = float(self.rng.uniform(lo, hi))
            cx, cz = run.point(uu, WALL_T / 2 + gap + d / 2)
            corners = rect_corners(cx, cz, w, d, run.heading)
            if self.floor_free(room, corners, margin=margin):
                # Sideways: same footprint, object turned 90 deg so its side touches the wall.
                yaw = run.heading + (90.0 if sideways else 0.0)
                o = self.add(
                    obj_type, (cx, h / 2, cz), size, yaw, room, receptacle=receptacle, how=how
                )
                if not sideways:
                    self.wall_slot[o.object_id] = (run, uu)
                return o
            if u is not None:
                break
        return None

    def in_open(
        self,
        obj_type: str,
        size: tuple[float, float, float],
        room: str,
        *,
        clearance: float = 0.6,
        tries: int = 24,
        receptacle: bool = False,
        how: str = "open",
    ) -> SceneObject | None:
        """Free-standing, axis-aligned (yaw 0/90/180/270), ``clearance`` from other floor objects
        and walls so the agent can walk around it."""
        w, h, d = size
        rects = [r for r in self.plan.rooms if r.name == room]
        areas = np.array([(r.x1 - r.x0) * (r.z1 - r.z0) for r in rects])
        for _ in range(tries):
            r = rects[int(self.rng.choice(len(rects), p=areas / areas.sum()))]
            yaw = float(self.rng.choice([0.0, 90.0, 180.0, 270.0]))
            ex, ez = (w, d) if yaw in (0.0, 180.0) else (d, w)
            lo_x, hi_x = r.x0 + ex / 2 + clearance, r.x1 - ex / 2 - clearance
            lo_z, hi_z = r.z0 + ez / 2 + clearance, r.z1 - ez / 2 - clearance
            if hi_x < lo_x or hi_z < lo_z:
                continue
            cx, cz = float(self.rng.uniform(lo_x, hi_x)), float(self.rng.uniform(lo_z, hi_z))
            corners = rect_corners(cx, cz, w, d, yaw)
            if self.floor_free(room, corners, margin=clearance):
                return self.add(
                    obj_type, (cx, h / 2, cz), size, yaw, room, receptacle=receptacle, how=how
                )
        return None

    def relative(
        self,
        ref: SceneObject,
        obj_type: str,
        size: tuple[float, float, float],
        forward: float,
        lateral: float = 0.0,
        yaw_offset: float = 0.0,
        *,
        ignore_ref: bool = False,
        margin: float = 0.03,
        receptacle: bool = False,
        how: str = "",
    ) -> SceneObject | None:
        """Placed relative to ``ref``: ``forward`` metres along its front, ``lateral`` along its
        local +x, yaw = ref yaw + yaw_offset."""
        fx, fz = heading_vec(ref.yaw)
        sx, sz = side_vec(ref.yaw)
        cx = ref.center[0] + fx * forward + sx * lateral
        cz = ref.center[2] + fz * forward + sz * lateral
        yaw = (ref.yaw + yaw_offset) % 360
        room = self.room_of[ref.object_id]
        corners = rect_corners(cx, cz, size[0], size[2], yaw)
        ignore = (ref.object_id,) if ignore_ref else ()
        if not self.floor_free(room, corners, margin=margin, ignore=ignore):
            return None
        o = self.add(
            obj_type,
            (cx, size[1] / 2, cz),
            size,
            yaw,
            room,
            receptacle=receptacle,
            how=how or f"near {ref.type}",
        )
        if ref.object_id in self.wall_slot and abs(forward) < 1e-9:
            run, u = self.wall_slot[ref.object_id]
            self.wall_slot[o.object_id] = (run, u)
        return o

    # ---------------------------------------------------------------- walls
    def on_wall(
        self,
        obj_type: str,
        size: tuple[float, float, float],
        y: float,
        room: str,
        *,
        runs: list[WallRun] | None = None,
        u: float | None = None,
        tries: int = 30,
        rng: np.random.Generator | None = None,
        how: str = "wall-mounted",
    ) -> SceneObject | None:
        """Mounted on a wall at height ``y`` (centre), clear of tall furniture and other
        wall-mounted objects."""
        rng = rng if rng is not None else self.rng
        w, h, d = size
        cands = [
            r
            for r in (runs if runs is not None else self.runs(room))
            if r.length >= w + WALL_T + 0.1
        ]
        if not cands:
            return None
        lengths = np.array([r.length for r in cands])
        for _ in range(tries):
            run = cands[int(rng.choice(len(cands), p=lengths / lengths.sum()))]
            lo, hi = run.a + WALL_T / 2 + w / 2 + 0.05, run.b - WALL_T / 2 - w / 2 - 0.05
            if hi < lo:
                continue
            uu = float(np.clip(u, lo, hi)) if u is not None else float(rng.uniform(lo, hi))
            cx, cz = run.point(uu, WALL_T / 2 + d / 2)
            # Keep-clear volume in front of the mount: 0.35 m deep, from y - h/2 up.
            kx, kz = run.point(uu, WALL_T / 2 + 0.175)
            keep = rect_corners(kx, kz, w + 0.04, 0.35, run.heading)
            bottom, top = y - h / 2, y + h / 2
            clash = False
            for o in self.objects:
                if o.parent is not None and not o.on_wall:
                    continue
                ob, ot = o.center[1] - o.size[1] / 2, o.center[1] + o.size[1] / 2
                if (
                    ot > bottom - 0.03
                    and ob < top + 0.03
                    and footprints_overlap(keep, self.corners(o))
                ):
                    clash = True
                    break
            if not clash:
                o = self.add(
                    obj_type,
                    (cx, y, cz),
                    size,
                    run.heading,
                    room,
                    rng=rng,
                    on_wall=True,
                    on_floor=False,
                    how=how,
                )
                if obj_type in KEEP_CLEAR:
                    self._wall_keep.append((keep, bottom))
                return o
            if u is not None:
                break
        return None

    # ---------------------------------------------------------------- small objects
    def on_top(
        self,
        parent: SceneObject,
        obj_type: str,
        size: tuple[float, float, float],
        rng: np.random.Generator,
        reach: np.ndarray | None,
        tries: int = 12,
        how: str = "",
    ) -> SceneObject | None:
        """Stand the object on ``parent``'s top at a free spot within VIEW_RADIUS of a reachable
        point (``reach`` (P, 2); None skips that check). y = parent top + half height."""
        w, h, d = size
        pw, pd = parent.size[0], parent.size[2]
        siblings = [o for o in self.objects if o.parent == parent.object_id]
        if parent.type in SINGLE_CHILD and siblings:
            return None
        overhang = parent.type in OVERHANG_OK
        for _ in range(tries):
            if obj_type in FRONT_FACING:
                yaw_local = float(rng.uniform(-8, 8))
            else:
                yaw_local = float(rng.choice([0.0, 90.0, 180.0, 270.0]) + rng.uniform(-12, 12))
            if overhang:
                lx, lz = 0.0, 0.0
            else:
                # Extent of the rotated child in the parent frame.
                c, s = (
                    abs(math.cos(math.radians(yaw_local))),
                    abs(math.sin(math.radians(yaw_local))),
                )
                ex, ez = w * c + d * s, w * s + d * c
                mx, mz = (pw - ex) / 2 - 0.02, (pd - ez) / 2 - 0.02
                if mx < 0 or mz < 0:
                    continue  # does not fit in this orientation
                lx, lz = float(rng.uniform(-mx, mx)), float(rng.uniform(-mz, mz))
            fx, fz = heading_vec(parent.yaw)
            sx, sz = side_vec(parent.yaw)
            cx = parent.center[0] + sx * lx + fx * lz
            cz = parent.center[2] + sz * lx + fz * lz
            yaw = parent.yaw + yaw_local
            corners = rect_corners(cx, cz, w, d, yaw)
            box = _aabb(corners)
            child_top = top_y(parent) + h
            if any(
                child_top > bottom and footprints_overlap(corners, keep)
                for keep, bottom in self._wall_keep
            ):
                continue
            if any(
                _boxes_near(box, self._box(o), 0.015)
                and footprints_overlap(corners, self.corners(o), 0.015)
                for o in siblings
            ):
                continue
            if reach is not None and len(reach):
                dist = float(np.hypot(reach[:, 0] - cx, reach[:, 1] - cz).min())
                if dist > VIEW_RADIUS:
                    continue
            return self.add(
                obj_type,
                (cx, top_y(parent) + h / 2, cz),
                size,
                yaw,
                self.room_of[parent.object_id],
                rng=rng,
                parent=parent,
                on_floor=False,
                receptacle=obj_type in ("StoveBurner", "Sink"),
                how=how,
            )
        return None


def nearest_reach(reach: np.ndarray, o: SceneObject) -> float:
    """xz distance from the object's footprint to the nearest reachable point."""
    if len(reach) == 0:
        return math.inf
    return float(box_distance(reach, o).min())


def view_distance(reach: np.ndarray, o: SceneObject) -> float:
    """How far the agent must stay from an object to see it: from the footprint for floor
    furniture (it can walk up to any side), from the centre for small and wall-mounted objects."""
    if len(reach) == 0:
        return math.inf
    if o.on_floor and o.parent is None and not o.on_wall:
        return float(box_distance(reach, o).min())
    return float(np.hypot(reach[:, 0] - o.center[0], reach[:, 1] - o.center[2]).min())


@dataclass
class SmallObjectPlacer:
    """Draws which small objects a room holds and on which receptacle each one goes.

    Presence: the table's room frequency (fraction of AI2-THOR scenes of the room type holding
    the type), or a shift's override. Receptacle: chosen with weight p(child | receptacle type)
    (ProcTHOR, possibly scaled by the shift) times the room affinity of the child for the
    receptacle's room, so co-occurrence in our scenes follows AI2-THOR's.
    """

    builder: Builder
    rng: np.random.Generator  # object stream, independent of the layout stream
    reach: np.ndarray  # (P, 2) reachable points
    shift: Shift | None = None
    protect: frozenset[str] = frozenset()  # types never evicted to make room (the targets)

    def weight(self, child: str, rec: SceneObject, affinity: float) -> float:
        if child == "Television":
            base = TELEVISION_ON.get(rec.type, 0.0)
        else:
            base = table.child_p(rec.type, child)
        s = self.shift
        if s is not None:
            base += s.extra_receptacles.get(table.canonical(rec.type), {}).get(child, 0.0)
            if s.uniform:
                return affinity if base > 0 else 0.0
            if s.invert and base > 0 and child != "Television":
                base = 1.0 / base
            if s.sharpen != 1.0 and base > 0 and child != "Television":
                base = base**s.sharpen
            base *= s.factor(child, table.canonical(rec.type))
        return base * affinity

    def place(
        self,
        child: str,
        receptacles: list[SceneObject],
        affinity: dict[str, float],
        *,
        required: bool = False,
        how: str = "",
    ) -> SceneObject | None:
        """Put one ``child`` on one of ``receptacles`` (weights as in the class doc); with
        ``required`` fall back to any receptacle top that fits."""
        b = self.builder
        size = table.sample_size(child, self.rng)
        w = np.array(
            [self.weight(child, r, affinity.get(b.room_of[r.object_id], 0.0)) for r in receptacles]
        )
        order: list[int] = []
        cand = w.copy()
        while cand.sum() > 0 and len(order) < 5:
            i = int(self.rng.choice(len(cand), p=cand / cand.sum()))
            order.append(i)
            cand[i] = 0.0
        for i in order:
            o = b.on_top(
                receptacles[i],
                child,
                self._fit(child, size, receptacles[i]),
                self.rng,
                self.reach,
                how=how or f"p={w[i]:.3f}",
            )
            if o is not None:
                return o
        if required:
            for i in self.rng.permutation(len(receptacles)):
                r = receptacles[int(i)]
                if r.type in SINGLE_CHILD:
                    continue
                o = b.on_top(
                    r,
                    child,
                    self._fit(child, size, r),
                    self.rng,
                    self.reach,
                    how="fallback (required)",
                )
                if o is not None:
                    return o
            # Still no room: clear distractors (never targets) off the likeliest receptacles.
            for i in [*order, *(int(k) for k in self.rng.permutation(len(receptacles)))]:
                r = receptacles[i]
                if r.type in SINGLE_CHILD:
                    continue
                # Fixtures (sink, stove burners) are receptacles themselves and stay.
                evictable = [
                    o
                    for o in b.objects
                    if o.parent == r.object_id and not o.receptacle and o.type not in self.protect
                ]
                for sib in evictable:
                    b.remove(sib)
                    o = b.on_top(
                        r,
                        child,
                        self._fit(child, size, r),
                        self.rng,
                        self.reach,
                        how="fallback (required, made room)",
                    )
                    if o is not None:
                        return o
        return None

    @staticmethod
    def _fit(
        child: str, size: tuple[float, float, float], parent: SceneObject
    ) -> tuple[float, float, float]:
        """A television is chosen to fit the furniture it stands on (as a household would)."""
        if child != "Television":
            return size
        w = min(size[0], parent.size[0] - 0.06)
        d = min(size[2], parent.size[2] - 0.06)
        if w < 0.6:
            return size
        return (w, size[1] * w / size[0], d)
