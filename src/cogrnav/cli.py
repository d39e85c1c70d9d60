"""``cogrnav <verb>``: one entry point; each verb lives with the stage it drives.

Verbs are imported lazily so that ``cogrnav --help`` is instant and a broken optional stage
cannot take the others down. Every verb shares one exit-code scheme (:mod:`cogrnav.errors`):
0 success, 1 data error, 2 usage error, 3 training diverged.

Messages: every module logs through its own stdlib logger under ``cogrnav.*``
(``logging.getLogger(__name__)``); :func:`setup_logging` gives the ``cogrnav`` logger its one
handler (plain lines on stderr), and every long verb's ``--quiet`` raises it to warnings only.
Results (tables, reports, JSON) stay on stdout; progress bars are on stderr (``--no-progress``).
"""

from __future__ import annotations

import importlib
import logging
import sys
from typing import Any

VERBS: dict[str, tuple[str, str]] = {
    "bake": ("cogrnav.sources.bake:main", "bake scenes into the offline dataset"),
    "validate": ("cogrnav.offline.validate:main", "check an offline dataset, naming what is wrong"),
    "commonsense": (
        "cogrnav.commonsense.cli:main",
        "build / show / compare the co-occurrence prior M",
    ),
    "detector": ("cogrnav.perception.cli:main", "train / eval / export / show the DETR detector"),
    "train": ("cogrnav.train.cli:main", "train an agent (A3C or batched; PR two-stage)"),
    "eval": ("cogrnav.evaluate.cli:main", "evaluate an agent: SR / SPL, ALL and L>=5"),
    "select": (
        "cogrnav.evaluate.select:main",
        "score a run's checkpoints on val, the best on test",
    ),
    "report": ("cogrnav.evaluate.report:main", "tables I-IV, learning curves, trajectories"),
    "show": ("cogrnav.evaluate.show:main", "pictures: top-down map, first-person strip"),
    "run": ("cogrnav.pipeline:main", "the whole pipeline on a preset (the main job)"),
    "study": ("cogrnav.study:main", "the commonsense study: world diagnostics, ..."),
    "deploy": (
        "cogrnav.deploy.cli:main",
        "online agent: continuous closed-loop sim (gap table), ROS 2 bags",
    ),
}


class _StderrHandler(logging.Handler):
    """Plain lines on the *current* ``sys.stderr`` (so a redirected or captured one works too)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
            sys.stderr.flush()
        except Exception:  # logging must never take a verb down
            self.handleError(record)


def setup_logging(quiet: bool = False) -> logging.Logger:
    """Configure the ``cogrnav`` logger once (its one handler) and set its level: INFO, or
    WARNING with ``quiet``. Safe to call again: later calls only change the level."""
    root = logging.getLogger("cogrnav")
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        h = _StderrHandler()
        h.setFormatter(logging.Formatter("%(message)s"))
        root.addHandler(h)
    root.setLevel(logging.WARNING if quiet else logging.INFO)
    return root


def apply_quiet(cfg: Any) -> Any:
    """A verb's ``--quiet`` / ``--no-progress``: set the log level from ``cfg.quiet`` and turn
    ``cfg.progress`` off under ``--quiet`` (quiet = warnings and errors only, no bars)."""
    quiet = bool(getattr(cfg, "quiet", False))
    setup_logging(quiet)
    if quiet and hasattr(cfg, "progress"):
        cfg.progress = False
    return cfg


def _usage() -> str:
    lines = ["usage: cogrnav <verb> [options]   (cogrnav <verb> --help for a verb's options)", ""]
    lines += [f"  {v:<12} {h}" for v, (_, h) in VERBS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if argv[0] == "--version":
        from cogrnav import __version__

        print(__version__)
        return 0
    verb, rest = argv[0], argv[1:]
    setup_logging()
    if verb not in VERBS:
        print(f"cogrnav: unknown verb {verb!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    target, _ = VERBS[verb]
    mod_name, func_name = target.split(":")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name and e.name.startswith("cogrnav"):
            print(
                f"cogrnav {verb}: not available in this build ({e.name} missing)", file=sys.stderr
            )
            return 2
        raise
    return _run_verb(verb, getattr(mod, func_name), rest)


def _run_verb(verb: str, func: object, rest: list[str]) -> int:
    """Run a verb with the one exit-code scheme (:mod:`cogrnav.errors`): a message, never a
    traceback, for usage (2) and data (1) errors; other exceptions are bugs and propagate."""
    from cogrnav.errors import (
        EXIT_DATA,
        EXIT_DIVERGED,
        EXIT_USAGE,
        DataError,
        DatasetError,
        UsageError,
        message_of,
    )

    try:
        rc = func(rest)  # type: ignore[operator]
    except SystemExit as e:
        if e.code is None or isinstance(e.code, int):
            return int(e.code or 0)
        print(e.code, file=sys.stderr)  # a verb's `raise SystemExit("message")`: a data error
        return EXIT_DATA
    except Exception as e:
        common = sys.modules.get("cogrnav.train.common")  # loaded iff training ran
        if isinstance(e, UsageError):
            code = EXIT_USAGE
        elif common is not None and isinstance(e, common.TrainingDiverged):
            code = EXIT_DIVERGED
        elif isinstance(e, DatasetError | DataError | OSError):
            code = EXIT_DATA
        else:
            raise
        print(f"cogrnav {verb}: error: {message_of(e)}", file=sys.stderr)
        return code
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
