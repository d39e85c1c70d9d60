"""Fingerprints of what produced a cached result (issue 11, "Integrity of the reports").

Every cached result this project reuses records what produced it, and is reused only when that
is unchanged; otherwise it is recomputed or refused with a message naming what changed:

* ``cogrnav select``: each ``RUN/eval/{split}_{ckpt}.jsonl`` has ``{split}_{ckpt}.inputs.json``
  beside it (checkpoint sha256, dataset, split, episode list, evaluation cap), and
  ``eval/summary.json`` an ``inputs`` record (every checkpoint's sha256, episodes, cap);
* ``cogrnav run``: a built prior has ``PRIOR.inputs.json`` (source, family, dataset); a finished or
  resumable run is compared with the run the command would start (config, dataset, prior sha256);
* ``cogrnav bake``: every ``{scene}/.stages/{stage}.done`` marker and ``dataset.json``'s stage
  record carry the stage's ``fingerprint`` (source, seed, shift, image size, ResNet weights,
  detector).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def file_sha256(path: str | Path | None) -> str | None:
    """sha256 of a file's bytes; None for None or a missing file."""
    if path is None or not Path(path).is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def json_sha256(obj: Any) -> str:
    """sha256 of ``obj``'s canonical JSON (sorted keys)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def dataset_id(root: str | Path) -> dict[str, Any]:
    """What identifies one bake of a dataset: its resolved path and, from ``dataset.json``, when
    and how it was made (a re-bake into the same folder has a new ``created``)."""
    root = Path(root)
    out: dict[str, Any] = {"path": str(root.expanduser().resolve())}
    try:
        meta = json.loads((root / "dataset.json").read_text())
    except (OSError, ValueError):
        return out  # the lineage's real data: no dataset.json, the path is all there is
    if isinstance(meta, dict):
        for k in ("created", "generator", "seed", "shift", "split_scheme"):
            out[k] = meta.get(k)
        out["detector"] = ((meta.get("stages") or {}).get("detr") or {}).get("detector")
    return out


def differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``"key: old -> new"`` for every key whose value differs (missing = None), sorted."""
    return [
        f"{k}: {old.get(k)!r} -> {new.get(k)!r}"
        for k in sorted(set(old) | set(new))
        if old.get(k) != new.get(k)
    ]


def read_inputs(path: Path) -> dict[str, Any] | None:
    """A stored fingerprint file; None when missing or unreadable."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None
