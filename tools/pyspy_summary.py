"""Summarise a ``py-spy record --format raw`` profile: the top functions by self and inclusive
share of the samples.

    py-spy record -p PID -d 30 -r 40 --nonblocking -f raw -o train.txt
    python tools/pyspy_summary.py train.txt --match cogrnav

``--match`` keeps only the inclusive rows whose frame contains the text (e.g. this package).
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path


def summarise(lines: list[str]) -> tuple[int, collections.Counter[str], collections.Counter[str]]:
    """(samples, self counts, inclusive counts) of the raw format: ``frame;frame;... count``."""
    own: collections.Counter[str] = collections.Counter()
    incl: collections.Counter[str] = collections.Counter()
    total = 0
    for line in lines:
        stack, _, n = line.rstrip().rpartition(" ")
        if not stack or not n.isdigit():
            continue
        k = int(n)
        total += k
        frames = stack.split(";")
        own[frames[-1]] += k
        for f in set(frames):
            incl[f] += k
    return total, own, incl


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("profile", type=Path)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--match", default="", help="inclusive rows: frames containing this text")
    args = ap.parse_args()
    total, own, incl = summarise(args.profile.read_text().splitlines())
    print(f"{total} samples")
    for f, n in own.most_common(args.top):
        print(f"{100 * n / max(1, total):5.1f} % self  {f}")
    print()
    rows = [(f, n) for f, n in incl.most_common() if args.match in f][: 2 * args.top]
    for f, n in rows:
        print(f"{100 * n / max(1, total):5.1f} % incl  {f}")


if __name__ == "__main__":
    main()
