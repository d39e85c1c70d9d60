"""World diagnostics: can this world reward commonsense at all?

    cogrnav study diagnose --data runs/quick/data --out runs/quick/diagnose

Before asking whether COGR's prior helps a *learned* agent, ask whether the world holds
co-occurrence information a prior could use. Two measurements on a split's fixed episode list,
no training involved:

1. **Start statistics, per target.** How often the target is seen from the start view and in a
   360-degree look-around at the start position, against how often one of its *related* objects
   (the ``k`` categories the training rooms' co-occurrence prior ranks highest, ``M > 0``) is.
   A target seen from the start needs no commonsense; a related object seen where the target is
   not is the situation a prior can exploit.
2. **Scripted agents with the same perception and idealised motion.** Each one looks around at
   the start, then repeatedly walks (shortest path) to a seen, not yet visited object and looks
   around there; when the target is seen it walks to it and calls Done. They differ only in
   *which* seen object they walk to:

   - ``walk``: none: it explores by a random walk (forward 80 %, else a random turn);
   - ``cooc[uniform]``: a random seen object (M = 0: every object equally likely);
   - ``cooc[shuffled]``: the highest-ranked one under the scenes prior with rows permuted
     across targets (same values, wrong relations);
   - ``cooc[<prior>]``: the highest-ranked one under a real prior (the training rooms' scene
     statistics, the embedding stand-in, an LLM prior file, ...);
   - ``cooc[<split>-rooms]``: the co-occurrence of the evaluated rooms themselves, a prior no
     agent can have: the ceiling of what any prior could say about these rooms;

   - ``cooc[nearest]``, the positive control: the seen object lying nearest the target in
     *this* room (scene.json), the best any co-occurrence ranking could do; its gain over
     ``cooc[uniform]`` shows the diagnostic detects information where there is some;

   beside ``random`` (uniform actions) and ``oracle`` (shortest path, the ceiling). The gap
   ``cooc[scenes] - cooc[uniform]`` (paired over episodes, 95 % bootstrap) is how much success
   the best commonsense this world offers buys an agent that already perceives and moves
   perfectly. If it is not significant, no learned agent can be expected to profit from M here.

The scripted agents read the simulator state (shortest paths, "target visible within 1.5 m" for
Done): they isolate the information in the choice of where to go, not a deployable policy.
"Seen" is what the dataset's detections show (oracle or learned, as baked) or, with
``--seen gt_boxes``, every object with at least ``visibility_min_pixels`` pixels in view.
"""

from __future__ import annotations

import logging
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import tyro

from cogrnav.categories import object_type
from cogrnav.envs.core import EnvConfig
from cogrnav.envs.episodes import Episode
from cogrnav.envs.vector import BatchedObjectNav
from cogrnav.evaluate.agents import OracleAgent, RandomAgent
from cogrnav.offline.actions import DONE, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT
from cogrnav.offline.reader import DETR, OfflineDataset, OfflineScene, bfs_distance

log = logging.getLogger(__name__)

SCAN_STEPS = 8  # eight 45-degree turns: one full look-around


@dataclass
class DiagnoseConfig:
    """World diagnostics of one dataset split (see the module docstring)."""

    data: Path
    """Offline dataset root (dataset.json); its training split gives the scenes prior."""
    out: Path = Path("runs/diagnose")
    """Output folder: diagnostics.json, diagnostics.md, diagnostics.png."""
    train_data: Path | None = None
    """Dataset whose training split gives the scenes prior (default: --data). For the shift
    test: --data holds only test rooms baked under a placement shift, --train-data the
    unshifted world the agent would have trained in."""
    split: str = "test"
    """Split whose fixed episode list (ROOT/episodes/SPLIT.jsonl, else the generated one) is used."""
    targets: list[str] = field(default_factory=list)
    """Only the episodes of these target categories (e.g. the small objects a co-occurrence
    prior could point at: ``--targets CellPhone RemoteControl ...``); empty = every episode."""
    priors: list[Path] = field(default_factory=list)
    """More prior files (cogrnav-prior/1) to give the co-occurrence agent, e.g. the embedding
    stand-in or an LLM prior: each adds a row ``cooc[<file stem>]``."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """Seeds of the agents' random choices (exploration, ties): each agent runs every episode
    once per seed; intervals resample seeds and episodes."""
    related_k: int = 3
    """Related objects of a target: its ``k`` highest-M categories under the scenes prior."""
    seen: Literal["auto", "detections", "gt_boxes"] = "auto"
    """What the agents perceive: the baked detections (auto, when the file exists) or the
    ground-truth boxes with at least visibility_min_pixels pixels."""
    seen_within: float | None = None
    """Perception range in metres: with ``--seen gt_boxes``, only objects at most this far
    count as seen (None: any distance, like the oracle detector). A short range turns "walk to
    what you see" into a search, which is where a prior can help."""
    seen_min_pixels: int | None = None
    """With ``--seen gt_boxes``: pixels an object needs in view to count as seen (None: the
    dataset's visibility_min_pixels). A larger value models a real detector, which finds a
    large landmark from across the room but a small target only from close by."""
    target_seen_within: float | None = None
    """With ``--seen gt_boxes``: a perception range in metres for the family's target
    categories only (the rest keep ``--seen-within``). Models targets that can be seen only from
    next to them (inside or behind a receptacle) while landmarks are seen from afar: the
    structural change that makes where-to-look matter. On the RoboThor-like family the 10
    landmarks (CounterTop, Desk, Shelf, ...) keep their range; on AI2-Thor every category is a
    target, so it acts like ``--seen-within``."""
    forward: float = 0.8
    """Exploration: chance of MoveAhead (when it would move) instead of a random turn."""
    num_envs: int = 64
    """Episodes run side by side."""
    progress: bool = True
    """Progress bars (stderr)."""
    quiet: bool = False
    """Print only the tables, warnings and errors."""


# -- per-scene tables ---------------------------------------------------------------------------
def seen_table(
    scene: OfflineScene,
    mode: str,
    within: float | None = None,
    min_pixels: int | None = None,
    target_within: float | None = None,
) -> np.ndarray:
    """(V, C) bool: category ``c`` is seen in view ``v`` (at most ``within`` metres away; any
    distance when None, which ``mode="detections"`` requires: detections carry no distance).

    ``target_within`` gives the family's *target* categories a range of their own (the other
    categories, e.g. the RoboThor-like landmarks, keep ``within``): targets seen only from next
    to them, as if inside or behind their receptacle, while furniture is seen from afar."""
    C = len(scene.family.categories)
    if mode == "auto":
        mode = "detections" if scene.has_file(DETR) else "gt_boxes"
    if mode == "detections":
        if within is not None or min_pixels is not None or target_within is not None:
            raise ValueError(
                "--seen-within / --seen-min-pixels / --target-seen-within need --seen gt_boxes: "
                "the baked detections carry no distance and no pixel count"
            )
        return scene.detections(EnvConfig().detection_min_score).mask.copy()
    boxes = scene.gt_boxes
    if boxes is None:
        raise FileNotFoundError(
            f"{scene.path / 'gt_boxes.json'}: missing, needed by --seen gt_boxes; use "
            "--seen detections or re-bake the scene"
        )
    min_px = int(scene.meta.get("visibility_min_pixels", 1) if min_pixels is None else min_pixels)
    col = {c: j for j, c in enumerate(scene.family.categories)}
    targets = set(scene.family.targets)
    reach = {
        c: (target_within if target_within is not None and c in targets else within) for c in col
    }
    out = np.zeros((scene.num_views, C), bool)
    for key, rows in boxes.items():
        i = scene.index.get(key)
        if i is None:
            continue
        for r in rows:
            name = object_type(str(r[0]))
            j = col.get(name)
            if j is None:
                continue
            rng = reach[name]
            far = rng is not None and len(r) > 6 and float(r[6]) > rng
            if float(r[5]) >= min_px and not far:
                out[i, j] = True
    return out


@dataclass(frozen=True)
class Seen:
    """What the scripted agents perceive (:func:`seen_table`'s arguments)."""

    mode: str = "auto"
    within: float | None = None
    min_pixels: int | None = None
    target_within: float | None = None

    def table(self, scene: OfflineScene) -> np.ndarray:
        return seen_table(scene, self.mode, self.within, self.min_pixels, self.target_within)


def category_distance(scene: OfflineScene) -> np.ndarray:
    """(V, C) int32: fewest actions from each view to a view where an instance of category
    ``c`` is visible within the visibility distance (``visible_object_map``); -1 unreachable.

    The per-category twin of :meth:`OfflineScene.distance` (which covers the targets only; the
    RoboThor-like family has more categories than targets)."""
    return bfs_distance(scene.transitions, scene.visible_types(scene.family.categories))


@dataclass
class WorldTables:
    """Per-view tables of the env's scenes, concatenated in its global view order."""

    seen: np.ndarray  # (N, C) bool
    distance: np.ndarray  # (N, C) int32

    @classmethod
    def for_env(cls, env: BatchedObjectNav, seen: Seen) -> WorldTables:
        scenes = [a.scene for a in env.arrays]
        return cls(
            np.concatenate([seen.table(s) for s in scenes]),
            np.concatenate([category_distance(s) for s in scenes]),
        )


# -- the scripted agents ------------------------------------------------------------------------
class CooccurrenceAgent:
    """Look around, walk to the seen object ranked highest by ``matrix[target]``, look around
    there, repeat; walk to the target once seen and call Done when it is visible (module
    docstring). ``matrix=None``: never walk to objects, explore by a random walk instead.

    Reads the simulator state (``bind``): a diagnostic, not a deployable policy.
    """

    observations = "indices"

    def __init__(
        self,
        matrix: np.ndarray | Callable[[OfflineScene], np.ndarray] | None,
        seed: int = 0,
        seen: Seen | None = None,
        forward: float = 0.8,
        scan_steps: int = SCAN_STEPS,
    ) -> None:
        # (T, C), or a function of the scene giving its own (T, C) (the positive control).
        self.uses_objects = matrix is not None
        self.matrix_fn = matrix if callable(matrix) else None
        self.matrix = None if matrix is None or callable(matrix) else np.asarray(matrix, np.float32)
        self.rng = np.random.default_rng(seed)
        self.seen = seen or Seen()
        self.forward = float(forward)
        self.scan_steps = int(scan_steps)
        self.env: BatchedObjectNav | None = None

    def bind(self, env: BatchedObjectNav) -> None:
        self.env = env
        self.tables = WorldTables.for_env(env, self.seen)
        B, C = env.num_envs, self.tables.seen.shape[1]
        self.goal = np.full(B, -1, np.int64)  # category walked to, -1 none
        self.visited = np.zeros((B, C), bool)
        self.scan = np.zeros(B, np.int64)  # turns of the current look-around left
        fn = self.matrix_fn
        self.per_scene = (
            None if fn is None else np.stack([fn(a.scene) for a in env.arrays]).astype(np.float32)
        )  # (S, T, C)

    def act(self, obs: dict[str, np.ndarray], done_mask: np.ndarray) -> np.ndarray:
        env = self.env
        if env is None:
            raise RuntimeError("CooccurrenceAgent.act before bind(env)")
        tb = self.tables
        B = env.num_envs
        rows = np.arange(B)
        first = np.asarray(done_mask, bool)
        self.goal[first] = -1
        self.visited[first] = False
        self.scan[first] = self.scan_steps
        g = env.global_view()  # (B,)
        t = env.target  # (B,)
        tc = env.target_category[t]  # (B,)
        seen = tb.seen[g]  # (B, C)
        # The target, once seen, is the goal whatever was being done.
        self.goal = np.where(seen[rows, tc], tc, self.goal)
        has = self.goal >= 0
        dg = np.where(has, tb.distance[g, np.maximum(self.goal, 0)], -2)
        reached = has & (dg == 0) & (self.goal != tc)
        gave_up = has & (dg < 0)
        end = reached | gave_up
        self.visited[rows[end], self.goal[end]] = True
        self.scan[reached] = self.scan_steps
        self.goal[end] = -1
        if self.uses_objects:
            idle = (self.goal < 0) & (self.scan == 0)
            d_all = tb.distance[g]  # (B, C)
            cand = seen & ~self.visited & (d_all > 0)
            # Ties (a uniform M) break at random: the tiny noise never reorders distinct M values.
            rank = (
                self.per_scene[env.sid, t]
                if self.per_scene is not None
                else np.asarray(self.matrix)[t]
            )
            score = rank + self.rng.random(cand.shape, np.float32) * 1e-4
            score = np.where(cand, score, -np.inf)
            pick = idle & cand.any(axis=1)
            self.goal = np.where(pick, np.argmax(score, axis=1), self.goal)
        # Actions: walk to the goal > look around > explore.
        going = self.goal >= 0
        gi = np.maximum(self.goal, 0)
        d_now = tb.distance[g, gi]
        nxt = env.offsets[env.sid][:, None] + env.transitions[g]  # (B, 5) global next views
        d_next = tb.distance[nxt, gi[:, None]]  # (B, 5)
        good = (d_next == (d_now - 1)[:, None]) & (d_next >= 0)
        walk = np.argmax(good, axis=1)
        moves = env.transitions[g, MOVE_AHEAD] != env.view
        turn = np.where(self.rng.random(B) < 0.5, ROTATE_LEFT, ROTATE_RIGHT)
        explore = np.where(moves & (self.rng.random(B) < self.forward), MOVE_AHEAD, turn)
        scanning = ~going & (self.scan > 0)
        self.scan = np.where(scanning, self.scan - 1, self.scan)
        a = np.where(going, walk, np.where(scanning, ROTATE_RIGHT, explore))
        return np.where(env.visible[g, t], DONE, a).astype(np.int64)


def nearest_matrix(scene: OfflineScene) -> np.ndarray:
    """(T, C) float32: minus the distance (m, floor plane) from the nearest instance of target
    ``t`` to the nearest instance of category ``c`` in *this* scene (-100 when either is absent).

    Read from scene.json: the positive control. Ranking seen objects by it is the best any
    co-occurrence prior could do here ("walk to what lies nearest the target"), so its gain over
    ``cooc[uniform]`` shows whether the diagnostic can detect information where it exists."""
    fam = scene.family
    model = scene.scene_model()
    if model is None:
        raise FileNotFoundError(f"{scene.path / 'scene.json'}: missing (needed by cooc[nearest])")
    pos: dict[str, list[tuple[float, float]]] = {}
    for o in model.objects:
        pos.setdefault(o.type, []).append((o.center[0], o.center[2]))
    out = np.full((len(fam.targets), len(fam.categories)), -100.0, np.float32)
    for i, t in enumerate(fam.targets):
        for j, c in enumerate(fam.categories):
            if t in pos and c in pos:
                a, b = np.asarray(pos[t]), np.asarray(pos[c])
                out[i, j] = -float(np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1)).min())
    return out


# -- start statistics ---------------------------------------------------------------------------
def related_categories(matrix: np.ndarray, target_cat: np.ndarray, k: int) -> list[list[int]]:
    """Per target row of ``matrix`` (T, C): its ``k`` highest positive categories, the target's
    own category excluded."""
    out = []
    for t, row in enumerate(matrix):
        order = [int(c) for c in np.argsort(-row, kind="stable") if c != target_cat[t]]
        out.append([c for c in order[:k] if row[c] > 0])
    return out


def look_around(scene: OfflineScene, view: int, steps: int = SCAN_STEPS) -> list[int]:
    """Views met by turning right ``steps`` times from ``view`` (itself included)."""
    out, v = [view], view
    for _ in range(steps - 1):
        v = int(scene.transitions[v, ROTATE_RIGHT])
        out.append(v)
    return sorted(set(out))


def start_statistics(
    ds: OfflineDataset,
    episodes: Sequence[Any],
    related: list[list[int]],
    seen: Seen,
) -> tuple[list[dict[str, Any]], set[int]]:
    """Per target: episodes, and the % of them whose target / a related object is seen from the
    start view and in the look-around at the start position; and the ids of the *hidden-start*
    episodes (target not seen in that look-around: where a prior can matter)."""
    fam = ds.family
    tables: dict[str, np.ndarray] = {}
    acc: dict[str, dict[str, float]] = {}
    hidden: set[int] = set()
    for ep in episodes:
        sc = ds.scene(ep.scene)
        if sc.name not in tables:
            tables[sc.name] = seen.table(sc)
        vis = tables[sc.name]
        t = fam.target_index(ep.target)
        tc = fam.category_index(ep.target)
        v = sc.index[ep.start]
        around = look_around(sc, v)
        rel = related[t]
        a = acc.setdefault(
            ep.target, dict.fromkeys(("n", "t0", "t360", "r0", "r360", "r_not_t"), 0)
        )
        a["n"] += 1
        a["t0"] += bool(vis[v, tc])
        t360 = bool(vis[around, tc].any())
        a["t360"] += t360
        if not t360:
            hidden.add(int(ep.id))
        a["r0"] += bool(rel) and bool(vis[v, rel].any())
        r360 = bool(rel) and bool(vis[np.ix_(around, rel)].any())
        a["r360"] += r360
        a["r_not_t"] += r360 and not t360
    out = []
    for name in fam.targets:
        if name not in acc:
            continue
        a = acc[name]
        n = a["n"]
        t = fam.target_index(name)
        out.append(
            {
                "target": name,
                "episodes": int(n),
                "related": [fam.categories[c] for c in related[t]],
                "target_seen_start": 100 * a["t0"] / n,
                "target_seen_around": 100 * a["t360"] / n,
                "related_seen_start": 100 * a["r0"] / n,
                "related_seen_around": 100 * a["r360"] / n,
                "related_not_target_around": 100 * a["r_not_t"] / n,
            }
        )
    return out, hidden


# -- intervals ----------------------------------------------------------------------------------
def paired_gap(
    a: Sequence[Sequence[dict[str, Any]]],
    b: Sequence[Sequence[dict[str, Any]]],
    metric: str = "sr",
) -> dict[str, float]:
    """``metric`` (sr or spl) of a minus b, in points, with the 95 % bootstrap interval of
    :func:`cogrnav.evaluate.report.paired_difference`: ``a`` / ``b`` hold per-seed records of
    the same episode list; episodes are resampled jointly for both rows within room types, each
    row's seeds independently."""
    from cogrnav.evaluate.report import _episode_table, paired_difference

    ta = [_episode_table(r, metric, "all") or {} for r in a]
    tb = [_episode_table(r, metric, "all") or {} for r in b]
    d = paired_difference(ta, tb)
    if d is None:
        return {"diff": float("nan"), "lo": float("nan"), "hi": float("nan")}
    lo, hi = d.interval if d.interval is not None else (d.mean, d.mean)
    return {"diff": 100 * d.mean, "lo": 100 * lo, "hi": 100 * hi}


def verdict(lo: float, hi: float) -> str:
    """``significant gain`` / ``significant loss`` when the interval excludes 0."""
    from cogrnav.evaluate.report import verdict as claim

    v = claim(0.0, lo, hi)
    return {"holds": "significant gain", "reversed": "significant loss"}.get(v, v)


# -- the command --------------------------------------------------------------------------------
def _seen(cfg: DiagnoseConfig) -> Seen:
    return Seen(cfg.seen, cfg.seen_within, cfg.seen_min_pixels, cfg.target_seen_within)


def _agents(cfg: DiagnoseConfig, ds: OfflineDataset) -> tuple[dict[str, Any], dict[str, Any]]:
    """name -> factory(seed) of every row, and name -> :class:`Prior` of the cooc rows."""
    from cogrnav.commonsense.prior import load_prior, shuffled_prior, uniform_prior
    from cogrnav.commonsense.scenes import ScenesConfig, build_scenes_prior

    fam = ds.family
    seen = _seen(cfg)
    scenes = build_scenes_prior(
        list(fam.targets),
        list(fam.categories),
        ScenesConfig(data=cfg.train_data or ds.root, allow_unseen=True),
        family=fam.name,
    )
    # The evaluated split's own co-occurrence: a prior no agent may have (it reads the test
    # rooms), kept as the ceiling of what any prior could tell about them.
    leak = build_scenes_prior(
        list(fam.targets),
        list(fam.categories),
        ScenesConfig(data=ds.root, split=cfg.split, allow_unseen=True),
        family=fam.name,
    )
    leak.provenance["label"] = f"CEILING, reads the {cfg.split} rooms: " + leak.provenance["label"]
    priors = {
        "uniform": uniform_prior(list(fam.targets), list(fam.categories)),
        "shuffled": shuffled_prior(scenes, seed=0),
        "scenes": scenes,
        f"{cfg.split}-rooms": leak,
    }
    for p in cfg.priors:
        priors[p.stem] = load_prior(p)
    rows: dict[str, Any] = {
        "random": lambda s: RandomAgent(seed=s),
        "walk": lambda s: CooccurrenceAgent(None, s, seen, cfg.forward),
    }
    for name, pr in priors.items():
        m = pr.aligned(fam)
        rows[f"cooc[{name}]"] = lambda s, m=m: CooccurrenceAgent(m, s, seen, cfg.forward)
    rows["cooc[nearest]"] = lambda s: CooccurrenceAgent(nearest_matrix, s, seen, cfg.forward)
    rows["oracle"] = lambda s: OracleAgent()
    return rows, priors


def _only_targets(episodes: list[Episode], targets: list[str], ds: OfflineDataset) -> list[Episode]:
    """The episodes whose target is in ``targets``; a usage error naming the family's targets
    for an unknown name, or when none is left."""
    from cogrnav.errors import UsageError

    unknown = sorted(set(targets) - set(ds.family.targets))
    if unknown:
        raise UsageError(
            f"--targets: {', '.join(unknown)} not a target of the {ds.family.name} family "
            f"({', '.join(ds.family.targets)})"
        )
    keep = [e for e in episodes if e.target in set(targets)]
    if not keep:
        raise UsageError(f"--targets {' '.join(targets)}: no episode of {ds.root} has them")
    return keep


def diagnose(cfg: DiagnoseConfig) -> dict[str, Any]:
    """Run the diagnostics; writes OUT/diagnostics.{json,md,png} and returns the JSON."""
    from cogrnav.envs.episodes import episode_path, load_episode_list, make_episode_list
    from cogrnav.evaluate.metrics import summarize
    from cogrnav.evaluate.runner import evaluate

    t0 = time.perf_counter()
    ds = OfflineDataset(cfg.data)
    if episode_path(ds.root, cfg.split).exists():
        episodes = load_episode_list(ds.root, cfg.split)
    else:
        episodes = make_episode_list(ds, cfg.split)
    if cfg.targets:
        episodes = _only_targets(episodes, cfg.targets, ds)
    rows, priors = _agents(cfg, ds)
    fam = ds.family
    scenes_m = priors["scenes"].aligned(fam)
    target_cat = np.array([fam.category_index(t) for t in fam.targets])
    related = related_categories(scenes_m, target_cat, cfg.related_k)
    stats, hidden = start_statistics(ds, episodes, related, _seen(cfg))
    records: dict[str, list[list[dict[str, Any]]]] = {}
    results: dict[str, Any] = {}
    for name, make in rows.items():
        # The oracle is deterministic: one pass is all its seeds.
        seeds = cfg.seeds[:1] if name == "oracle" else cfg.seeds
        per_seed = []
        for s in seeds:
            log.info(f"diagnose: {name}, seed {s}")
            per_seed.append(
                evaluate(ds, cfg.split, make(s), episodes, num_envs=cfg.num_envs,
                         progress=cfg.progress, config=EnvConfig.for_eval(cfg.split, obs_features=False))
            )  # fmt: skip
        records[name] = per_seed
        sums = [summarize(r) for r in per_seed]
        hid = [summarize([x for x in r if int(x["id"]) in hidden]) for r in per_seed]
        results[name] = {
            "sr_all": 100 * float(np.mean([x["overall"]["all"]["sr"] for x in sums])),
            "spl_all": 100 * float(np.mean([x["overall"]["all"]["spl"] for x in sums])),
            "sr_l5": 100 * float(np.mean([x["overall"]["l5"]["sr"] for x in sums])),
            "spl_l5": 100 * float(np.mean([x["overall"]["l5"]["spl"] for x in sums])),
            "sr_by_room": {
                room: 100 * float(np.mean([x["by_room"][room]["all"]["sr"] for x in sums]))
                for room in sums[0]["by_room"]
            },
            "n_hidden": int(hid[0]["overall"]["all"]["n"]),
            "sr_hidden": 100 * float(np.mean([x["overall"]["all"]["sr"] for x in hid])),
            "spl_hidden": 100 * float(np.mean([x["overall"]["all"]["spl"] for x in hid])),
            "seeds": len(seeds),
        }
    pairs = [
        (k, "cooc[uniform]")
        for k in rows
        if k.startswith("cooc[") and k not in ("cooc[uniform]", "cooc[nearest]")
    ]
    pairs += [("walk", "cooc[uniform]"), ("cooc[scenes]", "cooc[shuffled]")]
    pairs += [(f"cooc[{cfg.split}-rooms]", "cooc[scenes]"), ("cooc[nearest]", "cooc[uniform]")]
    gaps: dict[str, dict[str, Any]] = {}
    for subset in ("all", "hidden"):
        for a, b in pairs:
            ra, rb = records[a], records[b]
            if subset == "hidden":
                if not hidden:
                    continue
                ra = [[x for x in r if int(x["id"]) in hidden] for r in ra]
                rb = [[x for x in r if int(x["id"]) in hidden] for r in rb]
            for m in ("sr", "spl"):
                key = f"{m.upper()}: {a} - {b}" + (" (hidden start)" if subset == "hidden" else "")
                gaps[key] = paired_gap(ra, rb, m)
    conf: dict[str, Any] = {
        k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()
    }
    conf["priors"] = [str(p) for p in cfg.priors]
    out: dict[str, Any] = {
        "format": "cogrnav-diagnostics/1",
        "dataset": str(ds.root),
        "dataset_meta": {k: ds.meta.get(k) for k in ("preset", "generator", "seed", "shift")},
        "split": cfg.split,
        "episodes": len(episodes),
        "seen": cfg.seen,
        "detections": _detections_label(ds, cfg.seen)
        + (f", within {cfg.seen_within:g} m" if cfg.seen_within is not None else "")
        + (f", >= {cfg.seen_min_pixels} px" if cfg.seen_min_pixels is not None else "")
        + (
            f", targets within {cfg.target_seen_within:g} m"
            if cfg.target_seen_within is not None
            else ""
        ),
        "priors": {
            k: {"label": p.label, "source": p.provenance.get("source")} for k, p in priors.items()
        },
        "start_statistics": stats,
        "agents": results,
        "gaps": {k: {**v, "verdict": verdict(v["lo"], v["hi"])} for k, v in gaps.items()},
        "config": conf,
        "machine": f"{platform.node()} ({platform.machine()}, {_cpus()} CPUs)",
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    cfg.out.mkdir(parents=True, exist_ok=True)
    from cogrnav.offline.io import write_json_atomic

    write_json_atomic(cfg.out / "diagnostics.json", out, indent=1)
    (cfg.out / "diagnostics.md").write_text(markdown(out))
    figure(out, cfg.out / "diagnostics.png")
    return out


def _detections_label(ds: OfflineDataset, seen: str) -> str:
    from cogrnav.train.aids import detector_label

    first = ds.scene(ds.scenes[0])
    if seen == "gt_boxes" or (seen == "auto" and not first.has_file(DETR)):
        return "ground-truth boxes (gt_boxes.json)"
    return f"baked detections: {detector_label(ds.root)}"


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def markdown(d: dict[str, Any]) -> str:
    """The diagnostics as Markdown: agents table, gaps with verdicts, per-target statistics."""
    lines = [
        f"# World diagnostics: {d['dataset']} / {d['split']}",
        "",
        f"{d['episodes']} fixed episodes"
        + (f" (targets: {', '.join(d['config']['targets'])})" if d["config"].get("targets") else "")
        + f"; agents perceive {d['detections']}; "
        f"{d['agents']['walk']['seeds']} seeds; {d['wall_s']:.0f} s on {d['machine']}. "
        "Scripted agents with idealised motion (shortest paths) and privileged Done: "
        "they measure the information in *where to go*, not a deployable policy.",
        "",
        f"*Hidden start*: the {_n_hidden(d)} episodes whose target is not seen in a "
        "look-around at the start position (where a prior can matter).",
        "",
        "| agent | SR ALL | SPL ALL | SR L>=5 | SPL L>=5 | SR hidden start | SPL hidden start |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in d["agents"].items():
        lines.append(
            f"| {name} | {r['sr_all']:.1f} | {r['spl_all']:.1f} | {r['sr_l5']:.1f} | "
            f"{r['spl_l5']:.1f} | {r['sr_hidden']:.1f} | {r['spl_hidden']:.1f} |"
        )
    lines += ["", "Priors: " + "; ".join(f"`{k}` = {v['label']}" for k, v in d["priors"].items())]
    lines += ["", "| gap (points, paired) | mean | 95 % interval | verdict |", "|---|---|---|---|"]
    for k, g in d["gaps"].items():
        lines.append(
            f"| {k} | {g['diff']:+.1f} | [{g['lo']:+.1f}, {g['hi']:+.1f}] | {g['verdict']} |"
        )
    lines += [
        "",
        "Start statistics (% of the target's episodes): seen from the start view / in a "
        "look-around at the start position; related = its top categories under the scenes prior.",
        "",
        "| target | episodes | related | target start | target around | related start | "
        "related around | related but not target, around |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in d["start_statistics"]:
        lines.append(
            f"| {s['target']} | {s['episodes']} | {', '.join(s['related']) or '-'} | "
            f"{s['target_seen_start']:.0f} | {s['target_seen_around']:.0f} | "
            f"{s['related_seen_start']:.0f} | {s['related_seen_around']:.0f} | "
            f"{s['related_not_target_around']:.0f} |"
        )
    tot = sum(s["episodes"] for s in d["start_statistics"]) or 1
    w = {
        k: sum(s[k] * s["episodes"] for s in d["start_statistics"]) / tot
        for k in ("target_seen_around", "related_not_target_around")
    }
    lines += [
        "",
        f"Over all episodes: the target is seen in the start look-around in "
        f"{w['target_seen_around']:.0f} %; a related object but not the target in "
        f"{w['related_not_target_around']:.0f} %.",
        "",
    ]
    return "\n".join(lines)


def _n_hidden(d: dict[str, Any]) -> int:
    return int(next(iter(d["agents"].values()))["n_hidden"])


def figure(d: dict[str, Any], path: Path) -> Path:
    """Bars: SR per agent, per room type and overall."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = list(d["agents"])
    rooms = list(next(iter(d["agents"].values()))["sr_by_room"]) + ["overall"]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(agents) * len(rooms) / 3), 3.6))
    w = 0.8 / len(agents)
    x = np.arange(len(rooms))
    for i, name in enumerate(agents):
        r = d["agents"][name]
        ys = [r["sr_by_room"][room] for room in rooms[:-1]] + [r["sr_all"]]
        ax.bar(x + (i - (len(agents) - 1) / 2) * w, ys, w, label=name)
    ax.set_xticks(x, rooms)
    ax.set_ylabel("SR (%)")
    ax.set_title(f"World diagnostics ({d['split']}, {d['detections']})", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(
        DiagnoseConfig,
        args=sys.argv[1:] if argv is None else argv,
        prog="cogrnav study diagnose",
        description=__doc__,
    )
    from cogrnav.cli import apply_quiet

    cfg = apply_quiet(cfg)
    d = diagnose(cfg)
    print(markdown(d))
    log.info(f"cogrnav study diagnose: wrote {cfg.out}/diagnostics.{{json,md,png}}")
    return 0
