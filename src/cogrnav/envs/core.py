"""Task rules and per-scene arrays shared by the single and the batched ObjectNav env.

Both envs step through the same functions here, so "the vector env equals the single env" holds
by construction for the rules, and the tests check it for the bookkeeping around them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from cogrnav.categories import Family
from cogrnav.offline.actions import DONE, NUM_ACTIONS
from cogrnav.offline.reader import FEATURE_DIM, OfflineScene

NO_ACTION = NUM_ACTIONS  # prev_action value at episode start
# Evaluation caps (DESIGN §3): 100 steps for AI2-Thor rooms, 200 for living rooms (larger), and 500
# for RoboThor-like apartments, whose shortest paths are ~5.5x longer than single rooms'.
EVAL_MAX_STEPS: dict[str, int] = {"default": 100, "LivingRoom": 200, "Apartment": 500}


@dataclass
class EnvConfig:
    """ObjectNav task settings (DESIGN §3). Defaults are the lineage's training settings."""

    split: str = "train"
    """dataset split whose scenes are sampled (train / val / test)"""
    scenes: tuple[str, ...] = ()
    """restrict sampling to these scenes of the split (empty = all)"""
    step_penalty: float = 0.01
    """subtracted from the reward at every step that does not succeed"""
    success_reward: float = 5.0
    """reward of the successful Done step (replaces the step penalty, as in the lineage)"""
    max_steps: int = 30
    """episode cap in actions (truncation); training default 30; see ``EnvConfig.for_eval``"""
    max_steps_per_room: dict[str, int] = field(default_factory=dict)
    """per-room-type caps overriding ``max_steps`` (e.g. {"LivingRoom": 200})"""
    obs_features: bool = True
    """False: visual/detection observations are zeros and feature files are never read (for
    datasets without them, e.g. random/oracle evaluation)"""
    detection_min_score: float = 0.0
    """detections scoring below this are dropped before the per-class best is chosen"""
    start_horizons: tuple[int, ...] = (0,)
    """horizons a sampled start may have (the agent starts looking straight ahead); empty = any"""
    float32_cache: bool = False
    """keep per-scene features as float32 in RAM: observation gathering skips the float16 ->
    float32 conversion (about 2x faster) at twice the memory (~100 KB per viewpoint)"""
    fast_episodes: bool = False
    """batched env, sampled (training) mode only: start finished slots' next episodes with one
    vectorised draw per step and report the finished episodes as arrays
    (``infos["episode_stats"]``: success, length, optimal_length, spl, return, scene) instead of
    record dicts. Same distribution as the sequential sampler (uniform scene, target, start),
    a different random stream; removes the per-episode Python work (for large B / GPUs)"""
    observations: Literal["full", "indices"] = "full"
    """batched env only. ``full``: every step returns the feature arrays (the contract of
    docs/contracts.md). ``indices``: it returns the global view index ``view`` (B,) instead, and
    the features stay resident in a :class:`cogrnav.envs.features.FeatureStore` that the model's
    input stage gathers from (no per-step copies; what the trainers and the evaluator use)"""

    def max_steps_for(self, room_type: str) -> int:
        return int(self.max_steps_per_room.get(room_type, self.max_steps))

    @classmethod
    def for_eval(cls, split: str = "test", **kw: Any) -> EnvConfig:
        """Evaluation caps: 100 steps, 200 for LivingRoom, 500 for RoboThor apartments."""
        per_room = {k: v for k, v in EVAL_MAX_STEPS.items() if k != "default"}
        return cls(
            split=split, max_steps=EVAL_MAX_STEPS["default"], max_steps_per_room=per_room, **kw
        )


class SceneArrays:
    """Everything the envs look up for one scene, as dense arrays indexed by viewpoint."""

    def __init__(
        self, scene: OfflineScene, obs_features: bool, min_score: float = 0.0, float32: bool = False
    ) -> None:
        self.scene = scene
        self.name = scene.name
        self.room_type = scene.room_type
        self.keys = scene.keys
        self.index = scene.index
        self.transitions = scene.transitions  # (V, 5) int32
        self.visible = scene.visible_targets  # (V, T) bool
        self.distance = scene.distances()  # (V, T) int32, -1 unreachable
        self.obs_features = obs_features
        self.min_score = min_score
        self.float32 = float32
        self._loaded = False
        self.visual: np.ndarray | None = None  # (V, 512, 7, 7) float16 (float32 if float32)
        self.det_features: np.ndarray | None = None  # (V, C, 256) float16 (float32 if float32)
        self.det_boxes: np.ndarray | None = None  # (V, C, 4) float32
        self.det_scores: np.ndarray | None = None  # (V, C) float32
        self.det_mask: np.ndarray | None = None  # (V, C) float32

    def load(self) -> None:
        """Read the feature files (once; only when observations need them)."""
        if self._loaded or not self.obs_features:
            return
        self.visual = self.scene.resnet()
        slots = self.scene.detections(self.min_score)
        self.det_features = slots.features
        if self.float32:
            self.visual = self.visual.astype(np.float32)
            self.det_features = self.det_features.astype(np.float32)
        self.det_boxes = slots.boxes
        self.det_scores = slots.scores
        self.det_mask = slots.mask.astype(np.float32)
        self._loaded = True


def observation_space(family: Family) -> spaces.Dict:
    """Single-env observation space (docs/contracts.md "Env")."""
    C, T = len(family.categories), len(family.targets)
    f32 = np.float32
    return spaces.Dict(
        {
            "visual": spaces.Box(-np.inf, np.inf, (512, 7, 7), f32),
            "det_features": spaces.Box(-np.inf, np.inf, (C, FEATURE_DIM), f32),
            "det_boxes": spaces.Box(0.0, 1.0, (C, 4), f32),
            "det_scores": spaces.Box(0.0, 1.0, (C,), f32),
            "det_mask": spaces.Box(0.0, 1.0, (C,), f32),
            "target": spaces.Discrete(T),
            "target_category": spaces.Discrete(C),
            "prev_action": spaces.Discrete(NUM_ACTIONS + 1),
        }
    )


def index_observation_space(family: Family, num_views: int) -> spaces.Dict:
    """Single-env observation space of ``observations="indices"`` (the view replaces features)."""
    C, T = len(family.categories), len(family.targets)
    return spaces.Dict(
        {
            "view": spaces.Discrete(max(num_views, 1)),
            "target": spaces.Discrete(T),
            "target_category": spaces.Discrete(C),
            "prev_action": spaces.Discrete(NUM_ACTIONS + 1),
        }
    )


def empty_obs(family: Family, batch: int) -> dict[str, np.ndarray]:
    """Zero observation batch ``(B, ...)`` with the contract's dtypes."""
    C = len(family.categories)
    return {
        "visual": np.zeros((batch, 512, 7, 7), np.float32),
        "det_features": np.zeros((batch, C, FEATURE_DIM), np.float32),
        "det_boxes": np.zeros((batch, C, 4), np.float32),
        "det_scores": np.zeros((batch, C), np.float32),
        "det_mask": np.zeros((batch, C), np.float32),
        "target": np.zeros((batch,), np.int64),
        "target_category": np.zeros((batch,), np.int64),
        "prev_action": np.full((batch,), NO_ACTION, np.int64),
    }


def fill_features(
    obs: dict[str, np.ndarray], rows: np.ndarray, arrs: SceneArrays, views: np.ndarray
) -> None:
    """Write the features of ``views`` of one scene into batch rows ``rows`` (fancy indexing)."""
    if not arrs.obs_features:
        return  # zeros (obs_features=False)
    arrs.load()
    assert arrs.visual is not None and arrs.det_features is not None
    assert arrs.det_boxes is not None and arrs.det_scores is not None and arrs.det_mask is not None
    obs["visual"][rows] = arrs.visual[views]
    obs["det_features"][rows] = arrs.det_features[views]
    obs["det_boxes"][rows] = arrs.det_boxes[views]
    obs["det_scores"][rows] = arrs.det_scores[views]
    obs["det_mask"][rows] = arrs.det_mask[views]


def step_rewards(
    visible_now: np.ndarray, actions: np.ndarray, step_penalty: float, success_reward: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rules of DESIGN §3 for a batch: returns (reward, terminated, success), all (B,).

    ``visible_now[b]``: a target instance is visible from the view where action ``b`` is taken.
    Done ends the episode; it succeeds iff the target is visible there.
    """
    terminated = actions == DONE
    success = terminated & visible_now
    reward = np.where(success, success_reward, -step_penalty).astype(np.float64)
    return reward, terminated, success


def spl(success: bool, optimal_length: int, length: int) -> float:
    """SPL of one episode in steps: S * L_opt / max(L_opt, L) (paper, "Metrics")."""
    if not success or optimal_length <= 0:
        return 0.0
    return float(optimal_length) / float(max(optimal_length, length))


def episode_record(
    *,
    scene: str,
    room_type: str,
    target: str,
    start: str,
    actions: list[int],
    success: bool,
    optimal_length: int,
    episode_id: int | None = None,
    ret: float | None = None,
) -> dict[str, Any]:
    """The per-episode record (DESIGN §3): also the final ``info`` of the single env."""
    rec: dict[str, Any] = {}
    if episode_id is not None:
        rec["id"] = int(episode_id)
    length = len(actions)
    rec.update(
        scene=scene,
        room_type=room_type,
        target=target,
        start=start,
        actions=[int(a) for a in actions],
        success=bool(success),
        length=length,
        optimal_length=int(optimal_length),
        spl=spl(success, optimal_length, length),
    )
    if ret is not None:
        rec["return"] = float(ret)
    return rec
