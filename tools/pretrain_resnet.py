"""Self-pretrain a ResNet-18 on a baked dataset's training rooms into a separate file.

The same code and sampling as the ``resnet18`` bake stage (``pretrain_resnet``), but written to
``--out`` (state dict, torchvision layout) plus ``--out`` with suffix ``.json`` (provenance), so
schedules and tasks can be compared (``tools/probe_resnet.py``) without touching the dataset's
``weights/``. Refuses to write under ``ROOT/weights``.

    python tools/pretrain_resnet.py --data /work/runs/quick/data --out /tmp/r18_p1000.pt \\
        --steps 1000 --image-size 224 --task presence

``--task centers --eval-every N`` also scores the CenterNet head itself as a detector every N
steps (``cogrnav.perception.centers.decode_centers``: heatmap peaks, no transformer) on
``--eval-views`` fixed views of the val and test rooms (the ``--curve-every`` subset rule), and
records the curve in the provenance (``centernet_map_curve``); ``--offset-weight 1`` adds
CenterNet's sub-cell offset head:

    python tools/pretrain_resnet.py --data runs/quick/data --out /tmp/cn.pt --task centers \
        --rooms --bf16 --image-size 224 --steps 1500 --offset-weight 1 --eval-every 500
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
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
    ap.add_argument(
        "--offset-weight", type=float, default=0.0, help="task centers: offset head's L1 weight"
    )
    ap.add_argument(
        "--eval-every", type=int, default=0, help="task centers: score the head every N steps"
    )
    ap.add_argument("--eval-views", type=int, default=400, help="views per split for --eval-every")
    ap.add_argument(
        "--final-eval",
        action="store_true",
        help="task centers: after training, score the head on every val and test view",
    )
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

    curve: list[dict] = []
    final: dict = {}
    if args.task == "centers":
        from cogrnav.perception.centers import pretrain_centers, score_centers
        from cogrnav.perception.detr import _curve_items

        subsets = {
            sp: _curve_items([root / s for s in split_scenes(meta, sp)], args.eval_views)
            for sp in ("val", "test")
        }

        def score(step: int, resnet, head) -> None:  # type: ignore[no-untyped-def]
            if step == args.steps:
                final.update(resnet=resnet, head=head, seconds=time.perf_counter() - t0)
            if not args.eval_every or step % args.eval_every:
                return
            rec: dict = {"step": step, "seconds": round(time.perf_counter() - t0, 1)}
            for sp, items in subsets.items():
                if items:
                    m, per = score_centers(resnet, head, items, *common[1:3], args.image_size,
                                           common[-1], bf16=args.bf16)  # fmt: skip
                    rec[f"{sp} mAP@0.5"], rec[f"{sp} AP@0.5"] = m, per
            curve.append(rec)
            say(f"centernet step {step}: " + ", ".join(
                f"{sp} mAP@0.5 {rec[f'{sp} mAP@0.5']:.4f}" for sp in subsets if subsets[sp]
            ))  # fmt: skip

        t0 = time.perf_counter()
        model, prov = pretrain_centers(
            *common, log=say, bf16=args.bf16, offset_weight=args.offset_weight,
            checkpoint_every=args.eval_every, on_checkpoint=score,
        )  # fmt: skip
        # The head too, so that the dense detector itself can be scored again later.
        head_path = out.with_suffix(".head.pt")
        head_path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(final["head"].cpu().state_dict(), head_path)
        prov["head"] = {"file": head_path.name, "train_seconds": round(final["seconds"], 1)}
        if args.final_eval:
            for sp in ("val", "test"):
                items = _curve_items([root / s for s in split_scenes(meta, sp)], 10**9)
                t1 = time.perf_counter()
                m, per = score_centers(final["resnet"], final["head"], items, *common[1:3],
                                       args.image_size, common[-1], bf16=args.bf16)  # fmt: skip
                prov.setdefault("centernet_eval", {})[sp] = {
                    "mAP@0.5": m, "AP@0.5": per, "views": len(items),
                    "seconds": round(time.perf_counter() - t1, 1),
                }  # fmt: skip
                say(f"centernet {sp}: mAP@0.5 {m:.4f} on all {len(items)} views")
    else:
        model, prov = pretrain_resnet(*common, log=say, task=args.task)
    out.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save(model.cpu().state_dict(), buf)
    out.write_bytes(buf.getvalue())
    prov.update(dataset=str(root), threads=torch.get_num_threads(), weights_sha256=sha256_of(out))
    if curve:
        prov["centernet_map_curve"] = curve
    out.with_suffix(".json").write_text(json.dumps(prov, indent=1))
    print(
        f"wrote {out} ({prov['steps']} steps, {prov['task']}, loss {prov['loss_first']:.4f} -> "
        f"{prov['loss_last10']:.4f}, {prov['seconds']:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
