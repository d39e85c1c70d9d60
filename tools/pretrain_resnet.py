"""Self-pretrain a ResNet-18 on a baked dataset's training rooms into a separate file.

The same code and sampling as the ``resnet18`` bake stage (``pretrain_resnet``), but written to
``--out`` (state dict, torchvision layout) plus ``--out`` with suffix ``.json`` (provenance), so
schedules and tasks can be compared (``tools/probe_resnet.py``) without touching the dataset's
``weights/``. Refuses to write under ``ROOT/weights``.

    python tools/pretrain_resnet.py --data /work/runs/quick/data --out /tmp/r18_p1000.pt \\
        --steps 1000 --image-size 224 --task presence
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", type=Path, required=True, help="baked dataset root (dataset.json)")
    ap.add_argument("--out", type=Path, required=True, help="state dict file to write (.pt)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--image-size", type=int, default=96)
    ap.add_argument("--task", default="presence", choices=["presence", "presence+grid"])
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--threads", type=int, default=0, help="torch intra-op threads (0 = torch default)"
    )
    ap.add_argument("--device", default="cpu", choices=["auto", "cpu", "cuda"])
    args = ap.parse_args(argv)

    root = args.data.resolve()
    out = args.out.resolve()
    if out.is_relative_to(root / "weights"):
        ap.error(
            f"--out {out}: inside the dataset's weights/; pick a path outside {root / 'weights'}"
        )

    import torch

    from cogrnav.perception.data import apply_threads, min_pixels_of, resolve_device, split_scenes
    from cogrnav.perception.resnet import pretrain_resnet, sha256_of

    apply_threads(args.threads)
    meta = json.loads((root / "dataset.json").read_text())
    train = split_scenes(meta, "train")
    model, prov = pretrain_resnet(
        [root / s for s in train],
        list(meta["categories"]),
        min_pixels_of(meta),
        args.steps,
        args.batch_size,
        args.lr,
        args.image_size,
        args.seed,
        resolve_device(args.device),
        log=lambda m: print(m, file=sys.stderr, flush=True),
        task=args.task,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save(model.cpu().state_dict(), buf)
    out.write_bytes(buf.getvalue())
    prov.update(dataset=str(root), threads=torch.get_num_threads(), weights_sha256=sha256_of(out))
    out.with_suffix(".json").write_text(json.dumps(prov, indent=1))
    print(
        f"wrote {out} ({prov['steps']} steps, {prov['task']}, loss {prov['loss_first']:.4f} -> "
        f"{prov['loss_last10']:.4f}, {prov['seconds']:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
