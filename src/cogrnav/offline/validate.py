"""``cogrnav validate ROOT``: check an offline dataset file by file, naming what is wrong.

Every problem is a :class:`~cogrnav.offline.errors.DatasetError` naming the scene, the file, the
key and the fix. :func:`validate` collects them all into a :class:`Report` (and, by default,
raises the first one, as the contract in docs/contracts.md says).

Checks, per scene: required files exist and parse; graph nodes are exactly grid x 8 headings x
horizons; every edge obeys the action rules (docs/dataset-format.md "graph.json"); visibility
and optimal-action keys exist in the graph and the optimal actions agree with the BFS distances;
HDF5 feature files hold one correctly shaped dataset (or group) per key; images decode; stage
markers are present. Per dataset: dataset.json fields and episode lists.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import h5py
import numpy as np
import tyro

from cogrnav.categories import FAMILIES
from cogrnav.offline import reader as R
from cogrnav.offline.actions import (
    DONE,
    MOVE_AHEAD,
    NUM_ACTIONS,
    NUM_MOVES,
    ROTATION_STEP,
    expected_target,
    heading_step,
)
from cogrnav.offline.errors import DatasetError
from cogrnav.offline.images import decode
from cogrnav.scenes.model import GRID_SIZE, parse_viewpoint_key, viewpoint_key

# Files each bake stage must leave in a scene folder (our format / the lineage's real data).
STAGE_FILES: dict[str, tuple[str, ...]] = {
    "world": (R.GRAPH, R.GRID, R.VISIBLE, R.OPTIMAL, R.SCENE_JSON, R.GT_BOXES),
    "resnet18": (R.RESNET,),
    "detr": (R.DETR,),
    "images": (R.IMAGES,),
}
LINEAGE_STAGE_FILES: dict[str, tuple[str, ...]] = {
    "world": (R.GRAPH, R.GRID),  # + one visibility file (R.VISIBILITY_FILES), checked in run()
    "resnet18": (R.RESNET,),
    "detr": (R.DETR,),
    "images": (R.IMAGES,),
}
FILE_STAGE = {f: s for s, fs in STAGE_FILES.items() for f in fs} | {R.IMAGES: "world"}
DATASET_FIELDS = ("format", "family", "image_size", "targets", "categories", "splits")
EPISODE_FIELDS = ("id", "scene", "room_type", "target", "start", "optimal_length")
MAX_KEYS_SHOWN = 3  # keys listed per problem before "... and N more"


@dataclass
class SceneSummary:
    """What the validator saw in one scene folder."""

    name: str
    split: str
    room_type: str
    views: int = 0
    edges: int = 0
    files: list[str] = field(default_factory=list)
    errors: int = 0


@dataclass
class Report:
    """All problems found in a dataset. ``ok`` is True when there are no errors."""

    root: Path
    errors: list[DatasetError] = field(default_factory=list)
    warnings: list[DatasetError] = field(default_factory=list)
    scenes: list[SceneSummary] = field(default_factory=list)
    episodes: dict[str, int] = field(default_factory=dict)  # split -> episodes checked

    @property
    def ok(self) -> bool:
        return not self.errors

    def raise_first(self) -> None:
        """Raise the first error (mentioning how many more there are)."""
        if not self.errors:
            return
        e = self.errors[0]
        more = len(self.errors) - 1
        msg = e.message + (
            f" (and {more} more problems: `cogrnav validate {self.root}` lists them)"
            if more
            else ""
        )
        raise DatasetError(e.scene, e.file, e.key, msg)


def _few(keys: Sequence[str]) -> str:
    shown = ", ".join(repr(k) for k in keys[:MAX_KEYS_SHOWN])
    return shown + (
        f" ... and {len(keys) - MAX_KEYS_SHOWN} more" if len(keys) > MAX_KEYS_SHOWN else ""
    )


class _SceneChecker:
    """Checks one scene folder; appends to the report's error list."""

    def __init__(
        self, ds: R.OfflineDataset, name: str, require: Iterable[str], images: str, report: Report
    ) -> None:
        self.ds, self.name, self.report = ds, name, report
        self.root = ds.root
        self.dir = ds.root / name
        self.require = tuple(require)
        self.images = images
        split = next((s for s, names in ds.meta.get("splits", {}).items() if name in names), "?")
        self.summary = SceneSummary(name, split, ds.room_type(name))
        self.keys: list[str] = []
        self.keyset: set[str] = set()
        # Lineage data, or a dataset `bake --source lineage` derived from it: AI2-THOR's own
        # graphs (other headings, physics-decided moves), so only the format is held to ours.
        self.lin = ds.lineage or ds.meta.get("generator") == "lineage"

    def err(self, file: str, key: str, msg: str, fix: bool = True) -> None:
        if fix:
            stage = FILE_STAGE.get(file.split("/")[0]) if file else None
            msg = f"{msg}; {R.rebake_hint(self.root, self.name, stage, self.ds.lineage)}"
        self.report.errors.append(DatasetError(self.name, file, key, msg))
        self.summary.errors += 1

    def warn(self, file: str, key: str, msg: str) -> None:
        self.report.warnings.append(DatasetError(self.name, file, key, msg))

    def json(self, fname: str) -> Any | None:
        try:
            return json.loads((self.dir / fname).read_text())
        except json.JSONDecodeError as e:
            self.err(
                fname,
                f"line {e.lineno}",
                f"malformed JSON ({e.msg} at line {e.lineno} column {e.colno})",
            )
        except OSError as e:
            self.err(fname, "", f"cannot read ({e.strerror})")
        return None

    def run(self) -> SceneSummary:
        if not self.dir.is_dir():
            self.err("", "", f"scene folder missing under {self.root}")
            return self.summary
        table = LINEAGE_STAGE_FILES if self.lin else STAGE_FILES
        needed = {f for s in self.require for f in table.get(s, ())}
        for f in sorted(needed):
            if not (self.dir / f).exists():
                self.err(f, "", "required file missing")
        if (
            self.ds.lineage
            and "world" in self.require
            and not any((self.dir / v).exists() for v in R.VISIBILITY_FILES)
        ):
            self.err(
                R.VISIBLE, "", f"required file missing (nor {R.VISIBLE_LEGACY} / {R.METADATA})"
            )
        self.summary.files = sorted(p.name for p in self.dir.iterdir() if p.is_file())
        if not self.ds.lineage:
            for s in self.require:
                if (
                    s in ("world", "resnet18", "detr")
                    and not (self.dir / ".stages" / f"{s}.done").exists()
                ):
                    self.err(
                        f".stages/{s}.done",
                        "",
                        f"stage {s!r} has not finished for this scene (bake incomplete)",
                    )
        ok_graph = self.check_graph()
        vis = next((v for v in R.VISIBILITY_FILES[:2] if (self.dir / v).exists()), None)
        if ok_graph and vis is not None and (vis == R.VISIBLE or self.ds.lineage):
            self.check_visible(vis)
        if ok_graph and (self.dir / R.OPTIMAL).exists():
            self.check_optimal()
        for fname, check in (
            (R.RESNET, self.check_resnet),
            (R.DETR, self.check_detr),
            (R.IMAGES, self.check_images),
        ):
            if ok_graph and (self.dir / fname).exists():
                self.check_h5(fname, check)
        for fname in (R.SCENE_JSON, R.GT_BOXES):
            if (self.dir / fname).exists():
                data = self.json(fname)
                if fname == R.GT_BOXES and isinstance(data, dict):
                    bad = [k for k in data if k not in self.keyset]
                    if bad and self.keyset:
                        self.err(fname, bad[0], f"keys not in graph.json: {_few(bad)}")
        return self.summary

    # -- graph + grid ------------------------------------------------------------------------
    def check_graph(self) -> bool:
        if not (self.dir / R.GRAPH).exists():
            return False
        data = self.json(R.GRAPH)
        if data is None:
            return False
        try:
            nodes, edges = R.parse_graph(data)
        except (ValueError, KeyError, TypeError) as e:
            self.err(R.GRAPH, "", f"not a networkx node-link graph ({e})")
            return False
        bad = [k for k in nodes if not _is_key(k)]
        if bad:
            self.err(
                R.GRAPH,
                bad[0],
                f"nodes are not viewpoint keys 'x.xx|z.zz|rotation|horizon': {_few(bad)}",
            )
            return False
        self.keys = sorted(set(nodes))
        self.keyset = set(self.keys)
        self.summary.views, self.summary.edges = len(self.keys), len(edges)
        cells: set[tuple[int, int]] = set()
        grid = self.json(R.GRID) if (self.dir / R.GRID).exists() else None
        if grid is not None:
            try:
                cells = {
                    (round(float(p["x"]) / GRID_SIZE), round(float(p["z"]) / GRID_SIZE))
                    for p in grid
                }
            except (KeyError, TypeError, ValueError) as e:
                self.err(R.GRID, "", f"expected a list of {{x, y, z}} points ({e!r})")
                grid = None
        if grid is not None:
            self.check_nodes(cells)
        self.check_edges(edges, cells if grid is not None else None)
        return True

    def check_nodes(self, cells: set[tuple[int, int]]) -> None:
        node_cells = {_cell(k) for k in self.keys}
        off_grid = sorted(k for k in self.keys if _cell(k) not in cells)
        if off_grid:
            self.err(R.GRAPH, off_grid[0], f"nodes at points not in grid.json: {_few(off_grid)}")
        if self.lin:
            return  # the lineage's data may use other headings/horizons; only check positions
        horizons = [int(h) for h in self.ds.meta.get("horizons", (0, 30))]
        want = {
            viewpoint_key(i * GRID_SIZE, j * GRID_SIZE, r, h)
            for i, j in cells for r in range(0, 360, ROTATION_STEP) for h in horizons
        }  # fmt: skip
        missing = sorted(want - self.keyset)
        extra = sorted(self.keyset - want)
        if missing:
            self.err(
                R.GRAPH,
                missing[0],
                f"{len(missing)} viewpoints of grid x 8 headings x horizons {horizons} are not graph nodes: {_few(missing)}",
            )
        if extra:
            self.err(
                R.GRAPH,
                extra[0],
                f"{len(extra)} nodes are not grid x 8 headings x horizons {horizons}: {_few(extra)}",
            )
        unused = sorted(cells - node_cells)
        if unused:
            self.warn(R.GRID, "", f"{len(unused)} grid points have no viewpoint in graph.json")

    def check_edges(
        self, edges: list[tuple[str, str, int | None]], cells: set[tuple[int, int]] | None
    ) -> None:
        step = R.rotation_step_of(self.keys) if self.lin else ROTATION_STEP
        no_action: list[str] = []
        wrong: list[str] = []
        corner: list[str] = []
        seen: dict[tuple[str, int], str] = {}
        dup: list[str] = []
        for u, v, a in edges:
            if a is None:
                if not self.ds.lineage:
                    no_action.append(u)
                continue
            if not 0 <= a < NUM_MOVES:
                wrong.append(f"{u} -[{a}]-> {v}")
                continue
            if expected_target(u, a, step) != v:
                wrong.append(f"{u} -[{a}]-> {v}")
                continue
            if a == MOVE_AHEAD and cells is not None and not self.lin:
                dx, dz = heading_step(parse_viewpoint_key(u)[2])
                i, j = _cell(u)
                if dx and dz and not ((i + dx, j) in cells and (i, j + dz) in cells):
                    corner.append(u)
            if seen.setdefault((u, a), v) != v:
                dup.append(u)
        if no_action:
            self.err(
                R.GRAPH,
                no_action[0],
                f"{len(no_action)} edges have no 'action' attribute: from {_few(no_action)}",
            )
        if wrong:
            self.err(
                R.GRAPH,
                wrong[0].split(" ")[0],
                f"{len(wrong)} edges break the action rules (action index -> wrong target view): {_few(wrong)}",
            )
        if corner:
            self.err(
                R.GRAPH,
                corner[0],
                f"{len(corner)} diagonal MoveAhead edges cut a corner (an orthogonal neighbour is not reachable): from {_few(corner)}",
            )
        if dup:
            self.err(
                R.GRAPH, dup[0], f"{len(dup)} views have two edges for the same action: {_few(dup)}"
            )
        if not self.ds.lineage:
            # Rotations always succeed; LookUp/LookDown succeed within the horizon range.
            missing = []
            for k in self.keys:
                for a in range(1, NUM_MOVES):
                    t = expected_target(k, a, step)
                    if t in self.keyset and (k, a) not in seen:
                        missing.append(f"{k} [{a}]")
            if missing:
                self.err(
                    R.GRAPH,
                    missing[0].split(" ")[0],
                    f"{len(missing)} rotate/look edges are missing: {_few(missing)}",
                )

    # -- JSON maps ---------------------------------------------------------------------------
    def check_visible(self, fname: str = R.VISIBLE) -> None:
        data = self.json(fname)
        if data is None:
            return
        if not isinstance(data, dict):
            self.err(fname, "", "expected an object {objectId: [viewpoint key, ...]}")
            return
        for oid, keys in data.items():
            if "|" not in oid:
                self.err(fname, oid, "object id is not 'Type|+x.xx|+y.yy|+z.zz'")
            bad = (
                [k for k in keys if k not in self.keyset]
                if isinstance(keys, list)
                else ["<not a list>"]
            )
            if bad:
                self.err(fname, oid, f"viewpoint keys not in graph.json: {_few(bad)}")

    def check_optimal(self) -> None:
        data = self.json(R.OPTIMAL)
        if data is None:
            return
        if not isinstance(data, dict):
            self.err(R.OPTIMAL, "", "expected an object {key: {target type: action}}")
            return
        bad = [k for k in data if k not in self.keyset]
        if bad:
            self.err(R.OPTIMAL, bad[0], f"keys not in graph.json: {_few(bad)}")
        try:
            sc = R.OfflineScene(
                self.dir, self.ds.family, self.ds.meta, self.summary.room_type, self.ds.lineage
            )
        except DatasetError:
            return  # already reported by the file checks
        targets = {t: i for i, t in enumerate(self.ds.family.targets)}
        wrong: list[str] = []
        for k, per_type in data.items():
            if k not in sc.index or not isinstance(per_type, dict):
                continue
            v = sc.index[k]
            for typ, a in per_type.items():
                if not isinstance(a, int) or not 0 <= a < NUM_ACTIONS:
                    wrong.append(f"{k}/{typ}={a!r}")
                    continue
                t = targets.get(typ)
                if t is None:
                    continue
                d = sc.distance(t)
                if a == DONE:
                    good = bool(sc.visible_targets[v, t])
                else:
                    good = d[v] > 0 and d[sc.transitions[v, a]] == d[v] - 1
                if not good:
                    wrong.append(f"{k}/{typ}={a}")
        if wrong:
            self.err(
                R.OPTIMAL,
                wrong[0].split("/")[0],
                f"{len(wrong)} entries are not optimal w.r.t. graph.json + visibility (BFS): {_few(wrong)}",
            )

    # -- HDF5 --------------------------------------------------------------------------------
    def check_h5(self, fname: str, check: Any) -> None:
        try:
            with h5py.File(self.dir / fname, "r") as f:
                check(f)
        except OSError as e:
            self.err(fname, "", f"not a readable HDF5 file ({e})")

    def _missing_keys(self, fname: str, f: h5py.File) -> list[str]:
        missing = [k for k in self.keys if k not in f]
        if missing:
            self.err(
                fname,
                missing[0],
                f"{len(missing)} of {len(self.keys)} viewpoints have no entry: {_few(missing)}",
            )
        extra = [k for k in f if k not in self.keyset]
        if extra:
            self.warn(fname, extra[0], f"{len(extra)} entries are not graph.json keys")
        return missing

    def check_resnet(self, f: h5py.File) -> None:
        missing = set(self._missing_keys(R.RESNET, f))
        shapes = [(1, 512, 7, 7)] + ([(512, 7, 7)] if self.lin else [])
        for k in self.keys:
            if k in missing:
                continue
            d = f[k]
            if not isinstance(d, h5py.Dataset):
                self.err(R.RESNET, k, "expected a dataset, found a group")
                return
            if tuple(d.shape) not in shapes or d.dtype not in (np.float16, np.float32):
                last = " (channels-last)" if tuple(d.shape)[-1:] == (512,) else ""
                self.err(
                    R.RESNET,
                    k,
                    f"expected (1, 512, 7, 7) float16, found {tuple(d.shape)} {d.dtype}{last}",
                )
                return  # one shape error per file is enough; the stage wrote them all alike
            if not np.isfinite(d[()]).all():
                self.err(R.RESNET, k, "feature map holds NaN/inf")
                return

    def check_detr(self, f: h5py.File) -> None:
        missing = set(self._missing_keys(R.DETR, f))
        C = len(self.ds.family.categories)
        for k in self.keys:
            if k in missing:
                continue
            g = f[k]
            if isinstance(g, h5py.Dataset) and self.ds.lineage:  # VTNet's packed rows
                if g.ndim != 2 or g.shape[1] < R.PACKED_MIN_WIDTH:
                    self.err(R.DETR, k, f"packed detection rows: expected shape (K, >= {R.PACKED_MIN_WIDTH}), found {tuple(g.shape)}")  # fmt: skip
                    return
                if not np.isfinite(g[()]).all():
                    self.err(R.DETR, k, "packed detection rows hold NaN/inf")
                    return
                continue
            if not isinstance(g, h5py.Group):
                self.err(
                    R.DETR,
                    k,
                    "expected a group with features/scores/labels/bboxes, found a dataset",
                )
                return
            absent = [n for n in ("features", "scores", "labels", "bboxes") if n not in g]
            if absent:
                self.err(R.DETR, k, f"group lacks {absent}")
                return
            K = g["scores"].shape[0] if g["scores"].ndim == 1 else -1
            want = {"features": (K, 256), "scores": (K,), "labels": (K,), "bboxes": (K, 4)}
            for n, shp in want.items():
                if tuple(g[n].shape) != shp:
                    self.err(R.DETR, f"{k}/{n}", f"expected shape {shp}, found {tuple(g[n].shape)}")
                    return
            if not np.issubdtype(g["labels"].dtype, np.integer):
                self.err(
                    R.DETR, f"{k}/labels", f"expected integer labels, found {g['labels'].dtype}"
                )
                return
            if not (np.isfinite(g["features"][()]).all() and np.isfinite(g["scores"][()]).all()):
                self.err(R.DETR, f"{k}/features", "features or scores hold NaN/inf")
                return
            lab = g["labels"][()]
            if lab.size and (lab.min() < 0 or lab.max() >= C):
                self.err(
                    R.DETR,
                    f"{k}/labels",
                    f"labels must index dataset.json categories (0..{C - 1}), found {int(lab.min())}..{int(lab.max())}",
                )
                return

    def check_images(self, f: h5py.File) -> None:
        missing = set(self._missing_keys(R.IMAGES, f))
        present = [k for k in self.keys if k not in missing]
        if self.images == "none" or not present:
            return
        if self.images == "sample":
            idx = np.linspace(0, len(present) - 1, num=min(8, len(present))).round().astype(int)
            present = [present[i] for i in sorted(set(idx.tolist()))]
        W, H = (self.ds.meta.get("image_size") or R.DEFAULT_IMAGE_SIZE)[:2]
        for k in present:
            data = np.asarray(f[k][()])
            try:
                img = data if data.ndim == 3 else decode(data)
            except Exception as e:  # Pillow raises several types for corrupt bytes
                self.err(R.IMAGES, k, f"image bytes do not decode ({type(e).__name__}: {e})")
                return
            if img.shape != (H, W, 3):
                self.err(
                    R.IMAGES,
                    k,
                    f"image is {img.shape}, dataset.json image_size says (H, W, 3) = ({H}, {W}, 3)",
                )
                return


def _is_key(k: str) -> bool:
    try:
        return viewpoint_key(*parse_viewpoint_key(k)) == k or bool(
            re.fullmatch(r"-?\d+\.\d+\|-?\d+\.\d+\|-?\d+(\.0)?\|-?\d+(\.0)?", k)
        )
    except (ValueError, TypeError):
        return False


def _cell(k: str) -> tuple[int, int]:
    x, z, _, _ = parse_viewpoint_key(k)
    return round(x / GRID_SIZE), round(z / GRID_SIZE)


def _check_meta(ds: R.OfflineDataset, report: Report) -> None:
    if ds.lineage:
        report.warnings.append(
            DatasetError(
                "",
                R.DATASET_JSON,
                "",
                "absent: reading as the lineage's AI2-Thor offline data (splits from scene names)",
            )
        )
        return
    m = ds.meta
    fix = f"re-run `cogrnav bake --out {ds.root}`"

    def bad(key: str, msg: str) -> None:
        report.errors.append(DatasetError("", R.DATASET_JSON, key, f"{msg}; {fix}"))

    for k in DATASET_FIELDS:
        if k not in m:
            bad(k, "field missing")
    if "format" in m and m["format"] != R.FORMAT:
        bad("format", f"expected {R.FORMAT!r}, found {m['format']!r}")
    if "family" in m and m["family"] not in FAMILIES:
        bad("family", f"expected one of {sorted(FAMILIES)}, found {m['family']!r}")
    size = m.get("image_size")
    if size is not None and not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(s, int) and s > 0 for s in size)
    ):
        bad("image_size", f"expected [width, height] positive ints, found {size!r}")
    cats, targets = m.get("categories", []), m.get("targets", [])
    if isinstance(cats, list) and isinstance(targets, list):
        missing = [t for t in targets if t not in cats]
        if missing:
            bad("targets", f"targets must be categories too; not in categories: {missing}")
    splits = m.get("splits", {})
    if not isinstance(splits, dict) or not all(isinstance(v, list) for v in splits.values()):
        bad("splits", "expected {split: [scene, ...]}")
    else:
        for split, names in splits.items():
            unsafe = [n for n in names if not R.is_safe_scene_name(n)]
            if unsafe:
                bad(
                    f"splits.{split}",
                    f"scene names must be plain folder names inside the root: {_few(unsafe)}",
                )
        rts = m.get("scene_room_types", {})
        no_rt = [s for names in splits.values() for s in names if s not in rts]
        if no_rt:
            report.warnings.append(
                DatasetError(
                    "",
                    R.DATASET_JSON,
                    "scene_room_types",
                    f"no room type for {_few(no_rt)} (inferred from the name)",
                )
            )


def _check_episodes(ds: R.OfflineDataset, report: Report, scenes: set[str]) -> None:
    edir = ds.root / "episodes"
    if not edir.is_dir():
        return
    targets = set(ds.family.targets)
    fix = f"delete {edir} and re-create it with `cogrnav.envs.episodes.write_episode_lists({str(ds.root)!r})`"
    for path in sorted(edir.glob("*.jsonl")):
        split = path.stem
        fname = f"episodes/{path.name}"
        split_scenes = set(ds.meta.get("splits", {}).get(split, []))
        n = 0
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or str(e)
            report.errors.append(DatasetError("", fname, "", f"cannot be read ({reason}); {fix}"))
            continue
        for lineno, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            where = f"line {lineno}"

            def bad(msg: str, where: str = where, fname: str = fname) -> None:
                report.errors.append(DatasetError("", fname, where, f"{msg}; {fix}"))

            try:
                ep = json.loads(line)
            except json.JSONDecodeError as e:
                bad(f"malformed JSON ({e.msg})")
                continue
            n += 1
            if not isinstance(ep, dict):
                bad(f"expected a JSON object with {list(EPISODE_FIELDS)}, found {line.strip()!r}")
                continue
            absent = [f for f in EPISODE_FIELDS if f not in ep]
            if absent:
                bad(f"fields missing: {absent}")
                continue
            if split_scenes and ep["scene"] not in split_scenes:
                bad(f"scene {ep['scene']!r} is not in split {split!r} of dataset.json")
                continue
            if ep["target"] not in targets:
                bad(f"target {ep['target']!r} is not a {ds.family.name} target")
                continue
            if ep["scene"] not in scenes:
                continue  # scene not being validated (or missing; reported with the scene)
            try:
                sc = ds.scene(ep["scene"])
            except DatasetError:
                continue
            if ep["start"] not in sc.index:
                bad(f"start {ep['start']!r} is not a viewpoint of {ep['scene']}")
                continue
            d = int(sc.distance(ds.family.target_index(ep["target"]))[sc.index[ep["start"]]])
            if d < 0 or d + 1 != int(ep["optimal_length"]):
                bad(
                    f"optimal_length {ep['optimal_length']} disagrees with the graph (BFS gives {d + 1 if d >= 0 else 'unreachable'})"
                )
        report.episodes[split] = n


def validate(
    root: str | Path,
    scenes: Sequence[str] | None = None,
    require: Sequence[str] = ("world",),
    images: Literal["all", "sample", "none"] = "sample",
    raise_on_error: bool = True,
) -> Report:
    """Check the dataset at ``root`` (all scenes of every split, or ``scenes``).

    ``require`` names the bake stages whose files must exist (``world``, ``resnet18``, ``detr``,
    ``images``); files that exist are checked whether required or not. ``images`` decodes every
    image, a sample of 8 per scene, or none. With ``raise_on_error`` the first
    :class:`DatasetError` is raised; otherwise inspect ``Report.errors``.
    """
    root = Path(root)
    unknown = [s for s in require if s not in STAGE_FILES]
    if unknown:
        from cogrnav.errors import UsageError

        raise UsageError(
            f"--require: unknown stage(s) {unknown}; choose from {sorted(STAGE_FILES)}"
        )
    try:
        ds = R.OfflineDataset(root, cache_size=2, strict=False)
    except DatasetError as e:
        if raise_on_error:
            raise
        return Report(root, errors=[e])
    report = Report(root)
    _check_meta(ds, report)
    if any(e.key in ("format", "family") or e.key.startswith("splits") for e in report.errors):
        # Every later check depends on these fields: report them alone.
        if raise_on_error:
            report.raise_first()
        return report
    names = list(scenes) if scenes else ds.scenes
    if not names:
        where = f"{root / R.DATASET_JSON} lists" if not ds.lineage else f"{root} holds"
        report.errors.append(
            DatasetError(
                "",
                R.DATASET_JSON if not ds.lineage else "",
                "splits",
                f"{where} no scenes: nothing to train or evaluate on; bake some with "
                f"`cogrnav bake --out {root}`",
            )
        )
    if not scenes:
        listed = set(names)
        stray = sorted(
            p.name
            for p in root.iterdir()
            if p.is_dir() and (p / R.GRAPH).exists() and p.name not in listed
        )
        if stray:
            report.warnings.append(
                DatasetError(
                    "", R.DATASET_JSON, "splits", f"scene folders in no split: {_few(stray)}"
                )
            )
    for name in names:
        report.scenes.append(_SceneChecker(ds, name, require, images, report).run())
    _check_episodes(ds, report, set(names))
    if raise_on_error:
        report.raise_first()
    return report


@dataclass
class ValidateConfig:
    """Check an offline dataset, naming every broken scene, file and key."""

    root: Annotated[Path, tyro.conf.Positional]
    """dataset root (the folder with dataset.json); ``--data ROOT`` works too"""
    scenes: tuple[str, ...] = ()
    """only these scenes (default: every scene of every split)"""
    require: tuple[str, ...] = ("world",)
    """bake stages whose files must exist: world, resnet18, detr, images"""
    images: Literal["all", "sample", "none"] = "sample"
    """decode every image, 8 per scene, or none"""
    max_errors: int = 50
    """print at most this many errors"""


def print_report(report: Report, max_errors: int = 50) -> None:
    """Rich summary: one row per scene, then the errors and warnings."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    con = Console()
    t = Table(title=escape(f"cogrnav validate {report.root}"))
    for col in ("scene", "split", "room", "views", "edges", "files", "errors"):
        t.add_column(
            col, justify="right" if col in ("views", "edges", "files", "errors") else "left"
        )
    for s in report.scenes:
        style = "red" if s.errors else "green"
        t.add_row(
            escape(s.name),
            escape(s.split),
            escape(s.room_type),
            str(s.views),
            str(s.edges),
            str(len(s.files)),
            f"[{style}]{s.errors}[/{style}]",
        )
    con.print(t)
    if report.episodes:
        con.print(
            "episode lists: " + ", ".join(f"{k} {v}" for k, v in sorted(report.episodes.items()))
        )
    # Messages hold literal brackets (keys like [format], [FloorPlan1|...]): escape them, or rich
    # would take them for markup and print nothing.
    for w in report.warnings[:max_errors]:
        con.print(f"[yellow]warning[/yellow] {escape(str(w))}", markup=True, highlight=False)
    for e in report.errors[:max_errors]:
        con.print(f"[red]error[/red] {escape(str(e))}", highlight=False)
    if len(report.errors) > max_errors:
        con.print(f"... and {len(report.errors) - max_errors} more errors")
    verdict = "[green]OK[/green]" if report.ok else f"[red]{len(report.errors)} errors[/red]"
    con.print(f"{len(report.scenes)} scenes checked: {verdict}")


def _data_as_root(argv: list[str]) -> list[str]:
    """``--data DIR`` (the other verbs' spelling) as the positional root, placed first so that
    a tuple option such as ``--scenes A B`` cannot take it."""
    for i, a in enumerate(argv):
        if a == "--data" and i + 1 < len(argv):
            return [argv[i + 1], *argv[:i], *argv[i + 2 :]]
        if a.startswith("--data="):
            return [a.split("=", 1)[1], *argv[:i], *argv[i + 1 :]]
    return argv


def main(argv: list[str] | None = None) -> int:
    import sys

    argv = _data_as_root(list(sys.argv[1:] if argv is None else argv))
    cfg = tyro.cli(ValidateConfig, args=argv, prog="cogrnav validate")
    report = validate(cfg.root, cfg.scenes or None, cfg.require, cfg.images, raise_on_error=False)
    print_report(report, cfg.max_errors)
    return 0 if report.ok else 1


__all__ = ["DatasetError", "Report", "SceneSummary", "ValidateConfig", "main", "validate"]
