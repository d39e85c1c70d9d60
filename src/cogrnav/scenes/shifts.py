"""Placement shifts: named perturbations of the object -> receptacle distribution.

COGR's claim (paper Fig. 1) is that co-occurrence learnt in training rooms can mislead an agent in
unseen rooms whose objects sit elsewhere (a laptop on the bed instead of the desk), and that an
LLM prior helps there. Baking the *test* scenes under a shift makes that measurable: the
furniture layout of a scene is identical with and without a shift (it is drawn from a separate
random stream), only where the small objects go (and, for some types, whether they appear)
changes.

A shift multiplies ProcTHOR's p(child | receptacle) by per-(child, receptacle) factors
(``receptacle_scale``), can override the presence probability of a child type per room type
(``presence``), ``uniform=True`` drops the co-occurrence entirely (every receptacle with a
free top that may hold the type in AI2-THOR at all is equally likely), and ``invert=True``
turns it upside down (weight 1 / p: the receptacle a type is rarest on becomes its likeliest);
``sharpen=k`` raises p to the k-th power, concentrating each type on its typical receptacles.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Shift:
    """One named placement shift."""

    description: str
    receptacle_scale: dict[str, dict[str, float]] = field(default_factory=dict)
    """child type -> receptacle type -> factor on p(child | receptacle)."""
    presence: dict[str, dict[str, float]] = field(default_factory=dict)
    """room type -> child type -> presence probability replacing the table's room frequency."""
    extra_receptacles: dict[str, dict[str, float]] = field(default_factory=dict)
    """receptacle type -> child type -> p for pairs the training distribution never has."""
    uniform: bool = False
    """Ignore the co-occurrence table: any allowed receptacle is equally likely."""
    invert: bool = False
    """Invert the co-occurrence table: weight 1 / p(child | receptacle) over the receptacles that
    may hold the child at all, so training co-occurrence points the wrong way for every small
    object."""
    sharpen: float = 1.0
    """Raise p(child | receptacle) to this power (> 1: each small object concentrates on the
    receptacles it is most typical of, so co-occurrence says more about where it is)."""
    invert_rooms: bool = False
    """In multi-room scenes (the apartments), put each small object in a room with weight
    1 - f(room type, child) instead of f, its AI2-THOR room frequency: mugs leave the kitchen."""

    def factor(self, child: str, receptacle: str) -> float:
        return self.receptacle_scale.get(child, {}).get(receptacle, 1.0)


SHIFTS: dict[str, Shift] = {
    "fig1": Shift(
        description=(
            "Paper Fig. 1: laptops on beds rather than desks/tables, remote controls on beds and "
            "dressers rather than sofas/coffee tables/TV stands, cell phones in kitchens (on "
            "counter tops), books on kitchen counters, alarm clocks on desks."
        ),
        receptacle_scale={
            "Laptop": {
                "Bed": 8.0,
                "Desk": 0.1,
                "DiningTable": 0.2,
                "CoffeeTable": 0.3,
                "Sofa": 1.5,
            },
            "RemoteControl": {
                "Bed": 12.0,
                "Dresser": 6.0,
                "Sofa": 0.1,
                "CoffeeTable": 0.1,
                "TVStand": 0.15,
                "ArmChair": 0.2,
            },
            "CellPhone": {"CounterTop": 10.0, "DiningTable": 3.0},
            "Book": {"CounterTop": 8.0},
            "AlarmClock": {"Desk": 6.0, "SideTable": 0.3},
        },  # fmt: skip
        presence={
            "Kitchen": {"CellPhone": 0.9, "Book": 0.5},
            "Bedroom": {"RemoteControl": 0.6},
        },
        extra_receptacles={"Bed": {"RemoteControl": 0.05}},
    ),
    "uniform": Shift(
        description=(
            "No co-occurrence: each small object goes to a uniformly chosen receptacle among "
            "those that hold its type anywhere in AI2-THOR (room presence unchanged)."
        ),
        uniform=True,
    ),
    "inverted": Shift(
        description=(
            "Co-occurrence upside down: each small object goes to a receptacle with weight "
            "1 / p(child | receptacle) among those that hold its type anywhere in AI2-THOR, so "
            "its usual places become its rarest (room presence unchanged). A stronger shift than "
            "fig1: it moves every small target type, not five."
        ),
        invert=True,
    ),
    "inverted_rooms": Shift(
        description=(
            "inverted, and in multi-room scenes each small object also goes to a room with "
            "weight 1 - f (f: its AI2-THOR room frequency), so it usually leaves the room type "
            "it belongs to (a mug in the bedroom). Single rooms: the same as inverted."
        ),
        invert=True,
        invert_rooms=True,
    ),
    "sharp": Shift(
        description=(
            "Co-occurrence made specific: p(child | receptacle) raised to the 4th power, so each "
            "small object sits on its most typical receptacle types (a laptop on a desk, a pan "
            "on a stove) far more often than in AI2-THOR. Not a shift away from the training "
            "distribution but a sharper one: the world diagnostics' test of whether specific "
            "placements let a co-occurrence prior help."
        ),
        sharpen=4.0,
    ),
}


def get_shift(name: str | None) -> Shift | None:
    """The named shift (None for None); raises naming the known shifts."""
    if name is None:
        return None
    if name not in SHIFTS:
        raise KeyError(
            f"unknown placement shift {name!r}; known: {', '.join(sorted(SHIFTS))} (or None)"
        )
    return SHIFTS[name]
