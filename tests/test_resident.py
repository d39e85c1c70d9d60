"""Resident features (``observations="indices"`` + FeatureStore): equal to the full-observation
env step for step, in RAM and memory-mapped; the evaluator and the trainer on that path."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.datasets import write_dataset

from cogrnav.envs.core import EnvConfig
from cogrnav.envs.episodes import make_episode_list
from cogrnav.envs.features import FeatureStore, cached_store, clear_cache, view_bytes
from cogrnav.envs.vector import BatchedObjectNav
from cogrnav.evaluate.agents import OracleAgent, RandomAgent
from cogrnav.evaluate.runner import evaluate
from cogrnav.models import ModelConfig, build_agent
from cogrnav.models.init import pointwise
from cogrnav.offline import OfflineDataset
from cogrnav.precision import resolve_amp, store_dtype
from cogrnav.train.policy import Policy


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("tiny"), images=False)


def _pair(root: Path, b: int, **kw: object) -> tuple[BatchedObjectNav, BatchedObjectNav]:
    full = BatchedObjectNav(root, b, EnvConfig(split="train", **kw))  # type: ignore[arg-type]
    idx = BatchedObjectNav(root, b, EnvConfig(split="train", observations="indices", **kw))  # type: ignore[arg-type]
    return full, idx


def _assert_same_obs(full: dict[str, np.ndarray], got: dict[str, torch.Tensor]) -> None:
    assert set(full) == set(got)
    for k, v in full.items():
        assert tuple(got[k].shape) == v.shape, k
        np.testing.assert_array_equal(got[k].numpy(), v, err_msg=k)


@pytest.mark.parametrize("mmap", [False, True])
def test_indices_env_equals_full_env(root: Path, tmp_path: Path, mmap: bool) -> None:
    """Same seed and actions: identical rewards, flags, records and gathered observations."""
    b = 7
    full, idx = _pair(root, b)
    store = FeatureStore(idx.arrays, mmap_dir=tmp_path / "pack" if mmap else None)
    assert store.num_views == int(idx.transitions.shape[0])
    of, _ = full.reset(seed=11)
    oi, _ = idx.reset(seed=11)
    assert set(oi) == {"view", "target", "target_category", "prev_action"}
    rng = np.random.default_rng(0)
    n_eps = 0
    for _ in range(200):
        _assert_same_obs(of, store.observe(oi))
        a = rng.integers(0, 6, size=b)
        of, rf, tf, trf, inf = full.step(a)
        oi, ri, ti, tri, ini = idx.step(a)
        np.testing.assert_array_equal(rf, ri)
        np.testing.assert_array_equal(tf, ti)
        np.testing.assert_array_equal(trf, tri)
        assert inf["episodes"] == ini["episodes"]
        np.testing.assert_array_equal(inf["first"], ini["first"])
        n_eps += len(ini["episodes"])
    assert n_eps > 20  # the comparison covered many autoresets
    assert idx.single_observation_space.contains({k: v[0] for k, v in oi.items()})


def test_store_visual_is_channels_last_view(root: Path) -> None:
    _, idx = _pair(root, 3)
    store = FeatureStore(idx.arrays)
    out = store.gather(torch.tensor([0, 5, 2]))
    v = out["visual"]
    assert tuple(v.shape) == (3, 512, 7, 7) and v.dtype == torch.float32
    assert v.is_contiguous(memory_format=torch.channels_last) and not v.is_contiguous()
    # float16 store -> float32 gather is exact (the dataset is float16 on disk).
    sc = idx.arrays[0].scene
    np.testing.assert_array_equal(v[0].numpy(), sc.resnet()[0].astype(np.float32))
    assert store.nbytes == store.num_views * view_bytes(store.num_categories)


def test_bf16_store_matches_autocast_rounding(root: Path) -> None:
    _, idx = _pair(root, 2)
    s16 = FeatureStore(idx.arrays, "float16")
    sbf = FeatureStore(idx.arrays, "bfloat16")
    views = torch.arange(4)
    a = s16.gather(views)["visual"].to(torch.bfloat16)  # what autocast would feed the GEMM
    b = sbf.gather(views, torch.bfloat16)["visual"]
    assert b.dtype == torch.bfloat16 and torch.equal(a, b)


def test_mmap_pack_is_reused(root: Path, tmp_path: Path) -> None:
    _, idx = _pair(root, 2)
    s1 = FeatureStore(idx.arrays, mmap_dir=tmp_path)
    manifest = s1.pack_dir / "manifest.json"
    stamp = manifest.stat().st_mtime_ns
    s2 = FeatureStore(idx.arrays, mmap_dir=tmp_path)
    assert s2.pack_dir == s1.pack_dir and manifest.stat().st_mtime_ns == stamp
    assert json.loads(manifest.read_text())["scenes"] == idx.scene_names
    v = torch.arange(s1.num_views)
    for k, t in s1.gather(v).items():
        assert torch.equal(t, s2.gather(v)[k]), k


def _vm_flags(path: Path) -> set[str]:
    """The VmFlags of this process's mapping of ``path`` (Linux ``/proc/self/smaps``)."""
    cur, flags = None, set()
    for line in Path("/proc/self/smaps").read_text().splitlines():
        if line.split()[-1:] and "-" in line.split()[0] and not line.endswith(":"):
            cur = line.split()[-1] if len(line.split()) >= 6 else None
        elif line.startswith("VmFlags:") and cur == str(path):
            flags |= set(line.split()[1:])
    return flags


@pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="needs Linux /proc smaps")
def test_memory_mapped_store_gathers_without_readahead(root: Path, tmp_path: Path) -> None:
    # A pack larger than the RAM used to read ~1.5 MB of disk per 62-KB view gathered (the
    # kernel's readahead on every fault); the maps are now MADV_RANDOM ("rr") and each gather
    # asks for its rows' pages (MADV_WILLNEED). The bytes gathered must not change.
    _, idx = _pair(root, 2)
    mm = FeatureStore(idx.arrays, mmap_dir=tmp_path)
    assert mm.memmaps and mm.pack_dir is not None
    assert "rr" in _vm_flags((mm.pack_dir / "visual.npy").resolve())
    ram = FeatureStore(idx.arrays)
    n = mm.num_views
    for v in (torch.tensor([n - 1, 0, n - 1]), torch.arange(n).flip(0)):  # last row, repeats
        got, want = mm.gather(v), ram.gather(v)
        for k in want:
            assert torch.equal(got[k], want[k]), k
    # a RAM store filled from the pack keeps the default paging for its one sequential read
    filled = FeatureStore(idx.arrays, mmap_dir=tmp_path, ram_from_pack=True)
    assert filled.tensors and not filled.memmaps


@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_ram_store_from_pack_equals_scene_files(root: Path, tmp_path: Path, dtype: str) -> None:
    """for_env(pack=True): RAM tensors filled from the pack (built once, then reused), equal to
    the store read from the scenes' HDF5 files; a folder that cannot be made falls back."""
    _, idx = _pair(root, 2)
    ref = FeatureStore.for_env(idx, dtype, resident="ram", pack=False)  # type: ignore[arg-type]
    assert ref.pack_dir is None and ref.tensors
    got = FeatureStore.for_env(idx, dtype, resident="ram", mmap_dir=tmp_path, pack=True)  # type: ignore[arg-type]
    assert got.pack_dir is not None and got.tensors and not got.memmaps
    manifest = got.pack_dir / "manifest.json"
    stamp = manifest.stat().st_mtime_ns
    again = FeatureStore.for_env(idx, dtype, resident="ram", mmap_dir=tmp_path, pack=True)  # type: ignore[arg-type]
    assert again.pack_dir == got.pack_dir and manifest.stat().st_mtime_ns == stamp
    for k, t in ref.tensors.items():
        assert got.tensors[k].dtype == t.dtype and torch.equal(got.tensors[k], t), k
        assert torch.equal(again.tensors[k], t), k
        assert got.tensors[k].is_contiguous()
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    fallback = FeatureStore.for_env(idx, dtype, resident="ram", mmap_dir=blocker / "x", pack=True)  # type: ignore[arg-type]
    assert fallback.pack_dir is None
    for k, t in ref.tensors.items():
        assert torch.equal(fallback.tensors[k], t), k


def test_pack_default_by_size(root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import cogrnav.envs.features as features

    _, idx = _pair(root, 2)
    small = FeatureStore.for_env(idx, resident="ram", mmap_dir=tmp_path)
    assert small.pack_dir is None  # a tiny split is read from the scenes, as before
    monkeypatch.setattr(features, "PACK_MIN_BYTES", 1)
    big = FeatureStore.for_env(idx, resident="ram", mmap_dir=tmp_path)
    assert big.pack_dir is not None and big.pack_dir.parent == tmp_path


def test_pointwise_is_layout_independent() -> None:
    conv = torch.nn.Conv2d(512, 64, 1)
    x = torch.randn(3, 512, 7, 7)
    ref = conv(x).flatten(2).transpose(1, 2)
    cl = x.contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(pointwise(conv, x), ref, rtol=1e-5, atol=1e-5)
    assert torch.equal(pointwise(conv, x), pointwise(conv, cl))


def _policy(root: Path, variant: str = "cogr_tvd") -> Policy:
    ds = OfflineDataset(root)
    fam = ds.family
    torch.manual_seed(0)
    cfg = ModelConfig.preset(variant, hidden_dim=32, state_dim=32)
    prior = torch.rand(len(fam.targets), len(fam.categories))
    glove = torch.randn(len(fam.categories), cfg.glove_dim)
    t2c = torch.tensor([fam.category_index(t) for t in fam.targets])
    agent = build_agent(cfg, prior, glove, t2c).eval()
    return Policy(agent)


@pytest.mark.parametrize("variant", ["cogr_tvd", "cogr", "gal_tvd", "baseline", "gal_concat"])
def test_evaluator_records_identical_on_both_paths(root: Path, variant: str) -> None:
    """The resident evaluator gives exactly today's per-episode records (float32)."""
    clear_cache()
    ds = OfflineDataset(root)
    eps = make_episode_list(ds, "test", per_room_type=6)
    pol = _policy(root, variant)
    full = evaluate(ds, "test", pol, episodes=eps, num_envs=5, progress=False,
                    config=EnvConfig.for_eval("test"))  # fmt: skip
    fast = evaluate(ds, "test", pol, episodes=eps, num_envs=5, progress=False)
    assert len(full) == len(eps) and full == fast


def test_reference_agents_skip_features(root: Path) -> None:
    ds = OfflineDataset(root)
    eps = make_episode_list(ds, "test", per_room_type=4)
    for agent in (RandomAgent(0), OracleAgent()):
        assert agent.observations == "indices"
        recs = evaluate(ds, "test", agent, episodes=eps, num_envs=3, progress=False)
        ref = evaluate(ds, "test", type(agent)() if isinstance(agent, OracleAgent) else RandomAgent(0),
                       episodes=eps, num_envs=3, progress=False, config=EnvConfig.for_eval("test"))  # fmt: skip
        assert recs == ref


def test_cached_store_reused_and_bounded(root: Path) -> None:
    clear_cache()
    _, idx = _pair(root, 2)
    a = cached_store(idx)
    assert cached_store(idx) is a
    assert cached_store(idx, "bfloat16") is not a


def test_training_store_is_reused_until_a_feature_file_changes(
    root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Runs trained one after another on one split read its features once; a re-baked scene
    (its file's mtime moves) is read again; a RAM store without enough headroom is not kept."""
    import os
    import shutil

    from cogrnav.envs import features
    from cogrnav.offline.reader import RESNET

    clear_cache()
    data = tmp_path / "d"
    shutil.copytree(root, data)
    _, idx = _pair(data, 2)
    a = features.training_store(idx)
    assert features.training_store(idx) is a
    assert features.training_store(idx, "bfloat16") is not a  # one split kept: a is dropped
    assert features.training_store(idx) is not a
    p = idx.arrays[0].scene.path / RESNET
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    b = features.training_store(idx)
    assert b is not a and features.training_store(idx) is b
    c = cached_store(idx)
    assert cached_store(idx) is c
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 2 * 10**9))
    assert cached_store(idx) is not c  # the evaluation cache is keyed the same way
    monkeypatch.setattr(features, "TRAIN_CACHE_HEADROOM", 10**15)
    clear_cache()
    d = features.training_store(idx)
    assert features.training_store(idx) is not d
    clear_cache()


def test_amp_resolution() -> None:
    assert resolve_amp("off", "cpu") is None
    assert resolve_amp("bf16", "cpu") == torch.bfloat16
    assert resolve_amp("auto", "cpu") in (None, torch.bfloat16)
    assert store_dtype(torch.bfloat16) == "bfloat16" and store_dtype(None) == "float16"
    with pytest.raises(ValueError, match="--amp"):
        resolve_amp("fp8", "cpu")


def test_fast_episodes_sample_valid_tasks_uniformly(root: Path) -> None:
    """The vectorised sampler draws what the sequential one may draw, uniformly over scenes."""
    from cogrnav.envs.episodes import valid_targets

    b = 512
    env = BatchedObjectNav(root, b, EnvConfig(split="train", observations="indices",
                                              fast_episodes=True))  # fmt: skip
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    counts = np.zeros(len(env.arrays))
    n_stats = 0
    for _ in range(30):
        g = env.offsets[env.sid] + env.start
        assert (env.distance[g, env.target] > 0).all()  # reachable, not already visible
        for s, a in enumerate(env.arrays):
            rows = env.sid == s
            assert set(env.target[rows].tolist()) <= set(valid_targets(a.scene, (0,)))
            assert (a.scene.horizons[env.start[rows]] == 0).all()
        np.add.at(counts, env.sid[env.length == 0], 1)
        _, _, term, trunc, info = env.step(rng.integers(0, 6, size=b))
        st = info["episode_stats"]
        assert info["episodes"] == [] and len(st["success"]) == int((term | trunc).sum())
        opt, n, ok = st["optimal_length"], st["length"], st["success"]
        expect = np.where(ok, opt / np.maximum(opt, n), 0.0)
        np.testing.assert_allclose(st["spl"], expect)
        n_stats += len(ok)
    assert n_stats > 1000
    frac = counts / counts.sum()
    np.testing.assert_allclose(frac, 1 / len(env.arrays), atol=0.03)


def test_fast_episodes_fixed_list_mode_is_unchanged(root: Path) -> None:
    ds = OfflineDataset(root)
    eps = make_episode_list(ds, "test", per_room_type=5)
    a = evaluate(ds, "test", RandomAgent(3), episodes=eps, num_envs=4, progress=False)
    cfg = EnvConfig.for_eval("test", fast_episodes=True)
    b = evaluate(ds, "test", RandomAgent(3), episodes=eps, num_envs=4, progress=False, config=cfg)
    assert a == b  # fast_episodes applies to sampled (training) episodes only


@pytest.mark.parametrize("amp", ["bf16", "off"])
def test_trainer_logs_phase_times_on_the_resident_path(tmp_path: Path, amp: str) -> None:
    """The batched trainer trains from the store (bf16 or fp32) and logs where time goes."""
    from tests.test_train_helpers import make_data, small

    from cogrnav.train.launch import train

    data, prior = make_data(tmp_path)
    out = tmp_path / "run"
    res = train(small(data, out, variant="cogr_tvd", prior=prior, amp=amp), echo=False)
    assert res["frames"] >= 96
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    phases = ("env", "gather", "forward", "backward", "optimizer")
    assert all(all(r[f"time/{p}"] >= 0 for p in phases) for r in rows)
    assert sum(r["time/forward"] for r in rows) > 0 and sum(r["time/env"] for r in rows) > 0
    assert all(np.isfinite(r["loss/total"]) for r in rows)


@pytest.mark.slow
def test_trainer_with_torch_compile(tmp_path: Path) -> None:
    """``--compile`` trains (slow: compilation takes about a minute on 2 cores)."""
    from tests.test_train_helpers import make_data, small

    from cogrnav.train.launch import train

    data, prior = make_data(tmp_path)
    res = train(small(data, tmp_path / "run", variant="gal_tvd", compile=True), echo=False)
    assert res["frames"] >= 96


@pytest.mark.parametrize("amp", ["off", "bf16"])
def test_eval_cli_runs_the_resident_path(tmp_path: Path, amp: str) -> None:
    """`cogrnav eval --agent checkpoint` uses view indices + the store; in float32 its records
    equal the full-observation evaluator's, in bf16 it still scores every episode."""
    from tests.test_train_helpers import make_data, small

    from cogrnav.envs.episodes import load_episode_list
    from cogrnav.evaluate.cli import main as eval_main
    from cogrnav.train.launch import train
    from cogrnav.train.policy import load_policy

    data, prior = make_data(tmp_path)
    run = tmp_path / "run"
    train(small(data, run, variant="cogr_tvd", prior=prior), echo=False)
    out = tmp_path / "eps.jsonl"
    args = ["--agent", "checkpoint", "--checkpoint", str(run), "--data", str(data),
            "--split", "test", "--episodes-out", str(out), "--no-progress", "--amp", amp]  # fmt: skip
    assert eval_main(args) == 0
    got = [json.loads(x) for x in out.read_text().splitlines()]
    eps = load_episode_list(data, "test")
    assert len(got) == len(eps)
    if amp == "off":
        ref = evaluate(data, "test", load_policy(run), episodes=eps, num_envs=32, progress=False,
                       config=EnvConfig.for_eval("test"))  # fmt: skip
        assert got == ref


@pytest.mark.parametrize("decode", ["greedy", "sample"])
def test_pair_cache_gives_the_same_records_and_reuses_pairs(root: Path, decode: str) -> None:
    """(view, target) features computed once per pair: same records as the full forward, with
    fewer pairs computed than steps taken."""
    clear_cache()
    ds = OfflineDataset(root)
    eps = make_episode_list(ds, "test", per_room_type=6)
    recs = {}
    for cached in (False, True):
        pol = _policy(root, "cogr_tvd")
        pol.pair_cache = cached
        pol.set_decode(decode, seed=4)
        recs[cached] = evaluate(ds, "test", pol, episodes=eps, num_envs=5, progress=False)
        if cached:
            assert pol._pairs is not None
            steps = sum(r["length"] for r in recs[cached])
            assert 0 < pol._pairs.n < steps
        else:
            assert pol._pairs is None
    assert recs[True] == recs[False]


def test_pair_cache_is_cleared_by_a_prior_swap_and_skipped_in_train_mode(root: Path) -> None:
    clear_cache()
    ds = OfflineDataset(root)
    eps = make_episode_list(ds, "test", per_room_type=3)
    pol = _policy(root, "cogr_tvd")
    evaluate(ds, "test", pol, episodes=eps, num_envs=3, progress=False)
    assert pol._pairs is not None and pol._pairs.n > 0
    pol.set_prior(np.zeros(tuple(pol.agent.prior.shape), np.float32), "zero")
    assert pol._pairs is None
    pol.agent.train()
    evaluate(ds, "test", pol, episodes=eps, num_envs=3, progress=False)
    assert pol._pairs is None  # dropout on: a pair's features are not a function of the pair


def test_shared_cpu_stores_are_memory_mapped_and_equal(
    root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """share_cpu_stores (the `--jobs` workers): the default store becomes a memory-mapped pack,
    gathering the same values as the RAM store; an explicit ``resident`` still wins."""
    import cogrnav.envs.features as features

    _, idx = _pair(root, 2)
    ram = FeatureStore.for_env(idx, mmap_dir=tmp_path)
    assert ram.tensors and not ram.memmaps  # auto: a tiny store fits in RAM
    monkeypatch.setattr(features, "_SHARED_CPU_STORES", False)
    features.share_cpu_stores()
    shared = FeatureStore.for_env(idx, mmap_dir=tmp_path)
    assert shared.memmaps and shared.pack_dir is not None and shared.pack_dir.parent == tmp_path
    views = torch.arange(ram.num_views)
    a, b = ram.gather(views), shared.gather(views)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert FeatureStore.for_env(idx, resident="ram", mmap_dir=tmp_path).tensors


def test_a_pack_the_disk_cannot_hold_is_refused_before_writing(
    root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A full disk under a sparse memory map kills the process with SIGBUS, so the pack checks
    the free space first; a RAM store that cannot pack reads the scenes instead."""
    import cogrnav.envs.features as features
    from cogrnav.errors import DataError

    _, idx = _pair(root, 2)
    ref = FeatureStore(idx.arrays)
    need = sum(t.numel() * t.element_size() for t in ref.tensors.values())
    (tmp_path / "old_pack").mkdir()  # a stale pack of other files: named in the message
    monkeypatch.setattr(features, "_disk_free", lambda folder: need // 2)
    with pytest.raises(DataError, match=r"need .* GB in .*, but its disk has .* free") as e:
        FeatureStore(idx.arrays, mmap_dir=tmp_path)
    assert "old_pack" in str(e.value) and "--jobs 1" in str(e.value)
    assert not list(tmp_path.glob("*/*.npy"))  # nothing was written
    fallback = FeatureStore.for_env(idx, resident="ram", mmap_dir=tmp_path, pack=True)
    assert fallback.pack_dir is None
    for k, t in ref.tensors.items():
        assert torch.equal(fallback.tensors[k], t), k
    # with room on the disk the same call packs
    monkeypatch.setattr(features, "_disk_free", lambda folder: 10 * need + (1 << 30))
    assert FeatureStore(idx.arrays, mmap_dir=tmp_path).pack_dir is not None
