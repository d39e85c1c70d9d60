"""``cogrnav train``: train one agent, or ``cogrnav train pr`` for PR's two stages.

Examples::

    cogrnav train --preset quick --data data/quick --variant cogr_tvd --prior prior.json --out runs/cogr
    cogrnav train --data D --variant gal_tvd --out runs/galtvd --trainer a3c --workers 4
    cogrnav train --data D --variant cogr_tvd --prior P --out runs/s2 --teacher runs/galtvd
    cogrnav train pr --data D --prior P --out runs/pr           # stage1 gal_tvd, stage2 cogr_tvd
    cogrnav train --out runs/cogr --resume                      # continue a killed run
    torchrun --nproc_per_node 4 -m cogrnav.cli train --data D --variant cogr_tvd --prior P --out R
"""

from __future__ import annotations

import logging
import sys

import tyro

from cogrnav.commonsense.prior import PriorError
from cogrnav.errors import EXIT_DATA, EXIT_DIVERGED, EXIT_USAGE, DataError, UsageError, message_of
from cogrnav.offline.errors import DatasetError
from cogrnav.train.common import TrainingDiverged
from cogrnav.train.config import PRESETS, TrainConfig, preset

log = logging.getLogger(__name__)


def _preset_name(argv: list[str]) -> str | None:
    for i, a in enumerate(argv):
        if a == "--preset" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--preset="):
            return a.split("=", 1)[1]
    return None


def _explicit_fields(argv: list[str]) -> set[str]:
    """Config fields given on the command line (``--total-frames 5`` -> ``total_frames``)."""
    out: set[str] = set()
    for a in argv:
        if a.startswith("--"):
            name = a[2:].split("=", 1)[0].replace("-", "_")
            if name.startswith("no_"):
                name = name[3:]
            out.add(name)
            if "." in name:  # --model.state-norm -> also the nested config's field "model"
                out.add(name.split(".", 1)[0])
    return out


def parse(argv: list[str]) -> TrainConfig:
    """Parse flags on top of the named preset (``--preset smoke|quick|paper``)."""
    name = _preset_name(argv)
    if name is not None and name not in PRESETS:
        raise UsageError(f"unknown --preset {name!r}; choose one of {sorted(PRESETS)}")
    if any(a == "--model.variant" or a.startswith("--model.variant=") for a in argv):
        raise UsageError("the model variant is chosen with --variant, not --model.variant")
    base = preset(name) if name else TrainConfig()
    return tyro.cli(
        TrainConfig,
        args=argv,
        default=base,
        prog="cogrnav train",
        description=__doc__,
    )


# Flags that only make sense in one mode (a conflicting flag is an error, not silently ignored).
PR_ONLY = ("teacher_variant", "teacher_select", "pr_stage1_fraction", "pr_budget")
NOT_IN_PR = ("teacher",)


def check_mode_flags(pr_mode: bool, explicit: set[str]) -> None:
    """Reject flags of the other mode: ``train pr --teacher`` (PR trains its own teacher) and
    ``train --teacher-select`` without ``pr``."""
    bad = [n for n in (NOT_IN_PR if pr_mode else PR_ONLY) if n in explicit]
    if bad:
        flags = ", ".join("--" + n.replace("_", "-") for n in bad)
        if pr_mode:
            raise UsageError(
                f"`cogrnav train pr` trains its own teacher in stage 1; {flags} conflicts with it. "
                f"To distil from an existing teacher run `cogrnav train --teacher RUN` (no `pr`)"
            )
        raise UsageError(f"{flags} only applies to `cogrnav train pr`")


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 done, 1 data error (dataset, prior, run files), 2 usage error, 3 diverged."""
    argv = list(sys.argv[1:] if argv is None else argv)
    pr_mode = bool(argv) and argv[0] == "pr"
    if pr_mode:
        argv = argv[1:]
    from cogrnav.train.launch import train, train_pr

    try:
        cfg = parse(argv)
        from cogrnav.cli import apply_quiet

        apply_quiet(cfg)
        explicit = _explicit_fields(argv)
        check_mode_flags(pr_mode, explicit)
        if pr_mode:
            res = train_pr(cfg, explicit)
            log.info(f"PR done: teacher {res['teacher']}; student {res['stage2']['checkpoint']}")
        else:
            train(cfg, explicit)
    except TrainingDiverged as e:
        print(f"cogrnav train: {e}", file=sys.stderr)
        return EXIT_DIVERGED
    except (UsageError, FileExistsError) as e:
        print(f"cogrnav train: error: {message_of(e)}", file=sys.stderr)
        return EXIT_USAGE
    except (DatasetError, DataError, PriorError, OSError) as e:
        print(f"cogrnav train: error: {message_of(e)}", file=sys.stderr)
        return EXIT_DATA
    except ValueError as e:  # a bad value found after parsing (e.g. an unknown variant)
        print(f"cogrnav train: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    return 0


if __name__ == "__main__":
    sys.exit(main())
