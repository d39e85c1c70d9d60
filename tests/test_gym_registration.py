"""Ecosystem (issue 15): the gymnasium ids, ``render_mode="rgb_array"`` from images.hdf5, the
vector env's ``final_info`` convention, and the declared dependencies."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from tests.datasets import IMAGE_SIZE, default_scenes, write_dataset

import cogrnav.envs  # noqa: F401  (registers the ids)
from cogrnav.envs import OBJECTNAV_ID, BatchedObjectNav, EnvConfig, ObjectNavEnv
from cogrnav.offline import DatasetError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("gym"), scenes=default_scenes()[:3])


def test_make_registered_id(data: Path) -> None:
    assert OBJECTNAV_ID in gym.registry
    env = gym.make(OBJECTNAV_ID, data=data, split="val")
    assert isinstance(env.unwrapped, ObjectNavEnv)
    assert env.unwrapped.config.split == "val"
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and info["scene"] == "FloorPlan21"
    ret, done = 0.0, False
    while not done:
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        ret += float(r)
        done = term or trunc
    assert "success" in info and info["length"] >= 1
    env.close()
    with pytest.raises(TypeError):
        gym.make(OBJECTNAV_ID, data=data, not_a_field=1)


def test_module_prefixed_id(data: Path) -> None:
    env = gym.make("cogrnav.envs:cogrnav/ObjectNav-v0", data=data)
    assert isinstance(env.unwrapped, ObjectNavEnv)


def test_render_rgb_array_is_the_stored_view(data: Path) -> None:
    env = gym.make(OBJECTNAV_ID, data=data, render_mode="rgb_array")
    env.reset(seed=1)
    inner = env.unwrapped
    assert isinstance(inner, ObjectNavEnv)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (IMAGE_SIZE[1], IMAGE_SIZE[0], 3) and frame.dtype == np.uint8
    key = inner.current.keys[inner.view]
    np.testing.assert_array_equal(frame, inner.current.scene.image(key))
    env.step(2)  # RotateRight: a different view, a different picture
    assert not np.array_equal(env.render(), frame)
    assert ObjectNavEnv(data).render() is None  # no render mode, nothing rendered
    with pytest.raises(ValueError, match="render_mode"):
        ObjectNavEnv(data, render_mode="human")


def test_render_without_images_names_the_file(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "noimg", scenes=default_scenes()[:1], images=False)
    env = ObjectNavEnv(root, EnvConfig(split="train"), render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(DatasetError) as e:
        env.render()
    assert e.value.file == "images.hdf5"


def test_make_vec_and_final_info(data: Path) -> None:
    venv = gym.make_vec(OBJECTNAV_ID, num_envs=3, data=data, split="train", max_steps=4)
    assert isinstance(venv, BatchedObjectNav) and venv.num_envs == 3
    venv.reset(seed=0)
    seen = 0
    for _ in range(12):
        _, _, term, trunc, infos = venv.step(np.zeros(3, np.int64))  # MoveAhead: ends by max_steps
        ended = term | trunc
        if ended.any():
            fi = infos["final_info"]
            np.testing.assert_array_equal(infos["_final_info"], ended)
            np.testing.assert_array_equal(fi["_success"], ended)
            by_slot = [r for r in fi["length"][ended]]
            assert by_slot == [r["length"] for r in infos["episodes"]]
            assert all(s in (True, False) for s in fi["success"][ended])
            seen += int(ended.sum())
        else:
            assert "final_info" not in infos
    assert seen >= 3
    venv.close()


# -- dependencies ----------------------------------------------------------------------------
def _deps() -> tuple[list[str], dict[str, list[str]]]:
    proj = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return proj["dependencies"], proj.get("optional-dependencies", {})


def _name(req: str) -> str:
    return re.split(r"[<>=!~\[ ;]", req, maxsplit=1)[0].lower().replace("_", "-")


def test_directly_imported_packages_are_declared() -> None:
    deps, _ = _deps()
    names = {_name(d) for d in deps}
    assert "sentence-transformers" in names  # cogrnav.commonsense.embedding imports it
    src = "\n".join(p.read_text() for p in (ROOT / "src" / "cogrnav").rglob("*.py"))
    assert "from sentence_transformers import" in src


def _low(package: str) -> tuple[int, ...]:
    deps, _ = _deps()
    req = next(d for d in deps if _name(d) == package)
    m = re.search(r">=\s*([\d.]+)", req)
    assert m, f"{package} has no lower bound: {req}"
    return tuple(int(x) for x in m.group(1).split("."))


def test_declared_lower_bounds_cover_the_apis_used() -> None:
    """transformers: the stored-map DETR path calls DetrForObjectDetection(pixel_values=None,
    inputs_embeds=...); 4.x documented ``inputs_embeds`` but always ran the backbone on
    ``pixel_values`` (None crashes); honoured since the v5 DETR refactor (transformers PR 41549).
    gymnasium: envs/vector.py uses ``gymnasium.vector.AutoresetMode``, new in 1.1."""
    import inspect

    import gymnasium.vector
    from transformers.models.detr import modeling_detr

    assert _low("transformers") >= (5, 0)
    src = inspect.getsource(modeling_detr.DetrModel.forward)
    assert "pixel_values is None and inputs_embeds is None" in src
    assert _low("gymnasium") >= (1, 1) and hasattr(gymnasium.vector, "AutoresetMode")


def test_one_progress_library_on_stderr(monkeypatch: pytest.MonkeyPatch) -> None:
    """Progress bars are tqdm's on stderr everywhere (rich stays for tables only)."""
    import io
    import sys

    from cogrnav.train.run import Progress

    src = "\n".join(p.read_text() for p in (ROOT / "src" / "cogrnav").rglob("*.py"))
    assert "rich.progress" not in src

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    err = Tty()
    monkeypatch.setattr(sys, "stderr", err)
    bar = Progress(1000, start=100, title="train")
    bar.update(500, fps=10.0, episodes=3, sr=0.5, spl=0.25)
    bar.close()
    out = err.getvalue()
    assert "train" in out and "sr=0.50" in out and "ep=3" in out
