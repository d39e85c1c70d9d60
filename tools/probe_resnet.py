"""Linear-probe ResNet-18 backbones on a baked dataset's held-out (test) rooms.

Which backbone's pooled layer4 features best predict "target visible" (the task rule) and plain
presence in rooms it never saw? One logistic-regression head per backbone on the same sampled
views (``cogrnav.perception.probe``); prints a markdown table with a chance row and writes JSON.

    python tools/probe_resnet.py --data /work/runs/quick/data --random \\
        --weights quick=/work/runs/quick/data/weights/resnet18.pt --out /tmp/probe.json

``--weights NAME=PATH`` takes a torchvision-layout ResNet-18 file (the dataset's
``weights/resnet18.pt``, an ImageNet ``resnet18-f37072fd.pth``, ``tools/pretrain_resnet.py``
output) or a trained detector (``ROOT/weights/detr`` folder or its ``model.safetensors``), whose
fine-tuned backbone is probed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", type=Path, required=True, help="baked dataset root (dataset.json)")
    ap.add_argument(
        "--weights",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="a backbone to probe (repeatable): torchvision-layout ResNet-18 file or detector folder",
    )
    ap.add_argument(
        "--random", action="store_true", help="add a randomly initialised ResNet-18 (seeded)"
    )
    ap.add_argument("--train-views", type=int, default=4000)
    ap.add_argument("--test-views", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0, help="view sampling, L2 split and --random init")
    ap.add_argument(
        "--threads", type=int, default=1, help="torch intra-op threads (0 = torch default)"
    )
    ap.add_argument("--device", default="cpu", choices=["auto", "cpu", "cuda"])
    ap.add_argument(
        "--bf16",
        default="auto",
        choices=["auto", "on", "off"],
        help="bfloat16 autocast for the backbones (auto: CUDA or AMX/AVX512-BF16 CPUs), as the stage",
    )
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument(
        "--l2-grid",
        type=float,
        nargs="+",
        default=None,
        help="L2 strengths tried on the held-out training rooms (default: 1e-4 ... 1)",
    )
    ap.add_argument("--out", type=Path, default=None, help="write the full result (JSON) here")
    args = ap.parse_args(argv)

    import torch

    from cogrnav.perception.data import apply_threads, resolve_device
    from cogrnav.perception.probe import (
        L2_GRID,
        load_backbone_file,
        markdown_table,
        probe,
        random_state_dict,
    )
    from cogrnav.perception.resnet import bf16_supported

    apply_threads(args.threads)
    sds: dict[str, dict[str, torch.Tensor]] = {}
    sources: dict[str, str] = {}
    if args.random:
        sds["random"] = random_state_dict(args.seed)
        sources["random"] = f"ResNet18 torchvision init, seed {args.seed}"
    for spec in args.weights:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            ap.error(f"--weights {spec!r}: expected NAME=PATH")
        if name in sds:
            ap.error(f"--weights: duplicate name {name!r}")
        sds[name] = load_backbone_file(Path(path))
        sources[name] = str(Path(path).resolve())
    if not sds:
        ap.error("nothing to probe: pass --weights NAME=PATH and/or --random")
    device = resolve_device(args.device)
    bf16 = args.bf16 == "on" or (args.bf16 == "auto" and bf16_supported(device))
    result = probe(
        args.data,
        sds,
        train_views=args.train_views,
        test_views=args.test_views,
        seed=args.seed,
        device=device,
        bf16=bf16,
        batch_size=args.batch_size,
        l2_grid=tuple(args.l2_grid) if args.l2_grid else L2_GRID,
        log=lambda m: print(m, file=sys.stderr, flush=True),
    )
    result["sources"] = sources
    result["threads"] = torch.get_num_threads()
    print(markdown_table(result))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
