"""``cogrnav study <part>``: the commonsense study (does the prior help, and why?).

Parts, each a separate, resumable invocation:

    cogrnav study diagnose --data DATA    # world diagnostics: can this world reward commonsense?

``diagnose`` needs no training: scripted agents with the same perception and idealised motion
measure how much success the co-occurrence prior's choice of where to go can buy here
(:mod:`cogrnav.evaluate.diagnose`, docs/study.md).
"""

from __future__ import annotations

import sys

PARTS: dict[str, tuple[str, str]] = {
    "diagnose": (
        "cogrnav.evaluate.diagnose:main",
        "world diagnostics: start statistics and scripted co-occurrence agents",
    ),
}


def _usage() -> str:
    lines = ["usage: cogrnav study <part> [options]   (cogrnav study <part> --help)", ""]
    lines += [f"  {p:<10} {h}" for p, (_, h) in PARTS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import importlib

    from cogrnav.errors import UsageError

    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    part, rest = argv[0], argv[1:]
    if part not in PARTS:
        raise UsageError(f"unknown part {part!r}; choose from {', '.join(PARTS)}")
    mod, func = PARTS[part][0].split(":")
    rc: int = getattr(importlib.import_module(mod), func)(rest)
    return rc
