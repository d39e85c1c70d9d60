"""The commonsense study (`cogrnav study`): world diagnostics, the scripted agents, paired gaps,
and the resumable training parts."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from cogrnav.envs.core import EnvConfig
from cogrnav.envs.episodes import load_episode_list
from cogrnav.envs.vector import BatchedObjectNav
from cogrnav.evaluate.diagnose import (
    CooccurrenceAgent,
    Seen,
    WorldTables,
    category_distance,
    look_around,
    nearest_matrix,
    paired_gap,
    seen_table,
    verdict,
)
from cogrnav.evaluate.runner import evaluate
from cogrnav.offline.actions import DONE, ROTATE_RIGHT
from cogrnav.offline.reader import OfflineDataset


def test_category_distance_matches_target_distance(smoke_root: Path) -> None:
    ds = OfflineDataset(smoke_root)
    for name in ds.scenes:
        sc = ds.scene(name)
        d = category_distance(sc)
        # AI2-Thor-like: categories are the targets, so the two BFS tables must agree exactly.
        assert np.array_equal(d, sc.distances())


def test_seen_tables_agree_for_oracle_detections(smoke_root: Path) -> None:
    # The smoke bake's oracle detections are the gt boxes with >= visibility_min_pixels pixels.
    sc = OfflineDataset(smoke_root).scene("FloorPlan1")
    det, gt = seen_table(sc, "detections"), seen_table(sc, "gt_boxes")
    assert det.any()
    assert np.array_equal(det, gt)


def test_perception_range_and_pixels_only_remove_sightings(smoke_root: Path) -> None:
    sc = OfflineDataset(smoke_root).scene("FloorPlan1")
    full = seen_table(sc, "gt_boxes")
    near = seen_table(sc, "gt_boxes", within=1.0)
    big = seen_table(sc, "gt_boxes", min_pixels=400)
    for part in (near, big):
        assert not (part & ~full).any()  # a subset of the default sightings
        assert part.sum() < full.sum()  # and a strict one on this scene
    with pytest.raises(ValueError, match="--seen gt_boxes"):
        seen_table(sc, "detections", within=2.0)


def test_target_range_applies_to_the_targets_only(smoke_root: Path) -> None:
    import dataclasses

    sc = OfflineDataset(smoke_root).scene("FloorPlan1")
    full = seen_table(sc, "gt_boxes")
    near = seen_table(sc, "gt_boxes", within=1.0)
    # On AI2-Thor every category is a target: the target range is the range.
    assert np.array_equal(seen_table(sc, "gt_boxes", target_within=1.0), near)
    # With half the categories as targets (the RoboThor-like family's split into targets and
    # landmarks), the other half keeps being seen from any distance.
    cats = sc.family.categories
    half = set(cats[: len(cats) // 2])
    sc.family = dataclasses.replace(sc.family, targets=tuple(c for c in cats if c in half))
    mixed = seen_table(sc, "gt_boxes", target_within=1.0)
    is_target = np.array([c in half for c in cats])
    assert np.array_equal(mixed[:, is_target], near[:, is_target])
    assert np.array_equal(mixed[:, ~is_target], full[:, ~is_target])
    assert (near[:, ~is_target] != full[:, ~is_target]).any()  # the test can tell them apart
    with pytest.raises(ValueError, match="--target-seen-within"):
        seen_table(sc, "detections", target_within=1.0)


def test_nearest_matrix_is_minus_the_distance(smoke_root: Path) -> None:
    sc = OfflineDataset(smoke_root).scene("FloorPlan1")
    m = nearest_matrix(sc)
    fam = sc.family
    objs = sc.scene_model().objects  # type: ignore[union-attr]
    present = {o.type for o in objs}
    for i, t in enumerate(fam.targets):
        j = fam.category_index(t)
        assert m[i, j] == (0.0 if t in present else -100.0)
    a, b = [o for o in objs if o.type in fam.targets][:2]
    ia, jb = fam.target_index(a.type), fam.category_index(b.type)
    d = np.hypot(a.center[0] - b.center[0], a.center[2] - b.center[2])
    assert m[ia, jb] >= -d - 1e-5  # the nearest pair is at most this far apart


def test_look_around_is_one_position_all_headings(smoke_root: Path) -> None:
    sc = OfflineDataset(smoke_root).scene("FloorPlan1")
    v = int(np.flatnonzero(sc.horizons == 0)[0])
    views = look_around(sc, v)
    poses = [sc.view_pose(i) for i in views]
    assert len(views) == 8
    assert {(p[0], p[1], p[3]) for p in poses} == {poses[0][:2] + (0,)}
    assert len({p[2] for p in poses}) == 8


def _one_episode_env(root: Path, i: int = 0) -> BatchedObjectNav:
    eps = load_episode_list(root, "test")[i : i + 1]
    cfg = EnvConfig.for_eval("test", obs_features=False, observations="indices")
    return BatchedObjectNav(OfflineDataset(root), 1, cfg, episodes=eps)


def test_agent_looks_around_then_walks_to_the_highest_ranked_seen_object(
    smoke_root: Path,
) -> None:
    ds = OfflineDataset(smoke_root)
    eps = load_episode_list(smoke_root, "test")
    checked = 0
    seen = {n: seen_table(ds.scene(n), "auto") for n in ds.split("test")}
    for i, ep in enumerate(eps):
        sc = ds.scene(ep.scene)
        tc = ds.family.category_index(ep.target)
        if seen[ep.scene][look_around(sc, sc.index[ep.start]), tc].any():
            continue  # target seen during the look-around: no object goal is chosen
        env = _one_episode_env(smoke_root, i)
        tb = WorldTables.for_env(env, Seen())
        obs, info = env.reset()
        g0 = int(env.global_view()[0])
        # A matrix ranking categories by index, lowest first: the choice is predictable.
        C = tb.seen.shape[1]
        m = np.tile(-np.arange(C, dtype=np.float32) / C, (len(ds.family.targets), 1))
        agent = CooccurrenceAgent(m, seed=0)
        agent.bind(env)
        first = info["first"]
        for step in range(8):
            a = agent.act(obs, first)
            assert a[0] == ROTATE_RIGHT, f"look-around step {step} of episode {ep.id}"
            obs, _, _, _, info = env.step(a)
            first = info["first"]
        g = int(env.global_view()[0])
        assert g == g0  # eight right turns come back to the start view
        agent.act(obs, first)
        cand = tb.seen[g] & (tb.distance[g] > 0)
        cand[tc] = False
        want = int(np.flatnonzero(cand)[0]) if cand.any() else -1
        assert agent.goal[0] == want
        checked += want >= 0
    assert checked >= 1, "no smoke test episode exercised an object goal"


def test_agents_succeed_only_by_done_on_a_visible_target(smoke_root: Path) -> None:
    ds = OfflineDataset(smoke_root)
    eps = load_episode_list(smoke_root, "test")[:60]
    cfg = EnvConfig.for_eval("test", obs_features=False)
    walk = evaluate(ds, "test", CooccurrenceAgent(None, 0), eps, progress=False, config=cfg)
    m = np.zeros((len(ds.family.targets), len(ds.family.categories)), np.float32)
    cooc = evaluate(ds, "test", CooccurrenceAgent(m, 0), eps, progress=False, config=cfg)
    for recs in (walk, cooc):
        assert len(recs) == len(eps)
        for r in recs:
            ended_by_done = bool(r["actions"]) and r["actions"][-1] == DONE
            assert r["success"] == ended_by_done  # Done is called only when it succeeds
        # Perfect motion to whatever is seen: far above the uniform-action agent (~8 % here).
        assert np.mean([r["success"] for r in recs]) > 0.8


def _records(success: list[list[int]], rooms: tuple[str, ...] = ("Kitchen", "Bathroom")) -> list:
    """Per seed: records of episodes 0..E-1, alternating room types."""
    return [
        [
            {"id": i, "room_type": rooms[i % len(rooms)], "success": bool(s), "spl": float(s)}
            for i, s in enumerate(seed)
        ]
        for seed in success
    ]


def test_paired_gap_identical_and_opposite() -> None:
    same = _records([[1, 0, 1, 1, 0, 0, 1, 0]] * 2)
    g = paired_gap(same, same)
    assert g == {"diff": 0.0, "lo": 0.0, "hi": 0.0}
    assert verdict(g["lo"], g["hi"]) == "not significant"
    good, bad = _records([[1] * 20]), _records([[0] * 20])
    g = paired_gap(good, bad)
    assert (g["diff"], g["lo"], g["hi"]) == (100.0, 100.0, 100.0)
    assert verdict(g["lo"], g["hi"]) == "significant gain"
    g = paired_gap(bad, good, "spl")
    assert verdict(g["lo"], g["hi"]) == "significant loss"


def test_paired_gap_pairs_episodes() -> None:
    # Row b succeeds where a does, plus on 8 more of 200 episodes: a +4 point gap. Paired, the
    # shared episode-level variation cancels and only the 8 differing episodes vary, so the
    # interval is far narrower than independent resampling of the two rows would give.
    rng = np.random.default_rng(0)
    a = (rng.random(200) < 0.5).astype(int)
    b = a.copy()
    b[np.flatnonzero(a == 0)[:8]] = 1
    g = paired_gap(_records([b.tolist()]), _records([a.tolist()]))
    assert g["diff"] == pytest.approx(4.0)
    assert g["lo"] > 0  # a consistent +4: significant when paired
    # Unpaired, the SR of each row alone varies by about +-7 points at n = 200.
    assert g["hi"] - g["lo"] < 6.0


def test_study_diagnose_command(smoke_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "diag"
    cmd = [sys.executable, "-m", "cogrnav.cli", "study", "diagnose", "--data", str(smoke_root)]
    cmd += ["--out", str(out), "--seeds", "0", "--no-progress"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    d = json.loads((out / "diagnostics.json").read_text())
    assert set(d["agents"]) == {
        "random", "walk", "cooc[uniform]", "cooc[shuffled]", "cooc[scenes]",
        "cooc[test-rooms]", "cooc[nearest]", "oracle",
    }  # fmt: skip
    assert d["agents"]["oracle"]["sr_all"] == 100.0
    assert d["agents"]["random"]["sr_all"] < d["agents"]["walk"]["sr_all"]
    assert "oracle" in d["detections"]
    assert "SR: cooc[scenes] - cooc[uniform]" in d["gaps"]
    assert {s["target"] for s in d["start_statistics"]} <= _targets()
    assert (out / "diagnostics.png").stat().st_size > 1000
    assert "| cooc[scenes] |" in p.stdout


def test_diagnose_targets_keeps_only_their_episodes(smoke_root: Path, tmp_path: Path) -> None:
    from cogrnav.envs.episodes import episode_path, load_episode_list, make_episode_list
    from cogrnav.errors import UsageError
    from cogrnav.evaluate.diagnose import DiagnoseConfig, diagnose
    from cogrnav.offline.reader import OfflineDataset

    ds = OfflineDataset(smoke_root)
    if episode_path(ds.root, "test").exists():
        eps = load_episode_list(ds.root, "test")
    else:
        eps = make_episode_list(ds, "test")
    counts = Counter(e.target for e in eps)
    keep = sorted(counts)[:2]
    cfg = DiagnoseConfig(data=smoke_root, out=tmp_path / "d", seeds=[0], targets=keep,
                         progress=False, quiet=True)  # fmt: skip
    d = diagnose(cfg)
    assert d["episodes"] == sum(counts[t] for t in keep) < len(eps)
    assert {s["target"] for s in d["start_statistics"]} == set(keep)
    assert f"(targets: {', '.join(keep)})" in (tmp_path / "d" / "diagnostics.md").read_text()
    with pytest.raises(UsageError, match="not a target"):
        diagnose(DiagnoseConfig(data=smoke_root, out=tmp_path / "e", targets=["Sofa2"]))


def _targets() -> set[str]:
    from cogrnav.categories import ITHOR_TARGETS

    return set(ITHOR_TARGETS)


def test_study_usage_and_unknown_part() -> None:
    p = subprocess.run(
        [sys.executable, "-m", "cogrnav.cli", "study"], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 0 and "diagnose" in p.stdout
    p = subprocess.run(
        [sys.executable, "-m", "cogrnav.cli", "study", "nope"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "diagnose" in p.stderr


def test_study_core_then_priors_reuse_and_score_the_whole_test_list(
    smoke_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    from cogrnav.cli import main
    from cogrnav.train import config as train_config
    from cogrnav.train.run import read_run_info

    # The quick training preset shrunk to seconds; the command lines are the documented ones.
    tiny = dict(train_config.PRESETS["smoke"], total_frames=64, checkpoint_every=32, log_every=32,
                num_envs=2, eval_max_steps=10)  # fmt: skip
    monkeypatch.setitem(train_config.PRESETS, "quick", tiny)
    torch.set_num_threads(1)
    out = tmp_path / "study"
    args = ["--data", str(smoke_root), "--out", str(out), "--seeds", "0", "--total-frames", "64",
            "--checkpoint-every", "32"]  # fmt: skip
    assert main(["study", "core", *args, "--no-progress"]) == 0
    runs = out / "runs"
    assert sorted(p.name for p in runs.iterdir()) == [
        "baseline_s0", "cogr_s0", "cogr_tvd_s0", "pr_s0",
    ]  # fmt: skip
    cfg = json.loads((runs / "cogr_s0" / "config.json").read_text())
    assert cfg["total_frames"] == 64 and cfg["imitation_frames"] == 16  # 25 % of the budget
    assert cfg["checkpoint_every"] == 32
    assert cfg["eval_episodes"] is None  # the whole fixed list
    assert cfg["eval_decode"] == "sample" and cfg["eval_also_decode"] == "greedy"
    assert "sample in the tables, greedy here" in (out / "report" / "decoding.md").read_text()
    assert (runs / "cogr_s0" / "eval" / "summary.sample.json").is_file()
    n_test = len(load_episode_list(smoke_root, "test"))
    rec = json.loads((out / "report" / "report.json").read_text())
    assert rec["claims"], "core writes a verdict per computable paper claim"
    assert all(c["episodes"] == n_test for c in rec["claims"] if c["paired"])
    done = (runs / "pr_s0" / "stage2" / "run.json").stat().st_mtime_ns
    assert read_run_info(runs / "pr_s0" / "stage2")["status"] == "done"

    assert main(["study", "priors", *args, "--no-progress"]) == 0
    names = sorted(p.name for p in runs.iterdir())
    assert {"pr_scenes_s0", "pr_shuffled_s0", "pr_uniform_s0"} <= set(names)
    assert "pr_embedding_s0" not in names  # the main prior's PR row is core's pr_s0
    assert (runs / "pr_s0" / "stage2" / "run.json").stat().st_mtime_ns == done  # reused
    # The ablation rows distil from core's teacher: no stage 1 of their own, the same checkpoint.
    teacher = json.loads((runs / "pr_s0" / "pr.json").read_text())["teacher"]
    for row in ("pr_scenes_s0", "pr_shuffled_s0", "pr_uniform_s0"):
        assert not (runs / row / "stage1").exists(), row
        meta = json.loads((runs / row / "pr.json").read_text())
        assert meta["shared_stage1"] and meta["teacher"] == teacher
        assert json.loads((runs / row / "stage2" / "config.json").read_text())["teacher"] == teacher
    # Another stage-1 training (here: another budget) is not shared.
    import dataclasses

    from cogrnav.pipeline import shared_teacher
    from cogrnav.train.config import TrainConfig

    s1 = TrainConfig.load(runs / "pr_s0" / "stage1" / "config.json")
    assert shared_teacher(runs / "pr_s0", s1) == Path(teacher)
    assert shared_teacher(runs / "pr_s0", dataclasses.replace(s1, total_frames=999)) is None
    rec = json.loads((out / "report" / "report.json").read_text())
    assert {"real prior > shuffled prior (Table III, COGR+TVD+PR)",
            "real prior > zero (uniform) prior (Table III, COGR+TVD+PR)"} <= {
        c["claim"] for c in rec["claims"]
    }  # fmt: skip

    # The shift part scores core's students and teachers (here on the same rooms standing in for
    # shifted ones: the data path is what is tested) and reuses its scorings when run again.
    shift = out / "shift"
    sargs = ["--runs", str(runs), "--shifted", str(smoke_root), "--out", str(shift)]
    assert main(["study", "shift", *sargs, "--no-progress"]) == 0
    srec = json.loads((shift / "shift.json").read_text())
    assert set(srec["table"]) == {"unshifted", "shifted"}
    assert set(srec["table"]["shifted"]) == {
        "GAL+TVD", "COGR+TVD+PR, training prior", "COGR+TVD+PR, matched prior",
    }  # fmt: skip
    assert len(srec["claims"]) == 9 and srec["episodes"]["shifted"] == n_test
    # The same rooms in both worlds: every per-world difference is the same in both.
    by = {(c["claim"], c["world"]): c["difference"] for c in srec["claims"]}
    for (claim, world), d in by.items():
        if world == "shifted":
            assert d == pytest.approx(by[(claim, "unshifted")]), claim
    assert all(c["seed_paired"] for c in srec["claims"] if c["world"] != "shifted - unshifted")
    matched = json.loads(
        (shift / "evals" / "shifted__pr_s0_stage2__matched.inputs.json").read_text()
    )
    assert matched["prior_sha256"] and matched["decode"] == "sample"
    stamps = {f: f.stat().st_mtime_ns for f in (shift / "evals").glob("*.jsonl")}
    assert len(stamps) == 6  # 2 worlds x (teacher, student, student with the matched prior)
    assert main(["study", "shift", *sargs, "--no-progress"]) == 0
    assert {f: f.stat().st_mtime_ns for f in (shift / "evals").glob("*.jsonl")} == stamps
    assert "READS THE TEST ROOMS" in (shift / "shift.md").read_text()


def test_shift_refuses_other_features(tmp_path: Path) -> None:
    from cogrnav.errors import DataError
    from cogrnav.evaluate.shift import check_worlds

    def ds(name: str, family: str, sha: str | None) -> Path:
        d = tmp_path / name
        d.mkdir()
        stages = {"resnet18": {"weights_sha256": sha}} if sha else {}
        (d / "dataset.json").write_text(json.dumps({"family": family, "stages": stages}))
        return d

    a = ds("a", "ithor", "abc")
    check_worlds(a, ds("b", "ithor", "abc"))
    with pytest.raises(DataError, match="--resnet-weights .*resnet18.pt"):
        check_worlds(a, ds("c", "ithor", "xyz"))
    with pytest.raises(DataError, match="family 'robothor'"):
        check_worlds(a, ds("d", "robothor", "abc"))
    with pytest.raises(DataError, match="no dataset.json"):
        check_worlds(a, tmp_path / "missing")


def test_study_checkpoint_interval_reaches_the_runs() -> None:
    from cogrnav.study import StudyConfig, run_config

    cfg = run_config(StudyConfig(data=Path("data/study")), "core")
    assert cfg.checkpoint_every == 100_000 and cfg.total_frames == 1_000_000
    assert (
        run_config(StudyConfig(data=Path("d"), checkpoint_every=5), "priors").checkpoint_every == 5
    )
