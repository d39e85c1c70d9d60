"""Which training setting keeps the greedy policy calling Done? Measure it on val.

    python tools/done_sweep.py --data runs/quick/data --prior runs/study_quick/priors/embedding_ithor.json \
        --out runs/done_sweep --settings base lr_linear entropy_low imitation_decay

Every setting trains the same rows (``--variants``, default the fastest commonsense-free and the
most collapse-prone commonsense model) with the study's settings (the quick preset, ``--frames``
per run, imitation for the first quarter), then scores every checkpoint on ``--episodes`` val
episodes, greedily (``cogrnav select``; never the test split for the choice). It prints, per
setting, the val SR of each checkpoint of each run and three numbers: the mean over runs of the
last checkpoint's SR, the mean of the best, and the share of checkpoints after the imitation
stopped that never call Done (SR 0). Resumable: a finished run / scored checkpoint is skipped.

Used for docs/study.md ("The Done collapse"). A developer's tool, not part of the package.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

SETTINGS: dict[str, list[str]] = {
    "base": [],  # the study as run on 2026-12-15 (constant lr 1e-3, imitation stops at once)
    "lr_linear": ["--lr-schedule", "linear"],
    "entropy_low": ["--entropy-coef", "0.001"],
    "imitation_decay": ["--imitation-decay"],
}


def train(args: argparse.Namespace, setting: str, variant: str, seed: int) -> Path:
    out = args.out / setting / f"{variant}_s{seed}"
    final = out / "checkpoints" / f"ckpt_{args.frames:012d}.pt"
    if final.is_file():
        return out
    cmd = [sys.executable, "-m", "cogrnav.cli", "train", "--preset", "quick"]
    cmd += ["--data", str(args.data), "--out", str(out), "--variant", variant]
    cmd += ["--seed", str(seed), "--total-frames", str(args.frames)]
    cmd += ["--imitation-frames", str(args.frames // 4), "--checkpoint-every", str(args.every)]
    cmd += ["--no-progress", "--quiet"]
    if variant not in ("baseline", "gal_tvd", "gal_concat"):
        cmd += ["--prior", str(args.prior)]
    if out.is_dir():
        cmd += ["--resume"]
    cmd += SETTINGS[setting]
    print(" ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True)
    return out


def score(args: argparse.Namespace, run: Path) -> dict[int, float]:
    cmd = [sys.executable, "-m", "cogrnav.cli", "select", "--run", str(run), "--threads", "1"]
    cmd += ["--episodes", str(args.episodes), "--quiet"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    summ = json.loads((run / "eval" / "summary.json").read_text())
    out = {
        int(c["frames"]): 100.0 * float(c["val"]["overall"]["all"]["sr"])
        for c in summ["checkpoints"]
    }
    return dict(sorted(out.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--prior", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=Path("runs/done_sweep"))
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--variants", nargs="+", default=["baseline", "cogr_tvd"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--every", type=int, default=25_000)
    ap.add_argument("--episodes", type=int, default=200)
    args = ap.parse_args()
    table: dict[str, dict[str, dict[int, float]]] = {}
    for setting in args.settings:
        for variant in args.variants:
            for seed in args.seeds:
                run = train(args, setting, variant, seed)
                table.setdefault(setting, {})[f"{variant}_s{seed}"] = score(args, run)
        rows = table[setting]
        last = [list(v.values())[-1] for v in rows.values()]
        best = [max(v.values()) for v in rows.values()]
        after = [sr for v in rows.values() for f, sr in v.items() if f > args.frames // 4]
        print(f"\n## {setting}")
        for name, v in rows.items():
            print(f"  {name}: " + " ".join(f"{f // 1000}k:{sr:.1f}" for f, sr in v.items()))
        print(
            f"  last {sum(last) / len(last):.1f}  best {sum(best) / len(best):.1f}  "
            f"collapsed after imitation {sum(sr == 0 for sr in after)}/{len(after)}",
            flush=True,
        )
    (args.out / "sweep.json").write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
