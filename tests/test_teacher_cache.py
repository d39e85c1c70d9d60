"""PR's frozen teacher with its (view, target) features cached (``TrainConfig.teacher_cache``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from tests.test_train_helpers import make_data, small

from cogrnav.train.batched import BatchedTrainer
from cogrnav.train.checkpoint import list_checkpoints, load_checkpoint
from cogrnav.train.launch import train
from cogrnav.train.policy import TeacherPairCache, load_agent
from cogrnav.train.run import RunDir


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("tcache")
    root, prior = make_data(tmp)
    teacher = tmp / "teacher"
    train(small(root, teacher, variant="gal_tvd", total_frames=64), echo=False)
    return root, prior, teacher


def _student(root: Path, prior: Path, teacher: Path, out: Path, **kw: object) -> object:
    return small(root, out, variant="cogr_tvd", prior=prior, teacher=teacher, amp="off", **kw)


def test_cached_teacher_step_equals_its_full_forward(setup, tmp_path: Path) -> None:
    root, prior, teacher = setup
    cfg = _student(root, prior, teacher, tmp_path / "s")
    tr = BatchedTrainer(cfg, RunDir(cfg.out, echo=False))
    assert tr.teacher is not None and tr.t_pairs is not None
    h_full = h_cached = tr.teacher.initial_state(cfg.num_envs)
    rng = np.random.default_rng(0)
    with torch.no_grad():
        for _ in range(12):
            full, _, h_full = tr.teacher(tr.obs, h_full)
            feats = tr.t_pairs.features(*tr.obs_index)
            cached, _, h_cached = tr.teacher.step_from_features(feats, tr.obs, h_cached)
            torch.testing.assert_close(cached, full, rtol=1e-5, atol=1e-5)
            raw, _, term, trunc, _ = tr.env.step(rng.integers(0, 6, cfg.num_envs))
            tr._observe(raw)
            done = torch.as_tensor(np.logical_or(term, trunc)).float().unsqueeze(-1)
            h_full = (h_full[0] * (1 - done), h_full[1] * (1 - done))
            h_cached = (h_cached[0] * (1 - done), h_cached[1] * (1 - done))
    # Each pair once: fewer rows computed than teacher steps taken.
    assert 0 < tr.t_pairs.pairs.n <= 12 * cfg.num_envs
    tr.close()


def test_rows_do_not_depend_on_which_pairs_were_new_together(setup, tmp_path: Path) -> None:
    root, prior, teacher = setup
    cfg = _student(root, prior, teacher, tmp_path / "s")
    tr = BatchedTrainer(cfg, RunDir(cfg.out, echo=False))
    agent, _ = load_agent(teacher)
    n = tr.store.num_views
    views = np.arange(n)
    targets = np.arange(n) % agent.num_targets
    a = TeacherPairCache(agent, tr.store, torch.float32, None, chunk=4)
    b = TeacherPairCache(agent, tr.store, torch.float32, None, chunk=4)
    fa = a.features(views, targets)  # all pairs new at once, in chunks of 4
    for i in range(n - 1, -1, -3):  # a few new pairs at a time, the last ones first
        b.features(views[max(0, i - 2) : i + 1], targets[max(0, i - 2) : i + 1])
    fb = b.features(views, targets)
    assert torch.equal(fa, fb)
    assert not torch.equal(fa[0], fa[1])  # different pairs, different features
    assert a.computed == 4 * -(-n // 4) and b.computed >= a.computed  # padding counted
    tr.close()


def test_pr_stage2_resumes_exactly_with_the_cache(setup, tmp_path: Path) -> None:
    root, prior, teacher = setup
    straight, resumed, plain = tmp_path / "straight", tmp_path / "resumed", tmp_path / "plain"
    train(_student(root, prior, teacher, straight, total_frames=96), echo=False)
    train(_student(root, prior, teacher, resumed, total_frames=32), echo=False)
    train(_student(root, prior, teacher, resumed, total_frames=96, resume=True), echo=False)
    a = load_checkpoint(list_checkpoints(straight)[-1])
    b = load_checkpoint(list_checkpoints(resumed)[-1])
    assert a["counters"] == b["counters"] and a["counters"]["frames"] == 96
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    # The uncached teacher trains the same student up to float rounding of the teacher's logits.
    train(_student(root, prior, teacher, plain, total_frames=96, teacher_cache=False), echo=False)
    c = load_checkpoint(list_checkpoints(plain)[-1])
    for k in a["model"]:
        torch.testing.assert_close(a["model"][k], c["model"][k], rtol=1e-4, atol=1e-5)
