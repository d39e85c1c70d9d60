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


def disk_full(e: BaseException) -> bool:
    """Whether ``e`` says the disk is full: errno ENOSPC, or HDF5's text for it (h5py raises a
    plain OSError whose message quotes the C library's ``errno = 28``)."""
    import errno

    if isinstance(e, OSError) and e.errno == errno.ENOSPC:
        return True
    return isinstance(e, OSError) and "No space left on device" in str(e)


def message_of(e: BaseException) -> str:
    """The user-facing text of an error (OSError with its file name, without errno noise).

    A full disk also gets the fix: how much is free where, and how to resume (what a verb
    finished is kept: files are written to a temporary and renamed when complete)."""
    if isinstance(e, OSError) and e.strerror:
        text = f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    else:
        text = str(e) or type(e).__name__
    if disk_full(e):
        from cogrnav.offline.io import disk_free

        where = Path(e.filename) if isinstance(e, OSError) and e.filename else Path.cwd()
        text += (
            f"\nThe disk is full ({disk_free(where) / 1e9:.1f} GB free on the file system of "
            f"{where}). Free space there, or point --out at a larger disk, and rerun: `bake`, "
            "`run` and `study` resume when run again, `train` with --resume; each keeps what "
            "it finished."
        )
    return text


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
    "disk_full",
    "message_of",
]
