"""The bake-stage interface. Every producer of per-scene files (the synthetic world, ResNet-18
features, detections) is a Stage; the orchestrator in ``cogrnav.sources.bake`` runs them in order,
scene by scene, and records completion so that a killed bake resumes where it stopped."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Stage(Protocol):
    """One bake stage.

    ``prepare`` runs once per dataset after every scene has finished the previous stages (e.g. to
    pretrain a backbone or train a detector on the training scenes' images); it returns provenance
    that is stored under ``dataset.json["stages"][name]``. ``run_scene`` writes the stage's output
    files into one scene folder, each through ``cogrnav.offline.io.atomic_path``, and may return a
    small summary dict (stored in the scene's done marker). A stage may also declare
    ``bytes_per_view``, a lower bound of what it writes per view, for the bake's disk check
    (``cogrnav.sources.bake.check_disk_space``).
    """

    name: str
    outputs: tuple[str, ...]

    def prepare(
        self, root: Path, meta: dict[str, Any], scene_names: list[str]
    ) -> dict[str, Any]: ...

    def run_scene(self, scene_dir: Path, meta: dict[str, Any]) -> dict[str, Any] | None: ...
