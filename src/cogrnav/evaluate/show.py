"""``cogrnav show``: look at a baked scene — top-down map and first-person frames along a path.

cogrnav show --data data/smoke --scene FloorPlan1                       # map.png
cogrnav show --data data/smoke --episodes runs/x/eval/test.jsonl --index 3  # map + strip of episode 3
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from cogrnav.errors import DataError, UsageError


@dataclass
class ShowConfig:
    """What to draw."""

    data: Path
    """Dataset root (a folder with dataset.json)."""
    scene: str | None = None
    """Scene to draw; taken from the episode when --episodes is given."""
    episodes: Path | None = None
    """Per-episode JSON lines (from `cogrnav eval`); draws the trajectory of episode --index."""
    index: int = 0
    """Which line of --episodes to draw."""
    start: str | None = None
    """Viewpoint key to start a trajectory from (with --actions)."""
    actions: str | None = None
    """Comma-separated action ids (0 MoveAhead .. 5 Done) replayed from --start."""
    target: str | None = None
    """Object type to highlight (defaults to the episode's target)."""
    out: Path = Path("show")
    """Output prefix: writes OUT_map.png and, for a trajectory, OUT_strip.png."""
    frames: int = 8
    """First-person frames in the strip (evenly spaced along the trajectory)."""


def replay(
    transitions: np.ndarray, index: dict[str, int], keys: list[str], start: str, actions: list[int]
) -> list[str]:
    """Viewpoint keys visited when ``actions`` are taken from ``start`` (Done ends the path)."""
    from cogrnav.evaluate.figures import replay_path

    try:
        return replay_path(transitions, index, keys, start, actions)
    except KeyError as e:
        raise DataError(
            f"start viewpoint {start!r} is not a node of this scene's graph.json"
        ) from e


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cogrnav.evaluate.topdown import draw_scene
    from cogrnav.offline.reader import OfflineDataset
    from cogrnav.scenes.model import Scene

    cfg = tyro.cli(
        ShowConfig,
        args=sys.argv[1:] if argv is None else argv,
        prog="cogrnav show",
        description=__doc__,
    )
    ds = OfflineDataset(cfg.data)
    scene_name, start, actions, target = cfg.scene, cfg.start, None, cfg.target
    title_extra = ""
    if cfg.episodes is not None:
        lines = [ln for ln in cfg.episodes.read_text().splitlines() if ln.strip()]
        if not 0 <= cfg.index < len(lines):
            raise UsageError(
                f"{cfg.episodes}: has {len(lines)} episodes, --index {cfg.index} is out of range"
            )
        try:
            ep = json.loads(lines[cfg.index])
            scene_name, start, actions = ep["scene"], ep["start"], [int(a) for a in ep["actions"]]
        except (ValueError, KeyError, TypeError) as e:
            raise DataError(
                f"{cfg.episodes}: episode {cfg.index} is not a `cogrnav eval` record ({e!r}); "
                f"write one with `cogrnav eval --episodes-out FILE`"
            ) from None
        target = target or ep["target"]
        title_extra = f" — find {ep['target']}: {'success' if ep.get('success') else 'failure'}, SPL {ep.get('spl', 0):.2f}"
    elif cfg.actions is not None:
        actions = [int(a) for a in cfg.actions.split(",") if a.strip()]
    if scene_name is None:
        raise UsageError("name a scene with --scene (or give --episodes)")
    sc = ds.scene(scene_name)
    scene_json = cfg.data / scene_name / "scene.json"
    if not scene_json.exists():
        raise DataError(
            f"{scene_json} is missing: the top-down map needs our scene.json (bake with cogrnav bake)"
        )
    scene = Scene.load(scene_json)
    path = None
    if actions is not None:
        if start is None:
            raise UsageError("--actions needs --start (a viewpoint key such as '1.25|0.50|90|0')")
        path = replay(sc.transitions, sc.index, sc.keys, start, actions)
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_scene(ax, scene, highlight=[target] if target else (), path=path)
    ax.set_title(ax.get_title() + title_extra, fontsize=9)
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    map_png = Path(f"{cfg.out}_map.png")
    fig.savefig(map_png, dpi=150, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {map_png}")
    if path:
        n = min(cfg.frames, len(path))
        picks = sorted({round(i * (len(path) - 1) / max(n - 1, 1)) for i in range(n)})
        fig, axes = plt.subplots(1, len(picks), figsize=(2.2 * len(picks), 2.6))
        for ax_i, i in zip(np.atleast_1d(axes), picks, strict=True):
            ax_i.imshow(sc.image(path[i]))
            ax_i.set_title(f"t={i}", fontsize=8)
            ax_i.axis("off")
        strip_png = Path(f"{cfg.out}_strip.png")
        fig.savefig(strip_png, dpi=120, bbox_inches="tight")
        plt.close(fig)
        print(f"wrote {strip_png}")
    return 0
