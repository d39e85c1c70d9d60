"""The co-occurrence prior M (paper Eq. 1) as a file: targets x categories in [-1, 1] + provenance.

File format ``cogrnav-prior/1`` (JSON, see docs/commonsense.md)::

    {"format": "cogrnav-prior/1",
     "targets":    ["AlarmClock", ...],          # T CamelCase type names, row order
     "categories": ["AlarmClock", ...],          # C CamelCase type names, column order
     "matrix":     [[m_00, ..., m_0C-1], ...],   # (T, C), each in [-1, 1], no NaN
     "provenance": {"source": "llm" | "embedding" | "scenes" | "uniform" | "shuffled",
                    "label": ..., ...}}

Row ``p`` is the co-occurrence embedding ``m_p`` of target ``p``. Training never queries an LLM: it
reads this file (``--prior FILE``) and calls :meth:`Prior.aligned` to get the rows/columns in the
order of its dataset family.
"""

from __future__ import annotations

import copy
import json
import math
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cogrnav.categories import Family
from cogrnav.offline.io import write_json_atomic

FORMAT = "cogrnav-prior/1"
SOURCES = ("llm", "embedding", "scenes", "uniform", "shuffled")
_NAME_RE = re.compile(r"^[A-Z][A-Za-z0-9]*$")
# Values are stored with 6 decimals; allow that much slack before calling a value out of range.
_RANGE_TOL = 1e-5


class PriorError(ValueError):
    """A prior file or object is malformed; the message names the file and the field."""


@dataclass
class Prior:
    """Co-occurrence matrix M (Eq. 1): ``matrix[t, c]`` = how likely target ``targets[t]`` is found
    near category ``categories[c]``, in [-1, 1] (positive likelihood minus negative likelihood)."""

    targets: list[str]
    categories: list[str]
    matrix: np.ndarray  # (T, C) float32 in [-1, 1]
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.targets = list(self.targets)
        self.categories = list(self.categories)
        self.matrix = np.asarray(self.matrix, dtype=np.float32)
        # Provenance is checked on save/load, so code may build a Prior first and describe it later.
        _validate(self, where="Prior", check_provenance=False)

    @property
    def label(self) -> str:
        """Human-readable description of where the matrix came from."""
        return str(self.provenance.get("label", self.provenance.get("source", "?")))

    def aligned(self, family: Family) -> np.ndarray:
        """The matrix reordered to ``family.targets`` x ``family.categories``: (T_f, C_f) float32.

        Raises :class:`PriorError` naming every target/category of the family that the prior
        lacks (rebuild the prior for that family with ``cogrnav commonsense --family ...``).
        """
        missing_t = [t for t in family.targets if t not in self.targets]
        missing_c = [c for c in family.categories if c not in self.categories]
        if missing_t or missing_c:
            parts = []
            if missing_t:
                parts.append(f"targets {missing_t}")
            if missing_c:
                parts.append(f"categories {missing_c}")
            raise PriorError(
                f"prior ({self.label}) lacks the {family.name} family's {' and '.join(parts)}; "
                f"build one with `cogrnav commonsense --family {family.name} --out FILE`"
            )
        rows = [self.targets.index(t) for t in family.targets]
        cols = [self.categories.index(c) for c in family.categories]
        return np.ascontiguousarray(self.matrix[np.ix_(rows, cols)], dtype=np.float32)

    def row(self, target: str) -> np.ndarray:
        """Co-occurrence embedding m_p of one target: (C,) float32."""
        if target not in self.targets:
            raise PriorError(f"prior ({self.label}) has no target {target!r}")
        return self.matrix[self.targets.index(target)].copy()

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "targets": self.targets,
            "categories": self.categories,
            "matrix": [[round(float(v), 6) for v in r] for r in self.matrix],
            "provenance": self.provenance,
        }


def _check_names(names: Any, fld: str, where: str) -> None:
    if not isinstance(names, list) or not names:
        raise PriorError(f"{where}: field {fld!r} must be a non-empty list of type names")
    for n in names:
        if not isinstance(n, str) or not _NAME_RE.match(n):
            raise PriorError(
                f"{where}: field {fld!r} holds {n!r}; names must be CamelCase AI2-THOR type "
                f"names such as 'CellPhone' (not natural language like 'cell phone')"
            )
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PriorError(f"{where}: field {fld!r} repeats {dup}")


def _validate(prior: Prior, where: str, check_provenance: bool = True) -> None:
    _check_names(prior.targets, "targets", where)
    _check_names(prior.categories, "categories", where)
    m = prior.matrix
    want = (len(prior.targets), len(prior.categories))
    if m.ndim != 2 or m.shape != want:
        raise PriorError(
            f"{where}: field 'matrix' has shape {m.shape}, expected {want} "
            f"(len(targets), len(categories))"
        )
    if not np.all(np.isfinite(m)):
        bad = np.argwhere(~np.isfinite(m))[0]
        raise PriorError(
            f"{where}: field 'matrix' holds a NaN/inf at "
            f"[{prior.targets[bad[0]]}, {prior.categories[bad[1]]}]"
        )
    lo, hi = float(m.min()), float(m.max())
    if lo < -1 - _RANGE_TOL or hi > 1 + _RANGE_TOL:
        bad = np.argwhere((m < -1 - _RANGE_TOL) | (m > 1 + _RANGE_TOL))[0]
        raise PriorError(
            f"{where}: field 'matrix' value {float(m[bad[0], bad[1]])} at "
            f"[{prior.targets[bad[0]]}, {prior.categories[bad[1]]}] is outside [-1, 1]"
        )
    np.clip(m, -1.0, 1.0, out=m)
    if not isinstance(prior.provenance, dict):
        raise PriorError(f"{where}: field 'provenance' must be an object")
    if not check_provenance:
        return
    src = prior.provenance.get("source")
    if src not in SOURCES:
        raise PriorError(
            f"{where}: field 'provenance.source' is {src!r}, expected one of {list(SOURCES)}"
        )


def load_prior(path: str | Path) -> Prior:
    """Read and validate a ``cogrnav-prior/1`` file (shape, range, NaN, names, provenance)."""
    path = Path(path)
    where = str(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise PriorError(
            f"{where}: no such prior file; build one with `cogrnav commonsense --out {path}`"
        ) from None
    except json.JSONDecodeError as e:
        raise PriorError(f"{where}: not valid JSON ({e})") from None
    if not isinstance(d, dict):
        raise PriorError(f"{where}: top level must be a JSON object")
    if d.get("format") != FORMAT:
        raise PriorError(f"{where}: field 'format' is {d.get('format')!r}, expected {FORMAT!r}")
    for key in ("targets", "categories", "matrix", "provenance"):
        if key not in d:
            raise PriorError(f"{where}: missing field {key!r}")
    raw = d["matrix"]
    if not isinstance(raw, list) or not all(isinstance(r, list) for r in raw):
        raise PriorError(f"{where}: field 'matrix' must be a list of rows (lists of numbers)")
    lens = {len(r) for r in raw}
    if len(lens) > 1:
        raise PriorError(f"{where}: field 'matrix' rows have different lengths {sorted(lens)}")
    for i, r in enumerate(raw):
        for j, v in enumerate(r):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise PriorError(f"{where}: field 'matrix'[{i}][{j}] is {v!r}, not a number")
            if isinstance(v, float) and math.isnan(v):
                raise PriorError(f"{where}: field 'matrix'[{i}][{j}] is NaN")
    targets, categories = d["targets"], d["categories"]
    _check_names(targets, "targets", where)
    _check_names(categories, "categories", where)
    matrix = np.asarray(raw, dtype=np.float32).reshape(len(raw), -1 if raw else 0)
    prior = Prior.__new__(Prior)
    prior.targets, prior.categories = list(targets), list(categories)
    prior.matrix, prior.provenance = matrix, d["provenance"]
    _validate(prior, where)
    return prior


def save_prior(prior: Prior, path: str | Path) -> None:
    """Write ``prior`` atomically (a killed process never leaves half a file)."""
    _validate(prior, str(path))
    write_json_atomic(path, prior.to_json(), indent=1)


def uniform_prior(targets: list[str], categories: list[str]) -> Prior:
    """All-zero M (no commonsense preference), for ablations."""
    return Prior(
        targets,
        categories,
        np.zeros((len(targets), len(categories)), np.float32),
        {
            "source": "uniform",
            "label": "uniform (all zeros; no commonsense, for ablations)",
            "stand_in": False,
            "formula": "M = 0",
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
        },
    )


def shuffled_prior(prior: Prior, seed: int = 0) -> Prior:
    """``prior`` with its rows permuted across targets: same values, wrong target-object relations.

    An ablation beyond the paper (a Table III-like row): does COGR use *which* objects go with
    which target, or only the statistics of M's values? Row ``i`` of the result is row
    ``permutation[i]`` of ``prior``, for a seeded derangement (``numpy.random.default_rng(seed)``
    permutations drawn until no target keeps its own row), so every target gets another target's
    co-occurrence embedding. ``targets`` and ``categories`` are unchanged, and so is every column
    as a multiset of values. Raises :class:`PriorError` for a prior with a single target (no
    derangement exists).
    """
    n = len(prior.targets)
    if n < 2:
        raise PriorError(
            f"prior ({prior.label}) has {n} target(s): shuffling its rows needs at least 2"
        )
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    while np.any(perm == np.arange(n)):  # a derangement comes up with probability >= 1/3
        perm = rng.permutation(n)
    matrix = prior.matrix[perm].copy()
    base = copy.deepcopy(prior.provenance)
    changed = int(np.sum(np.any(matrix != prior.matrix, axis=1)))
    family = {"family": base["family"]} if "family" in base else {}
    return Prior(
        prior.targets,
        prior.categories,
        matrix,
        {
            "source": "shuffled",
            "label": f"shuffled rows of {prior.label} (seed {seed}; same values, wrong "
            "target-object relations)",
            "base": base,
            "permutation": [int(i) for i in perm],
            "seed": int(seed),
            "stand_in": bool(base.get("stand_in", False)),
            "formula": "M'[i] = M[permutation[i]] (rows deranged across targets)",
            "rows_changed": changed,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            **family,
        },
    )
