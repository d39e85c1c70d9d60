"""Compare two pipelines' trained runs weight for weight (docs/results.md: ``--jobs 2`` against
one run at a time).

    python tools/compare_runs.py runs/study/runs runs/study_j2/runs

For every run folder of the second tree (``baseline_s0``, ``pr_s0/stage1``, ...) that the first
tree also has, each checkpoint both hold is compared tensor by tensor (``model``), and the two
``eval/summary*.json`` files' chosen checkpoint and test numbers are compared. Each differing
tensor is named with its largest difference (a buffer such as the prior ``M`` differs when the
two pipelines built their prior files apart). Exit status 1 when anything differs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

from cogrnav.train.checkpoint import list_checkpoints, load_checkpoint


def _runs(tree: Path) -> dict[str, Path]:
    return {str(c.parent.relative_to(tree)): c.parent for c in sorted(tree.glob("**/checkpoints"))}


def main(a_tree: str, b_tree: str) -> int:
    a_runs, b_runs = _runs(Path(a_tree)), _runs(Path(b_tree))
    bad: list[str] = []
    n_ckpt = n_sum = 0
    for name, b in b_runs.items():
        a = a_runs.get(name)
        if a is None:
            print(f"  {name}: only in {b_tree}")
            continue
        a_ck = {p.name: p for p in list_checkpoints(a)}
        for pb in list_checkpoints(b):
            pa = a_ck.get(pb.name)
            if pa is None:
                continue
            ma, mb = load_checkpoint(pa)["model"], load_checkpoint(pb)["model"]
            n_ckpt += 1
            if ma.keys() != mb.keys():
                bad.append(f"{name}/{pb.name}: different tensors")
                continue
            for k in ma:
                if not torch.equal(ma[k], mb[k]):
                    d = (ma[k].float() - mb[k].float()).abs().max().item()
                    bad.append(f"{name}/{pb.name}: {k} differs (max |a - b| {d:.3g})")
        for sb in sorted((b / "eval").glob("summary*.json")):
            sa = a / "eval" / sb.name
            if not sa.is_file():
                continue
            ja, jb = json.loads(sa.read_text()), json.loads(sb.read_text())
            n_sum += 1
            for k in ("best_checkpoint", "test", "test_also"):
                if ja.get(k) != jb.get(k):
                    bad.append(f"{name}/eval/{sb.name}: {k} differs")
    print(f"{len(b_runs)} runs, {n_ckpt} checkpoints and {n_sum} summaries compared; "
          f"{len(bad)} differences")  # fmt: skip
    for line in bad:
        print(f"  {line}")
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2]))
