"""The errors every ``cogrnav`` verb reports as a message, and their exit codes.

One scheme for all verbs (``cogrnav.cli.main`` applies it):

* ``0`` success;
* ``1`` a data error: a broken or missing dataset, prior, checkpoint or run file
  (:class:`~cogrnav.offline.errors.DatasetError`, :class:`DataError`, ``OSError``);
* ``2`` a usage error: a bad, out-of-range or conflicting flag (:class:`UsageError`; tyro's own
  parse errors exit 2 as well);
* ``3`` ``cogrnav train`` stopped because training diverged (NaN/inf).
"""

from __future__ import annotations

from pathlib import Path

from cogrnav.offline.errors import DatasetError

EXIT_OK = 0
EXIT_DATA = 1
EXIT_USAGE = 2
EXIT_DIVERGED = 3


class UsageError(ValueError):
    """A wrong, out-of-range or conflicting command-line value; the message names the flag."""


class DataError(Exception):
    """A file a verb needs is missing or unreadable (not a dataset file: those raise
    :class:`~cogrnav.offline.errors.DatasetError`)."""


def check_range(
    flag: str, value: int | float | None, *, low: float = 1, none_ok: bool = True
) -> None:
    """Raise :class:`UsageError` unless ``value >= low`` (or ``value`` is None and allowed)."""
    if value is None:
        if none_ok:
            return
        raise UsageError(f"{flag} is required")
    if isinstance(value, bool) or not value >= low:
        bound = f">= {low:g}" if low != 1 else "a positive number (>= 1)"
        raise UsageError(f"{flag} must be {bound}, got {value!r}")


def check_out_dir(out: Path, force: bool, is_ours: bool, flag: str = "--out") -> None:
    """Refuse to write into an existing non-empty folder that is not ours unless ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{flag} {out} exists and is not a folder; choose another {flag}")
    if force or is_ours or not out.is_dir() or not any(out.iterdir()):
        return
    raise UsageError(
        f"{flag} {out} is an existing folder that is not a cogrnav output (its files would be "
        f"replaced or appended to); choose another {flag}, or pass --force to write into it"
    )


def message_of(e: BaseException) -> str:
    """The user-facing text of an error (OSError with its file name, without errno noise)."""
    if isinstance(e, OSError) and e.strerror:
        return f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    return str(e) or type(e).__name__


__all__ = [
    "EXIT_DATA",
    "EXIT_DIVERGED",
    "EXIT_OK",
    "EXIT_USAGE",
    "DataError",
    "DatasetError",
    "UsageError",
    "check_out_dir",
    "check_range",
    "message_of",
]
