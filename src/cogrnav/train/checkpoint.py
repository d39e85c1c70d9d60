"""Checkpoints: atomic, complete, and loadable with ``torch.load(weights_only=True)``.

A checkpoint holds everything needed to continue a run bit-exactly (batched trainer): model and
optimizer state, counters, the python / numpy / torch (and CUDA) RNG states, the trainer's own
state (env sampler RNGs, in-flight episodes, LSTM hidden states) and the resolved configs.
Non-tensor state is stored as plain lists / ints / strings (JSON for nested env state), so the
file never needs pickle's arbitrary-code path to load.

Layout inside a run folder: ``RUN/checkpoints/ckpt_{frames:012d}.pt``. They are written to a
temporary file and renamed (``os.replace``), so a kill mid-write leaves the previous checkpoint
intact and never a truncated file under a checkpoint name.
"""

from __future__ import annotations

import contextlib
import json
import random
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cogrnav.offline.io import atomic_path

CKPT_FORMAT = "cogrnav-ckpt/1"
CKPT_DIR = "checkpoints"
_CKPT_RE = re.compile(r"ckpt_(\d{12})\.pt$")


def capture_rng() -> dict[str, Any]:
    """Python, numpy (global legacy), torch CPU and CUDA RNG states as weights_only-safe values."""
    py = random.getstate()
    np_state: tuple[Any, ...] = tuple(np.random.get_state())
    state: dict[str, Any] = {
        "python": [py[0], list(py[1]), py[2]],
        "numpy": [
            str(np_state[0]),
            torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
            int(np_state[2]),
            int(np_state[3]),
            float(np_state[4]),
        ],
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = [s for s in torch.cuda.get_rng_state_all()]
    return state


def restore_rng(state: dict[str, Any]) -> None:
    """Inverse of :func:`capture_rng`."""
    version, internal, gauss = state["python"]
    random.setstate((int(version), tuple(int(x) for x in internal), gauss))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def checkpoint_dir(run: Path) -> Path:
    return Path(run) / CKPT_DIR


def checkpoint_path(run: Path, frames: int) -> Path:
    """``RUN/checkpoints/ckpt_{frames:012d}.pt`` (zero-padded so names sort by frames)."""
    return checkpoint_dir(run) / f"ckpt_{int(frames):012d}.pt"


def checkpoint_frames(path: Path) -> int:
    """Frame count encoded in a checkpoint file name."""
    m = _CKPT_RE.search(Path(path).name)
    if not m:
        raise ValueError(f"{path}: not a checkpoint name (expected ckpt_<12 digits>.pt)")
    return int(m.group(1))


def list_checkpoints(run: Path) -> list[Path]:
    """The run's checkpoints, oldest first (temporary files of interrupted writes are ignored)."""
    d = checkpoint_dir(run)
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if _CKPT_RE.fullmatch(p.name))


def latest_checkpoint(run: Path) -> Path | None:
    ckpts = list_checkpoints(run)
    return ckpts[-1] if ckpts else None


def save_checkpoint(path: Path, state: dict[str, Any]) -> Path:
    """Write ``state`` (plus format tag) atomically to ``path``; returns ``path``.

    ``state`` keys used by the trainers: ``model``, ``optimizer``, ``counters`` (dict of ints),
    ``rng`` (:func:`capture_rng`), ``trainer`` (trainer-specific resumable state), ``config``
    (TrainConfig dict), ``model_build`` (what :func:`cogrnav.train.builder.agent_from_build`
    needs to rebuild the network).
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save({"format": CKPT_FORMAT, **state}, tmp)
    return path


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True``; errors name the file and what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises UnpicklingError / RuntimeError subtypes
        raise ValueError(f"checkpoint {path} cannot be read ({type(e).__name__}: {e})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != CKPT_FORMAT:
        got = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f"checkpoint {path}: format {got!r}, expected {CKPT_FORMAT!r}")
    return ckpt


def prune_checkpoints(run: Path, keep: int) -> list[Path]:
    """Delete all but the newest ``keep`` checkpoints (keep <= 0: delete nothing)."""
    if keep <= 0:
        return []
    ckpts = list_checkpoints(run)
    gone = ckpts[:-keep]
    for p in gone:
        p.unlink(missing_ok=True)
    return gone


def json_state(obj: Any) -> str:
    """Nested env/sampler state -> a JSON string (weights_only-safe, human-inspectable)."""
    return json.dumps(obj)


def from_json_state(s: str) -> Any:
    return json.loads(s)


def resolve_checkpoint(path: Path, prefer: str = "selected") -> Path:
    """A checkpoint file from a file or a run folder.

    For a run folder: the checkpoint chosen by ``cogrnav select`` (``eval/summary.json``
    ``best``, ``summary.sample.json`` for a run scored with sampled actions) when ``prefer == "selected"`` and it exists, else the latest.
    """
    path = Path(path)
    if path.is_file():
        return path
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: neither a checkpoint file nor a run folder")
    if prefer == "selected":
        # The run's own decoding's selection (config.json ``eval_decode``; greedy by default).
        decode = "greedy"
        with contextlib.suppress(OSError, ValueError, AttributeError):
            decode = str(json.loads((path / "config.json").read_text()).get("eval_decode", decode))
        from cogrnav.evaluate.select import summary_file

        summary = summary_file(path, decode)
        if summary.is_file():
            best = json.loads(summary.read_text()).get("best_checkpoint")
            if best:
                p = Path(best)
                p = p if p.is_absolute() else path / p
                if p.is_file():
                    return p
    last = latest_checkpoint(path)
    if last is None:
        raise FileNotFoundError(f"run folder {path} has no checkpoints under {CKPT_DIR}/")
    return last
