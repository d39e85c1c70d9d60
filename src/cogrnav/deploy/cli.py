"""``cogrnav deploy sim|bag``: closed-loop continuous evaluation, and a policy over a ROS 2 bag.

    cogrnav deploy sim --checkpoint RUN --data D --split test --max-episodes 8 --out deploy/
    cogrnav deploy bag --checkpoint RUN --in BAG --out BAG2 --target Television

Exit codes (:mod:`cogrnav.errors`): 0 done, 1 data error (checkpoint, dataset, bag), 2 usage
error (a bad flag, a detector that does not match the checkpoint, a target COCO lacks).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import tyro

from cogrnav.errors import UsageError, check_range

log = logging.getLogger(__name__)


@dataclass
class SimConfig:
    """Drive a checkpoint in the embedded renderer off the grid and print the gap table
    (offline grid evaluation / continuous / continuous + actuation noise)."""

    checkpoint: Path
    """a `cogrnav train` run folder or checkpoint file"""
    data: Path | None = None
    """the dataset it was trained on (default: the one its config names)"""
    split: str = "test"
    """split whose fixed episodes are run (ROOT/episodes/{split}.jsonl)"""
    max_episodes: int | None = None
    """at most this many episodes, balanced over room types and scenes"""
    out: Path = Path("deploy_sim")
    """folder for gap.json, the per-episode records and the GIFs"""
    detector: str = "auto"
    """online detector: auto (the one the checkpoint was trained on), oracle (the renderer's id
    buffer), dataset (the dataset's trained DETR), hf:FOLDER (a local transformers COCO DETR, e.g. a
    saved facebook/detr-resnet-50), none"""
    allow_detector_mismatch: bool = False
    """run a detector other than the one the checkpoint was trained on"""
    prior: Path | None = None
    """a prior file to check against the checkpoint's stored prior (refused when they differ)"""
    compare_detector: str | None = None
    """also run the continuous rows with this detector (e.g. dataset: the learned DETR beside
    the oracle); implies --allow-detector-mismatch for it"""
    camera_height: float | None = None
    """camera height (m); default the dataset's (1.0 on the paper's TurtleBot4)"""
    translation_noise: float = 0.025
    """std (m) of a MoveAhead's forward and sideways error in the noisy row"""
    rotation_noise: float = 2.0
    """std (degrees) of the heading error of every move and rotation in the noisy row"""
    move: float = 0.25
    """MoveAhead distance (m)"""
    rotate: float = 45.0
    """rotation angle (degrees)"""
    look: float = 30.0
    """camera tilt step (degrees)"""
    max_steps: int | None = None
    """override the evaluation step caps (100; 200 LivingRoom; 500 apartments)"""
    grid: bool = True
    """also run the offline grid evaluation of the same episodes (the table's first row)"""
    videos: bool = True
    """write a GIF per episode of the noisy run (first-person with boxes + top-down path)"""
    seed: int = 0
    """seed of the actuation noise"""
    device: str = "cpu"
    """torch device: cpu, cuda, auto"""
    threads: int = 1
    """torch CPU threads (1 is often fastest on a shared machine)"""
    progress: bool = True
    """print a line per finished episode; --no-progress hides them"""
    quiet: bool = False
    """print only the gap table, warnings and errors: no status or per-episode lines"""


@dataclass
class BagConfig:
    """Run a checkpoint on the camera frames of a ROS 2 bag; write the decided commands to a new
    bag (geometry_msgs/Twist on /cmd_vel, std_msgs/String action names on /cogrnav/action)."""

    checkpoint: Path
    """a `cogrnav train` run folder or checkpoint file"""
    in_: Annotated[Path, tyro.conf.arg(name="in")]
    """input rosbag2 folder (MCAP or sqlite3, as `ros2 bag record` writes it)"""
    out: Path
    """output rosbag2 folder (must not exist)"""
    target: str
    """target object name, e.g. Television"""
    data: Path | None = None
    """the dataset it was trained on (default: the one its config names)"""
    topic: str | None = None
    """camera topic (default: the first sensor_msgs/Image or CompressedImage topic)"""
    detector: str = "auto"
    """online detector: dataset, hf:FOLDER, none (oracle needs the simulator)"""
    allow_detector_mismatch: bool = False
    """run a detector other than the one the checkpoint was trained on"""
    prior: Path | None = None
    """a prior file to check against the checkpoint's stored prior (refused when they differ)"""
    storage: str = "mcap"
    """output storage: mcap or sqlite3"""
    linear_speed: float = 0.2
    """MoveAhead forward speed (m/s); the node's max speed"""
    angular_speed: float = 0.6
    """rotation speed (rad/s)"""
    device: str = "cpu"
    """torch device: cpu, cuda, auto"""
    threads: int = 1
    """torch CPU threads"""
    progress: bool = True
    """accepted like every long verb's --no-progress (this subcommand shows no bar)"""
    quiet: bool = False
    """print only the summary, warnings and errors"""


def _fmt(x: float) -> str:
    return "nan" if x != x else f"{100 * x:.1f}"


def gap_table(rows: list[tuple[str, str, dict[str, Any]]]) -> str:
    """Markdown table: setting | detector | episodes | SR | SPL | SR L>=5 | SPL L>=5."""
    lines = [
        "| setting | detector | episodes | SR (%) | SPL (%) | SR L>=5 (%) | SPL L>=5 (%) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, det, summary in rows:
        a, b = summary["overall"]["all"], summary["overall"]["l5"]
        lines.append(
            f"| {name} | {det} | {a['n']} | {_fmt(a['sr'])} | {_fmt(a['spl'])} | "
            f"{_fmt(b['sr'])} | {_fmt(b['spl'])} |"
        )
    return "\n".join(lines)


def _online_agent(cfg: SimConfig | BagConfig) -> Any:
    """The online agent both verbs drive: the run's checkpoint with the flags' detector, prior
    and device (mismatches with the training provenance are refused there)."""
    from cogrnav.deploy.agent import load_online_agent

    return load_online_agent(
        cfg.checkpoint,
        cfg.data,
        cfg.detector,
        cfg.device,
        prior=cfg.prior,
        allow_detector_mismatch=cfg.allow_detector_mismatch,
    )


def run_sim(cfg: SimConfig, echo: bool = True) -> dict[str, Any]:
    """``cogrnav deploy sim``: returns ``{"rows": [...], "table": str}`` and writes ``cfg.out``."""
    from cogrnav.deploy.agent import load_online_agent
    from cogrnav.deploy.sim import Actuation, evaluate_continuous
    from cogrnav.envs.episodes import episode_path, load_episode_list, make_episode_list
    from cogrnav.evaluate.metrics import summarize, write_records
    from cogrnav.evaluate.select import episode_subset
    from cogrnav.perception.data import apply_threads

    check_range("--max-episodes", cfg.max_episodes)
    check_range("--max-steps", cfg.max_steps)
    if cfg.translation_noise < 0 or cfg.rotation_noise < 0:
        raise UsageError("--translation-noise and --rotation-noise must be >= 0")
    apply_threads(cfg.threads)
    agent = _online_agent(cfg)
    from cogrnav.offline.reader import OfflineDataset

    ds = OfflineDataset(agent.provenance["data"])
    if episode_path(ds.root, cfg.split).exists():
        episodes = load_episode_list(ds.root, cfg.split)
    else:
        episodes = make_episode_list(ds, cfg.split, seed=cfg.seed)
    episodes = episode_subset(episodes, cfg.max_episodes)
    if not episodes:
        from cogrnav.errors import DataError

        raise DataError(f"split {cfg.split!r} of {ds.root} has no episodes")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    det = str(agent.detector.info.get("kind"))
    rows: list[tuple[str, str, dict[str, Any]]] = []
    if cfg.grid:
        from cogrnav.evaluate.runner import evaluate
        from cogrnav.train.policy import load_policy

        grid = evaluate(
            ds,
            cfg.split,
            load_policy(cfg.checkpoint, agent.device),
            episodes=episodes,
            max_steps=cfg.max_steps,
            progress=False,
        )
        write_records(out / "grid.jsonl", grid)
        trained = str(agent.provenance.get("trained_detector") or "baked")
        rows.append(("grid (offline)", f"{trained} (baked)", summarize(grid)))
    act = Actuation(cfg.move, cfg.rotate, cfg.look)
    noisy = dataclasses.replace(
        act, translation_noise=cfg.translation_noise, rotation_noise=cfg.rotation_noise
    )
    settings: list[tuple[str, Actuation, Path | None, str]] = [
        ("continuous", act, None, "continuous.jsonl")
    ]
    settings.append(
        (
            f"continuous + noise (σ {cfg.translation_noise:g} m, {cfg.rotation_noise:g}°)",
            noisy,
            out / "videos" if cfg.videos else None,
            "continuous_noise.jsonl",
        )
    )
    agents = [(agent, det, "")]
    if cfg.compare_detector is not None:
        other = load_online_agent(
            cfg.checkpoint,
            ds.root,
            cfg.compare_detector,
            cfg.device,
            allow_detector_mismatch=True,
        )
        kind = str(other.detector.info.get("kind"))
        agents.append((other, kind, f"_{kind}"))
    for ag, kind, suffix in agents:
        for name, a, video_dir, fname in settings:
            if echo:
                log.info(f"{name}, {kind} detector: {len(episodes)} episodes")
            recs = evaluate_continuous(
                ag,
                ds,
                episodes,
                a,
                cfg.camera_height,
                cfg.seed,
                cfg.max_steps,
                cfg.split,
                None if video_dir is None else video_dir.with_name(video_dir.name + suffix),
                progress=echo and cfg.progress,
            )
            write_records(out / fname.replace(".jsonl", f"{suffix}.jsonl"), recs)
            rows.append((name, kind, summarize(recs)))
    table = gap_table(rows)
    camera = cfg.camera_height if cfg.camera_height is not None else "dataset's"
    result = {
        "table": table,
        "rows": [{"setting": n, "detector": d, "summary": s} for n, d, s in rows],
        "provenance": agent.provenance,
        "config": {k: str(v) if isinstance(v, Path) else v for k, v in vars(cfg).items()},
        "camera_height": camera,
    }
    (out / "gap.json").write_text(json.dumps(result, indent=1, default=str))
    if echo:
        print(f"\nSim-to-continuous gap ({cfg.split}, camera height {camera}):\n{table}")
        log.info(
            f"wrote {out / 'gap.json'}" + (f" and {out / 'videos'}/*.gif" if cfg.videos else "")
        )
    return result


def run_bag(cfg: BagConfig, echo: bool = True) -> dict[str, Any]:
    """``cogrnav deploy bag``: see :func:`cogrnav.deploy.bag.run_on_bag`."""
    from cogrnav.deploy.bag import run_on_bag
    from cogrnav.deploy.motion import MotionParams
    from cogrnav.perception.data import apply_threads

    if cfg.storage not in ("mcap", "sqlite3"):
        raise UsageError(f"--storage must be mcap or sqlite3, not {cfg.storage!r}")
    if Path(cfg.out).exists():
        raise UsageError(f"--out {cfg.out} exists; rosbag2 writes a new folder, choose another")
    apply_threads(cfg.threads)
    agent = _online_agent(cfg)
    summary = run_on_bag(
        agent,
        cfg.in_,
        cfg.out,
        cfg.target,
        topic=cfg.topic,
        storage=cfg.storage,
        motion=MotionParams(linear_speed=cfg.linear_speed, angular_speed=cfg.angular_speed),
    )
    if echo:
        print(json.dumps(summary, indent=1))
    return summary


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    subs = {"sim": SimConfig, "bag": BagConfig}
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in subs:
        print(
            "usage: cogrnav deploy {sim,bag} [options]\n\n"
            "  sim   closed-loop continuous evaluation in the embedded renderer (gap table, GIFs)\n"
            "  bag   run a checkpoint on a ROS 2 bag's camera frames, write /cmd_vel Twists",
            file=sys.stderr if argv and argv[0] not in ("-h", "--help") else sys.stdout,
        )
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    cfg: Any = tyro.cli(subs[argv[0]], args=argv[1:], prog=f"cogrnav deploy {argv[0]}")
    from cogrnav.cli import apply_quiet

    apply_quiet(cfg)
    if isinstance(cfg, SimConfig):
        run_sim(cfg)
    else:
        run_bag(cfg)
    return 0
