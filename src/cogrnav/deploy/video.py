"""Per-episode GIF: the first-person frame with the detector's boxes beside the top-down path."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from cogrnav.scenes.model import Scene


def _topdown(
    scene: Scene, target: str, size: int
) -> tuple[Image.Image, tuple[float, float, float]]:
    xs = [v for w in scene.walls for v in (w.x0, w.x1)] or [0.0, 1.0]
    zs = [v for w in scene.walls for v in (w.z0, w.z1)] or [0.0, 1.0]
    x0, z0 = min(xs), min(zs)
    span = max(max(xs) - x0, max(zs) - z0, 1e-3)
    pad = 6
    s = (size - 2 * pad) / span
    tx = (x0, z0, s)
    img = Image.new("RGB", (size, size), (245, 245, 240))
    d = ImageDraw.Draw(img)

    def px(x: float, z: float) -> tuple[float, float]:
        return pad + (x - x0) * s, size - pad - (z - z0) * s  # z up

    for o in sorted(scene.objects, key=lambda o: o.parent is not None):
        colour = (220, 40, 40) if o.type == target else (170, 170, 170)
        if o.parent is not None and o.type != target:
            continue
        d.polygon([px(*c) for c in o.corners_xz()], fill=colour)
    for w in scene.walls:
        d.line([px(w.x0, w.z0), px(w.x1, w.z1)], fill=(30, 30, 30), width=2)
    for o in scene.objects:  # targets on top of the walls (wall-mounted ones), at least a dot
        if o.type == target:
            cx, cy = px(o.center[0], o.center[2])
            d.ellipse([cx - 4, cy - 4, cx + 4, cy + 4], outline=(220, 40, 40), width=2)
    return img, tx


def episode_gif(
    path: Path,
    scene: Scene,
    target: str,
    frames: Sequence[np.ndarray],
    rows: Sequence[dict[str, np.ndarray]],
    poses: Sequence[tuple[float, float, float]],
    categories: Sequence[str],
    actions: Sequence[str],
    ms_per_frame: int = 250,
) -> Path:
    """Write ``path`` (GIF): per step the frame (boxes: target red, others yellow), the
    top-down map with the path so far and the agent's heading, and the action taken."""
    if not frames:
        raise ValueError("episode_gif: no frames")
    h = max(160, frames[0].shape[0])
    base, (x0, z0, s) = _topdown(scene, target, h)
    pad = 6
    out: list[Image.Image] = []
    tidx = list(categories).index(target) if target in categories else -1
    for k, frame in enumerate(frames):
        fp = Image.fromarray(frame)
        sx = h / frame.shape[0]
        fp = fp.resize((round(frame.shape[1] * sx), h), Image.Resampling.NEAREST)
        d = ImageDraw.Draw(fp)
        r = rows[k] if k < len(rows) else {}
        for lab, box in zip(r.get("labels", []), r.get("bboxes", []), strict=False):
            colour = (255, 40, 40) if int(lab) == tidx else (255, 220, 0)
            d.rectangle([float(v) * sx for v in box], outline=colour, width=2)
        td = base.copy()
        dd = ImageDraw.Draw(td)
        pts = [(pad + (x - x0) * s, h - pad - (z - z0) * s) for x, z, _ in poses[: k + 1]]
        if len(pts) > 1:
            dd.line(pts, fill=(40, 90, 220), width=2)
        cx, cy = pts[-1]
        hd = math.radians(poses[k][2])
        dd.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=(40, 90, 220))
        dd.line([cx, cy, cx + 10 * math.sin(hd), cy - 10 * math.cos(hd)], fill=(0, 0, 0), width=2)
        canvas = Image.new("RGB", (fp.width + td.width, h + 14), (255, 255, 255))
        canvas.paste(fp, (0, 0))
        canvas.paste(td, (fp.width, 0))
        label = actions[k] if k < len(actions) else ""
        ImageDraw.Draw(canvas).text((3, h + 1), f"{k + 1}: {target} -> {label}", fill=(0, 0, 0))
        out.append(canvas)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out[0].save(path, save_all=True, append_images=out[1:], duration=ms_per_frame, loop=0)
    return path
