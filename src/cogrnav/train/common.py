"""Pieces shared by both trainers: episode statistics, stop conditions, divergence errors."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from cogrnav.train.config import TrainConfig


class TrainingDiverged(RuntimeError):
    """A loss or gradient became NaN/inf; the run stopped without writing a new checkpoint."""


@dataclass
class EpisodeWindow:
    """Running sums over the training episodes finished since the last metrics row."""

    episodes: int = 0
    successes: float = 0.0
    spl: float = 0.0
    length: float = 0.0
    reward: float = 0.0

    def add(self, rec: dict[str, Any]) -> None:
        self.episodes += 1
        self.successes += float(bool(rec.get("success", False)))
        self.spl += float(rec.get("spl", 0.0))
        self.length += float(rec.get("length", 0.0))
        self.reward += float(rec.get("reward", rec.get("return", 0.0)))

    def add_stats(self, stats: dict[str, Any]) -> None:
        """Add the finished episodes of a ``fast_episodes`` env step (arrays, one per field)."""
        n = len(stats["success"])
        if n == 0:
            return
        self.episodes += n
        self.successes += float(stats["success"].sum())
        self.spl += float(stats["spl"].sum())
        self.length += float(stats["length"].sum())
        self.reward += float(stats["return"].sum())

    def merge(self, other: EpisodeWindow) -> None:
        self.episodes += other.episodes
        self.successes += other.successes
        self.spl += other.spl
        self.length += other.length
        self.reward += other.reward

    def summary(self) -> dict[str, float | None]:
        n = self.episodes
        if n == 0:
            return {"sr": None, "spl": None, "ep_length": None, "ep_return": None}
        return {
            "sr": self.successes / n,
            "spl": self.spl / n,
            "ep_length": self.length / n,
            "ep_return": self.reward / n,
        }

    def to_list(self) -> list[float]:
        return [float(v) for v in asdict(self).values()]

    @classmethod
    def from_list(cls, xs: list[float]) -> EpisodeWindow:
        e, s, p, length, r = xs
        return cls(int(e), s, p, length, r)


def finished(cfg: TrainConfig, frames: int, episodes: int) -> bool:
    """Stop condition: the frame budget, or the episode budget when one is set."""
    if cfg.total_episodes is not None:
        return episodes >= cfg.total_episodes
    return frames >= cfg.total_frames


def budget(cfg: TrainConfig) -> tuple[int, str]:
    """(total, unit) for the progress bar."""
    if cfg.total_episodes is not None:
        return cfg.total_episodes, "episodes"
    return cfg.total_frames, "frames"


def check_finite(update: int, frames: int, last_ckpt: str | None, **values: float) -> None:
    """Raise :class:`TrainingDiverged` naming the non-finite terms and the checkpoint to use."""
    bad = {k: v for k, v in values.items() if not math.isfinite(v)}
    if bad:
        terms = ", ".join(f"{k}={v}" for k, v in bad.items())
        where = last_ckpt or "none written yet"
        raise TrainingDiverged(
            f"non-finite training values at update {update} (frames {frames}): {terms}. The run "
            f"stopped without a new checkpoint; last good checkpoint: {where}. Lower --lr, keep "
            f"--grad-clip > 0, or check the dataset features for NaN (cogrnav validate)."
        )
