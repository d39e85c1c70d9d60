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
    ap.add_argument("--task", default="presence", choices=["presence", "presence+grid", "centers"])
    ap.add_argument(
        "--rooms",
        action="store_true",
        help="also train on the detector's rendered training rooms (ROOT/detector_rooms/*)",
    )
    ap.add_argument("--bf16", action="store_true", help="bf16 autocast (task centers only)")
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
    dirs = [root / s for s in split_scenes(meta, "train")]
    if args.rooms:
        held_out = set(split_scenes(meta, "val")) | set(split_scenes(meta, "test"))
        extra = sorted(p for p in (root / "detector_rooms").glob("*") if p.is_dir())
        if not extra:
            ap.error(f"--rooms: no rendered rooms under {root / 'detector_rooms'}")
        bad = [p.name for p in extra if p.name in held_out]
        if bad:
            ap.error(f"--rooms: {bad} are val/test rooms of this dataset")
        have = {d.name for d in dirs}
        dirs += [p for p in extra if p.name not in have]
    common = (
        dirs,
        list(meta["categories"]),
        min_pixels_of(meta),
        args.steps,
        args.batch_size,
        args.lr,
        args.image_size,
        args.seed,
        resolve_device(args.device),
    )

    def say(m: str) -> None:
        print(m, file=sys.stderr, flush=True)

    if args.task == "centers":
        from cogrnav.perception.centers import pretrain_centers

        model, prov = pretrain_centers(*common, log=say, bf16=args.bf16)
    else:
        model, prov = pretrain_resnet(*common, log=say, task=args.task)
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
