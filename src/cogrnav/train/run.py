"""The run folder: provenance, console log, metrics (jsonl + tensorboard) and the progress bar.

```
RUN/
  config.json        resolved TrainConfig (authoritative on --resume)
  run.json           variant, PR flag, prior provenance, seed, git hash, system info, status
  console.log        everything printed to the console, with timestamps
  metrics.jsonl      one row per log interval: frames, episodes, SR, SPL, losses, fps (the report
                     reads learning curves from it)
  tb/                tensorboard events (same scalars)
  checkpoints/       ckpt_{frames:012d}.pt (see checkpoint.py)
  eval/              per-checkpoint evaluation records + summary.json (see evaluate/select.py)
```
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

import torch

from cogrnav.offline.io import write_json_atomic

log = logging.getLogger(__name__)


def git_hash(cwd: Path | None = None) -> str | None:
    """The source tree's commit (with ``-dirty`` when modified), or None outside a checkout."""
    here = cwd or Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def system_info() -> dict[str, Any]:
    """Enough to explain a throughput or reproducibility difference between two runs."""
    info: dict[str, Any] = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "hostname": platform.node(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cuda": torch.cuda.is_available(),
    }
    if torch.cuda.is_available():
        info["gpus"] = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())]
    try:
        import numpy

        info["numpy"] = numpy.__version__
    except ImportError:  # pragma: no cover - numpy is a dependency
        pass
    return info


def now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


class ConsoleLog:
    """Log a status line (logger ``cogrnav.train.run``: stderr, hidden by ``--quiet``) and append
    the same line (timestamped) to ``RUN/console.log``."""

    def __init__(self, path: Path | None, echo: bool = True) -> None:
        self.echo = echo
        self._fh: TextIO | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = path.open("a", buffering=1)

    def info(self, msg: str) -> None:
        stamp = time.strftime("%H:%M:%S")
        if self.echo:
            log.info(f"[{stamp}] {msg}")
        if self._fh is not None:
            self._fh.write(f"{now_iso()} {msg}\n")

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class MetricsWriter:
    """Append rows to ``metrics.jsonl`` and mirror the numeric fields to tensorboard."""

    def __init__(self, run: Path, tensorboard: bool = True, purge_step: int | None = None) -> None:
        self.path = run / "metrics.jsonl"
        self._fh = self.path.open("a", buffering=1)
        self._tb: Any = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                # purge_step: on resume, tensorboard hides the killed run's events after the
                # checkpoint (they are logged again), as truncate_metrics does for the jsonl.
                self._tb = SummaryWriter(log_dir=str(run / "tb"), purge_step=purge_step)
            except ImportError:  # tensorboard missing: jsonl alone still feeds the report
                self._tb = None

    def write(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(row) + "\n")
        if self._tb is not None:
            step = int(row.get("frames", 0))
            for k, v in row.items():
                if k != "frames" and isinstance(v, int | float) and not isinstance(v, bool):
                    self._tb.add_scalar(k, v, step)

    def close(self) -> None:
        self._fh.close()
        if self._tb is not None:
            self._tb.close()


def truncate_metrics(path: Path, frames: int) -> None:
    """Drop metric rows logged after ``frames`` (a resumed run re-logs them identically)."""
    if not path.is_file():
        return

    def logged_by_then(ln: str) -> bool:
        try:
            row = json.loads(ln)
        except json.JSONDecodeError:
            return False  # a line cut by a kill (or not ours: --force)
        return (
            isinstance(row, dict) and isinstance(row.get("frames"), int) and row["frames"] <= frames
        )

    keep = [
        ln
        for ln in path.read_text(errors="replace").splitlines()
        if ln.strip() and logged_by_then(ln)
    ]
    path.write_text("".join(ln + "\n" for ln in keep))


def read_metrics(run: Path) -> list[dict[str, Any]]:
    """Rows of ``RUN/metrics.jsonl`` (empty list when missing)."""
    p = Path(run) / "metrics.jsonl"
    if not p.is_file():
        return []
    return [json.loads(ln) for ln in p.read_text().splitlines() if ln.strip()]


class Progress:
    """A tqdm bar on stderr: frames, frames/s, episodes, SR, SPL, ETA. No-op when disabled."""

    def __init__(
        self, total: int, start: int = 0, enabled: bool = True, title: str = "train"
    ) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self._bar: Any = None
        if not self.enabled:
            return
        from tqdm import tqdm

        self._bar = tqdm(
            total=total, initial=start, desc=title, unit="f", unit_scale=True, file=sys.stderr,
            dynamic_ncols=True, smoothing=0.1,
        )  # fmt: skip

    def update(self, frames: int, **fields: Any) -> None:
        if self._bar is not None:
            self._bar.update(max(0, int(frames) - int(self._bar.n)))
            if fields:
                post = {"ep": fields.get("episodes", 0)}
                post |= {k: f"{float(fields[k]):.2f}" for k in ("sr", "spl") if k in fields}
                self._bar.set_postfix(post, refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class RunDir:
    """Creates / reopens a run folder and owns its log, metrics and provenance files."""

    def __init__(self, path: Path, is_main: bool = True, echo: bool = True) -> None:
        self.path = Path(path)
        self.is_main = is_main
        if is_main:
            self.path.mkdir(parents=True, exist_ok=True)
        self.log = ConsoleLog(self.path / "console.log" if is_main else None, echo=echo and is_main)
        self._metrics: MetricsWriter | None = None
        self._purge_step: int | None = None

    def resume_at(self, frames: int) -> None:
        """Forget metrics logged after ``frames`` (by a killed process) before logging again."""
        self._purge_step = frames
        if self.is_main:
            truncate_metrics(self.path / "metrics.jsonl", frames)
            for tmp in (self.path / "checkpoints").glob(".ckpt_*.tmp"):
                tmp.unlink(missing_ok=True)  # half-written checkpoint of the killed process

    @property
    def metrics(self) -> MetricsWriter | None:
        if self._metrics is None and self.is_main:
            self._metrics = MetricsWriter(self.path, purge_step=self._purge_step)
        return self._metrics

    def write_run_info(self, info: dict[str, Any]) -> None:
        """Merge ``info`` into run.json (provenance; read by ``cogrnav report``)."""
        if not self.is_main:
            return
        p = self.path / "run.json"
        old = json.loads(p.read_text()) if p.is_file() else {}
        old.update(info)
        write_json_atomic(p, old, indent=1)

    def close(self) -> None:
        if self._metrics is not None:
            self._metrics.close()
            self._metrics = None
        self.log.close()

    def __enter__(self) -> RunDir:
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def read_run_info(run: Path) -> dict[str, Any]:
    p = Path(run) / "run.json"
    return json.loads(p.read_text()) if p.is_file() else {}
