"""Object categories, room types and scene names shared by every stage.

Targets are a subset of the detection categories: a target index is an index into the
family's ``targets`` list; a detection label is an index into its ``categories`` list.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal, get_args

ITHOR_TARGETS: tuple[str, ...] = (
    "AlarmClock", "Book", "Bowl", "CellPhone", "Chair", "CoffeeMachine", "DeskLamp",
    "FloorLamp", "Fridge", "GarbageCan", "Kettle", "Laptop", "LightSwitch", "Microwave",
    "Pan", "Plate", "Pot", "RemoteControl", "Sink", "StoveBurner", "Television", "Toaster",
)  # fmt: skip
# AI2-Thor: the detector sees exactly the 22 target categories (as in the lineage).
ITHOR_CATEGORIES: tuple[str, ...] = ITHOR_TARGETS

ROBOTHOR_TARGETS: tuple[str, ...] = (
    "AlarmClock", "Apple", "BaseballBat", "BasketBall", "Bowl", "GarbageCan",
    "HousePlant", "Laptop", "Mug", "SprayBottle", "Television", "Vase",
)  # fmt: skip
# RoboThor: the 12 targets plus 10 large landmarks, so the graph has context objects.
ROBOTHOR_CATEGORIES: tuple[str, ...] = ROBOTHOR_TARGETS + (
    "ArmChair", "Bed", "CounterTop", "Desk", "DiningTable", "Dresser", "Fridge",
    "Shelf", "Sofa", "TVStand",
)  # fmt: skip

ROOM_TYPES: tuple[str, ...] = ("Kitchen", "LivingRoom", "Bedroom", "Bathroom")
# FloorPlan numbering offset per room type, as in AI2-THOR.
ROOM_OFFSETS: dict[str, int] = {"Kitchen": 0, "LivingRoom": 200, "Bedroom": 300, "Bathroom": 400}


@dataclass(frozen=True)
class Family:
    """A dataset family: which scenes, targets and detection categories it uses."""

    name: str  # "ithor" or "robothor"
    targets: tuple[str, ...]
    categories: tuple[str, ...]

    def target_index(self, name: str) -> int:
        return self.targets.index(name)

    def category_index(self, name: str) -> int:
        return self.categories.index(name)


ITHOR = Family("ithor", ITHOR_TARGETS, ITHOR_CATEGORIES)
ROBOTHOR = Family("robothor", ROBOTHOR_TARGETS, ROBOTHOR_CATEGORIES)
FAMILIES: dict[str, Family] = {"ithor": ITHOR, "robothor": ROBOTHOR}


def natural_name(category: str) -> str:
    """``"CellPhone"`` -> ``"cell phone"``; ``"TVStand"`` -> ``"tv stand"``."""
    words = re.findall(r"[A-Z]+(?=[A-Z][a-z]|$)|[A-Z]?[a-z]+|\d+", category)
    return " ".join(w.lower() for w in words)


def ithor_scene_names(room_type: str) -> list[str]:
    """FloorPlan names of one room type, in number order (30 scenes)."""
    off = ROOM_OFFSETS[room_type]
    return [f"FloorPlan{off + i}" for i in range(1, 31)]


SplitScheme = Literal["contiguous", "odd_even"]
"""How scenes 21-30 of each AI2-Thor room type divide into val and test (1-20 always train):

* ``contiguous`` (default) -- 21-25 val, 26-30 test: the paper's "20 for training, 5 for
  validation, and 5 for testing" as contiguous blocks. The lineage's code (SAVN's
  ``--val_scenes "[21-30]"``, ECCV-VN / HOZ / VTNet / DOA ``loading_scene_list``) evaluates on
  scenes 21-30 as one pool and takes the val/test division from its released episode pickles
  (``test_val_split/{room}_{val|test}*.pkl``), not from code; see docs/paper-mapping.md.
* ``odd_even`` -- odd 21-29 val, even 22-30 test (this project's split before issue 11).
"""

SPLIT_SCHEMES: tuple[str, ...] = get_args(SplitScheme)
DEFAULT_SPLIT_SCHEME: SplitScheme = "contiguous"


def ithor_split_of(index: int, scheme: str = DEFAULT_SPLIT_SCHEME) -> str:
    """Split of the i-th (1..30) scene of a room type under ``scheme`` (:data:`SplitScheme`):
    1-20 train; ``contiguous``: 21-25 val, 26-30 test; ``odd_even``: odd 21-29 val, even test."""
    if not 1 <= index <= 30:
        raise ValueError(f"scene index {index} outside 1..30")
    if scheme not in SPLIT_SCHEMES:
        raise ValueError(f"unknown split scheme {scheme!r}; choose one of {SPLIT_SCHEMES}")
    if index <= 20:
        return "train"
    if scheme == "odd_even":
        return "val" if index % 2 == 1 else "test"
    return "val" if index <= 25 else "test"


def ithor_room_of(scene_name: str) -> tuple[str, int]:
    """``"FloorPlan203"`` -> ``("LivingRoom", 3)``."""
    m = re.fullmatch(r"FloorPlan(\d+)", scene_name)
    if not m:
        raise ValueError(f"not an AI2-Thor-like scene name: {scene_name!r}")
    num = int(m.group(1))
    for room, off in ROOM_OFFSETS.items():
        if off < num <= off + 30:
            return room, num - off
    raise ValueError(f"scene number out of range: {scene_name!r}")


ROBOTHOR_SPLITS: dict[str, int] = {"train": 60, "val": 5, "test": 10}


def robothor_scene_names(split: str) -> list[str]:
    """RoboThor-like apartment names: ``Train_1_1`` ... as in RoboTHOR (12 layouts x 5 variants
    for train, ``Val_1_1``... for val, ``Test_1_1``... for test)."""
    n = ROBOTHOR_SPLITS[split]
    prefix = split.capitalize()
    return [f"{prefix}_{i // 5 + 1}_{i % 5 + 1}" for i in range(n)]


def robothor_split_of(scene_name: str) -> str:
    """``"Train_1_1"`` (ours) or ``"FloorPlan_Train1_3"`` (RoboTHOR's) -> ``"train"``."""
    name = scene_name.removeprefix("FloorPlan_")
    head = re.split(r"[_\d]", name, maxsplit=1)[0].lower()
    if head not in ROBOTHOR_SPLITS:
        raise ValueError(f"not a RoboThor-like scene name: {scene_name!r}")
    return head


def object_type(object_id: str) -> str:
    """AI2-THOR object ids are ``"Type|+x.xx|+y.yy|+z.zz"``: the type is before the first ``|``."""
    return object_id.split("|", 1)[0]


def make_object_id(obj_type: str, x: float, y: float, z: float) -> str:
    return f"{obj_type}|{x:+.2f}|{y:+.2f}|{z:+.2f}"
