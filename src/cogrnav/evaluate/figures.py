"""Figures of ``cogrnav report``: learning curves and trajectory maps (paper Figs. 5-6).

* :func:`learning_curves` - training SR and SPL vs frames, one line per run (from metrics.jsonl).
* :func:`trajectory_figure` - top-down scene (walls, furniture, reachable points) with the agent's
  path in red, the target instances as yellow boxes and the terminal visibility cone in white,
  the style of Figs. 5/6. The path is the episode's actions replayed through the dataset graph.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cogrnav.offline.actions import DONE

FOV_DEG = 90.0
VISIBILITY_M = 1.5


def _mpl() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: Path, footnote: str, width: int = 150) -> Path:
    """Lay out, print the footnote (the runs' aids) under the plots, write the PNG, close."""
    plt = _mpl()
    fig.tight_layout()
    _footnote(fig, footnote, width=width)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def smooth(y: Sequence[float], k: int) -> np.ndarray:
    """Trailing moving average over ``k`` points (NaNs skipped)."""
    a = np.asarray(y, dtype=float)
    if k <= 1 or a.size == 0:
        return a
    out = np.empty_like(a)
    for i in range(a.size):
        w = a[max(0, i - k + 1) : i + 1]
        w = w[np.isfinite(w)]
        out[i] = w.mean() if w.size else np.nan
    return out


def _footnote(fig: Any, text: str, width: int = 150) -> None:
    """Wrap ``text`` (the training aids) under the axes; leaves room for it."""
    if not text:
        return
    import textwrap

    lines = textwrap.wrap(text, width)
    fig.text(0.01, 0.01, "\n".join(lines), fontsize=6.5, va="bottom", ha="left")
    fig.subplots_adjust(bottom=min(0.5, 0.12 + 0.045 * len(lines)))


def learning_curves(
    series: Sequence[tuple[str, list[dict[str, Any]]]],
    out: Path,
    title: str = "",
    window: int = 5,
    footnote: str = "",
) -> Path:
    """SR and SPL vs frames, one line per ``(label, metrics rows)``; writes ``out`` (PNG).
    ``footnote`` (the runs' training aids) is printed under the plots."""
    plt = _mpl()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for label, rows in series:
        rows = [r for r in rows if r.get("frames") is not None]
        if not rows:
            continue
        x = [r["frames"] for r in rows]
        for ax, key in zip(axes, ("sr", "spl"), strict=True):
            y = [np.nan if r.get(key) is None else 100.0 * r[key] for r in rows]
            ax.plot(x, smooth(y, window), label=label, lw=1.5)
    for ax, name in zip(axes, ("SR (%)", "SPL (%)"), strict=True):
        ax.set_xlabel("training frames")
        ax.set_ylabel(f"training {name}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    return _save(fig, out, footnote)


def val_curves(
    series: Sequence[tuple[str, int, list[tuple[int, float]]]],
    out: Path,
    title: str = "",
    footnote: str = "",
) -> Path:
    """Validation SR (%) of every scored checkpoint vs training frames: one line per
    ``(model, seed, [(frames, sr in [0, 1]), ...])``, one colour per model (its seeds share it)."""
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(7, 3.8))
    models = list(dict.fromkeys(m for m, _, _ in series))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for model, seed, pts in series:
        pts = sorted(pts)
        if not pts:
            continue
        c = colours[models.index(model) % len(colours)]
        first = all(s != model for s, _, _ in series[: series.index((model, seed, pts))])
        ax.plot([f for f, _ in pts], [100 * v for _, v in pts], "-o", color=c, ms=3, lw=1.2,
                label=model if first else None)  # fmt: skip
    ax.set_xlabel("training frames")
    ax.set_ylabel("val SR (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, out, footnote, width=110)


def room_bars(
    groups: dict[str, list[dict[str, Any]]],
    out: Path,
    title: str = "",
    footnote: str = "",
) -> Path:
    """Test SR (%) per room type and overall: a bar per model (mean over seeds) and a dot per seed.
    ``groups``: model -> its seeds' ``metrics.summarize`` dicts."""
    plt = _mpl()
    rooms = list(dict.fromkeys(room for ss in groups.values() for s in ss for room in s["by_room"]))
    cols = [*rooms, "overall"]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(cols) * max(1, len(groups)) / 2.5), 3.8))
    w = 0.8 / max(1, len(groups))
    x = np.arange(len(cols))
    for i, (model, ss) in enumerate(groups.items()):
        per_seed = np.array(
            [
                [
                    100 * float((s["overall"] if c == "overall" else s["by_room"].get(c, {}))
                                .get("all", {}).get("sr", np.nan))
                    for c in cols
                ]
                for s in ss
            ]
        )  # fmt: skip  # (seeds, cols)
        xs = x + (i - (len(groups) - 1) / 2) * w
        ax.bar(xs, np.nanmean(per_seed, axis=0), w, label=f"{model} ({len(ss)} seeds)")
        for row in per_seed:
            ax.plot(xs, row, "k.", ms=3)
    ax.set_xticks(x, cols)
    ax.set_ylabel("test SR (%)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, ncol=2)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, out, footnote)


def replay_path(
    transitions: np.ndarray,
    index: dict[str, int],
    keys: list[str],
    start: str,
    actions: Sequence[int],
) -> list[str]:
    """Viewpoint keys visited from ``start`` taking ``actions`` (failed moves stay; Done ends)."""
    if start not in index:
        raise KeyError(f"start viewpoint {start!r} is not in the scene's graph.json")
    v = index[start]
    path = [start]
    for a in actions:
        if int(a) == DONE:
            break
        v = int(transitions[v, int(a)])
        path.append(keys[v])
    return path


def _cone(x: float, z: float, rotation: float) -> list[tuple[float, float]]:
    """Polygon of the visibility cone: FOV 90 deg, 1.5 m, heading 0 = +z, 90 = +x."""
    pts = [(x, z)]
    for k in range(13):
        a = math.radians(rotation - FOV_DEG / 2 + FOV_DEG * k / 12)
        pts.append((x + VISIBILITY_M * math.sin(a), z + VISIBILITY_M * math.cos(a)))
    return pts


def trajectory_figure(
    dataset_root: Path,
    record: dict[str, Any],
    out: Path,
    title: str | None = None,
    ax: Any = None,
) -> Path | None:
    """Draw one episode record (scene, start, actions, target) as Fig. 5/6; writes ``out``.

    Returns None (and draws nothing) when the scene has no ``scene.json`` (lineage data).
    """
    from matplotlib.patches import Polygon

    from cogrnav.evaluate.topdown import draw_scene
    from cogrnav.offline.reader import OfflineDataset
    from cogrnav.scenes.model import Scene, parse_viewpoint_key

    ds = OfflineDataset(dataset_root)
    sc = ds.scene(record["scene"])
    scene_file = Path(dataset_root) / record["scene"] / "scene.json"
    if not scene_file.is_file():
        return None
    scene = Scene.load(scene_file)
    path = replay_path(sc.transitions, sc.index, sc.keys, record["start"], record["actions"])
    plt = _mpl()
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(5, 5))
    draw_scene(ax, scene, highlight=(), path=None, show_grid=True, label_objects=False)
    ax.set_facecolor("0.25")
    for o in scene.objects:
        if o.type == record["target"]:
            ax.add_patch(
                Polygon(
                    o.corners_xz(), closed=True, fill=False, edgecolor="yellow", lw=2.5, zorder=10
                )
            )
    pts = [parse_viewpoint_key(k) for k in path]
    xs, zs = [p[0] for p in pts], [p[1] for p in pts]
    ex, ez, er, _ = pts[-1]
    ax.add_patch(
        Polygon(
            _cone(ex, ez, er),
            closed=True,
            facecolor="white",
            alpha=0.45,
            edgecolor="white",
            zorder=8,
        )
    )
    ax.plot(xs, zs, color="red", lw=2.2, zorder=11)
    ax.scatter([xs[0]], [zs[0]], s=50, color="red", edgecolor="white", zorder=12, label="start")
    ax.scatter([ex], [ez], s=60, marker="X", color="white", edgecolor="red", zorder=12, label="end")
    ok = "success" if record.get("success") else "failure"
    ax.set_title(
        title
        or f"{record['scene']}: find {record['target']} ({ok}, {record.get('length', len(record['actions']))} "
        f"steps, optimal {record.get('optimal_length', '?')})",
        fontsize=8,
    )
    ax.set_aspect("equal")
    if own:
        fig.tight_layout()
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=130)
        plt.close(fig)
    return out


def trajectory_grid(
    dataset_root: Path,
    records: Sequence[dict[str, Any]],
    out: Path,
    labels: Sequence[str] | None = None,
    footnote: str = "",
) -> Path | None:
    """Several episodes side by side (one panel each), like a row of Fig. 5; ``footnote`` (the
    run's training aids) is printed under them."""
    plt = _mpl()
    recs = list(records)
    if not recs:
        return None
    fig, axes = plt.subplots(1, len(recs), figsize=(4.2 * len(recs), 4.4), squeeze=False)
    drawn = 0
    for i, rec in enumerate(recs):
        label = labels[i] if labels else None
        if trajectory_figure(dataset_root, rec, out, title=label, ax=axes[0][i]) is not None:
            drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    return _save(fig, out, footnote, width=60 * len(recs))
