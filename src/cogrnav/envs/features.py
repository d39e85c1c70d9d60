"""Resident observation features: a split's ResNet maps and detection slots, loaded once.

The batched env in ``observations="indices"`` mode returns, per step, only the global view index
of every slot (plus the small per-step fields); :class:`FeatureStore` turns those indices into the
model's observation with one indexed read per field and batch. Nothing is copied per env and
step on the numpy side, the features cross no process or device boundary per step, and on CUDA
the whole store sits on the GPU, so a step moves ``B`` integers to the device instead of
``B x ~100 KB`` of float32 maps.

Layout (``N`` = views of the split, global index = env scene offset + local view)::

    visual        (N, 7, 7, 512)  float16 | bfloat16 | float32   channels-last ResNet-18 map
    det_features  (N, C, 256)     same dtype                      per-category best detection
    det_boxes     (N, C, 4)       float32
    det_scores    (N, C)          float32
    det_mask      (N, C)          float32

``gather`` returns ``visual`` as ``(B, 512, 7, 7)``, a channels-last *view* of the gathered rows:
the observation contract's shape with no transpose copy, and what the models' pointwise
projection (:func:`cogrnav.models.init.pointwise`) reads for free.

Memory: ~51 KB per view in 16-bit (about 1 GB for the quick preset's 16k training views; the
``paper`` preset's 751k views would need ~37 GB). Where a split does not fit, ``mmap_dir`` packs
it once into ``.npy`` files that are memory-mapped (the OS pages in what is gathered); the packed
files are reused while the scenes' feature files are unchanged.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from cogrnav.envs.core import SceneArrays
from cogrnav.errors import DataError
from cogrnav.offline.reader import DETR, FEATURE_DIM, RESNET

StoreDtype = Literal["float16", "bfloat16", "float32"]
TORCH_DTYPES: dict[str, torch.dtype] = {
    "float16": torch.float16,
    "bfloat16": torch.bfloat16,
    "float32": torch.float32,
}
_FIELDS = ("visual", "det_features", "det_boxes", "det_scores", "det_mask")
PACK_FORMAT = "cogrnav-resident/1"


def view_bytes(num_categories: int, dtype: StoreDtype = "float16") -> int:
    """Bytes one view takes in the store."""
    item = 4 if dtype == "float32" else 2
    return (512 * 49 + num_categories * FEATURE_DIM) * item + num_categories * (4 + 1 + 1) * 4


_SHARED_CPU_STORES = False


def share_cpu_stores(on: bool = True) -> None:
    """Make this process's CPU stores memory-mapped packs (``resident="mmap"``) unless a caller
    asks otherwise. For processes that train side by side on one dataset (``cogrnav run
    --jobs``): they then share one copy of the features in the OS page cache, where the
    ``auto`` rule would give each its own RAM copy (every process sees the memory free before
    the others have filled theirs; two copies of the 120 rooms' training split took 21 of
    23 GB)."""
    global _SHARED_CPU_STORES
    _SHARED_CPU_STORES = on


def available_memory() -> int:
    """Bytes of RAM the OS reports available (Linux ``MemAvailable``; total RAM elsewhere)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


class FeatureStore:
    """The features of the scenes of one batched env, resident and gathered by global view.

    Build it with :meth:`for_env`; ``gather(view)`` gives the observation fields for a batch.
    """

    def __init__(
        self,
        arrays: Sequence[SceneArrays],
        dtype: StoreDtype = "float16",
        device: str | torch.device = "cpu",
        mmap_dir: Path | None = None,
        progress: bool = False,
        ram_from_pack: bool = False,
    ) -> None:
        if dtype not in TORCH_DTYPES:
            raise ValueError(f"FeatureStore: dtype={dtype!r}; use one of {sorted(TORCH_DTYPES)}")
        self.dtype_name = dtype
        self.dtype = TORCH_DTYPES[dtype]
        self.device = torch.device(device)
        self.sizes = [len(a.keys) for a in arrays]
        self.num_views = int(sum(self.sizes))
        self.num_categories = len(arrays[0].scene.family.categories) if arrays else 0
        self.mmap_dir = Path(mmap_dir) if mmap_dir is not None else None
        self.tensors: dict[str, Tensor] = {}
        self.memmaps: dict[str, np.ndarray] = {}
        self.pack_dir: Path | None = None
        if self.mmap_dir is not None:
            self._build_mmap(arrays, self.mmap_dir, progress)
            if ram_from_pack:
                self._load_pack()  # one sequential read: the kernel's readahead is wanted here
            else:
                for m in self.memmaps.values():  # gathers are random: see _prefetch_rows
                    _advise(m, "MADV_RANDOM")
        else:
            self._build_ram(arrays, progress)

    # -- construction ---------------------------------------------------------------------------

    @classmethod
    def for_env(
        cls,
        env: Any,
        dtype: StoreDtype = "float16",
        device: str | torch.device = "cpu",
        resident: Literal["auto", "ram", "mmap"] | None = None,
        mmap_dir: Path | None = None,
        progress: bool = False,
        pack: bool | None = None,
    ) -> FeatureStore:
        """The store for a ``BatchedObjectNav``'s scenes, in the env's global view order.

        ``resident="auto"`` keeps the store in RAM when it takes at most half the available
        memory and memory-maps packed files otherwise (in ``mmap_dir``, default
        ``DATASET/.resident/``). ``None`` (the default) = ``auto``, or ``mmap`` for a CPU store
        after :func:`share_cpu_stores`.

        ``pack`` (RAM stores): fill the RAM copy from the packed files, building them first if
        needed, instead of from the scenes' HDF5 files. Reading HDF5 view by view runs at about
        1,000 views/s here, so a 170k-view training split takes minutes to load *for every run*;
        the pack is one sequential read once it exists. ``None`` = pack when the store takes at
        least ``PACK_MIN_BYTES`` and the disk has room; a dataset folder that cannot be written
        (e.g. read-only lineage data) falls back to the HDF5 files.
        """
        arrays = env.arrays
        c = len(env.family.categories)
        need = sum(len(a.keys) for a in arrays) * view_bytes(c, dtype)
        on_cuda = torch.device(device).type == "cuda"
        mode = resident or ("mmap" if _SHARED_CPU_STORES and not on_cuda else "auto")
        if mode == "auto":
            mode = "ram" if on_cuda or need <= available_memory() // 2 else "mmap"
        if mode == "mmap":
            if on_cuda:
                raise ValueError(
                    "FeatureStore: resident='mmap' is a CPU layout; on CUDA the store must fit "
                    "the GPU (restrict the split's scenes or use a smaller dtype)"
                )
            mmap_dir = mmap_dir or Path(env.dataset.root) / ".resident"
            return cls(arrays, dtype, device, mmap_dir=mmap_dir, progress=progress)
        folder = mmap_dir or Path(env.dataset.root) / ".resident"
        if pack is None:
            pack = need >= PACK_MIN_BYTES and _disk_free(folder) >= need + (1 << 30)
        if pack:
            try:
                return cls(
                    arrays, dtype, device, mmap_dir=folder, progress=progress, ram_from_pack=True
                )
            except (OSError, DataError) as e:  # read-only folder, full disk: read the scenes
                import logging

                logging.getLogger(__name__).warning(
                    f"FeatureStore: cannot pack into {folder} ({e}); reading the scenes' files"
                )
        return cls(arrays, dtype, device, progress=progress)

    def _scene_fields(self, arrs: SceneArrays) -> dict[str, np.ndarray]:
        """One scene's fields as numpy in the store layout (reads its feature files once)."""
        scene = arrs.scene
        visual = scene.resnet()  # (V, 512, 7, 7) float16
        slots = scene.detections(arrs.min_score)
        out = {
            "visual": np.ascontiguousarray(visual.transpose(0, 2, 3, 1)),  # (V, 7, 7, 512)
            "det_features": slots.features,  # (V, C, 256) float16
            "det_boxes": slots.boxes.astype(np.float32),
            "det_scores": slots.scores.astype(np.float32),
            "det_mask": slots.mask.astype(np.float32),
        }
        # The store is now the only copy the env needs: drop the reader's per-scene caches.
        drop = getattr(scene, "drop_feature_cache", None)
        if callable(drop):
            drop()
        return out

    def _bar(self, total: int, enabled: bool, desc: str) -> Any:
        if not enabled:
            return None
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="scene", leave=False)

    def _build_ram(self, arrays: Sequence[SceneArrays], progress: bool) -> None:
        n, c = self.num_views, self.num_categories
        big = self.dtype
        self.tensors = {
            "visual": torch.empty((n, 7, 7, 512), dtype=big),
            "det_features": torch.empty((n, c, FEATURE_DIM), dtype=big),
            "det_boxes": torch.empty((n, c, 4), dtype=torch.float32),
            "det_scores": torch.empty((n, c), dtype=torch.float32),
            "det_mask": torch.empty((n, c), dtype=torch.float32),
        }
        bar = self._bar(len(arrays), progress, "features")
        lo = 0
        for arrs, size in zip(arrays, self.sizes, strict=True):
            fields = self._scene_fields(arrs)
            for k in _FIELDS:
                self.tensors[k][lo : lo + size] = torch.from_numpy(fields[k]).to(
                    self.tensors[k].dtype
                )
            lo += size
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        if self.device.type != "cpu":
            self.tensors = {k: v.to(self.device) for k, v in self.tensors.items()}

    def _manifest(self, arrays: Sequence[SceneArrays]) -> dict[str, Any]:
        files = {}
        for a in arrays:
            for fname in (RESNET, DETR):
                p = a.scene.path / fname
                st = p.stat() if p.exists() else None
                files[f"{a.name}/{fname}"] = [st.st_size, st.st_mtime_ns] if st else None
        return {
            "format": PACK_FORMAT,
            "dtype": self.dtype_name,
            "scenes": [a.name for a in arrays],
            "sizes": self.sizes,
            "min_score": [a.min_score for a in arrays],
            "files": files,
        }

    def _build_mmap(self, arrays: Sequence[SceneArrays], folder: Path, progress: bool) -> None:
        """Pack the scenes into ``folder/*.npy`` once (reused while the sources are unchanged)."""
        import hashlib

        manifest = self._manifest(arrays)
        key = hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()[:16]
        pack = folder / key
        n, c = self.num_views, self.num_categories
        big = np.uint16 if self.dtype == torch.bfloat16 else np.dtype(self.dtype_name)
        shapes = {
            "visual": ((n, 7, 7, 512), big),
            "det_features": ((n, c, FEATURE_DIM), big),
            "det_boxes": ((n, c, 4), np.float32),
            "det_scores": ((n, c), np.float32),
            "det_mask": ((n, c), np.float32),
        }
        done = pack / "manifest.json"
        if not done.is_file():
            pack.mkdir(parents=True, exist_ok=True)
            with _locked(pack / ".lock"):  # ranks / jobs that start together pack it once
                if not done.is_file():
                    _check_pack_space(pack, shapes)
                    self._write_pack(arrays, pack, shapes, manifest, progress)
        self.memmaps = {k: np.load(pack / f"{k}.npy", mmap_mode="r") for k in _FIELDS}
        self.pack_dir = pack

    def _write_pack(
        self,
        arrays: Sequence[SceneArrays],
        pack: Path,
        shapes: dict[str, tuple[tuple[int, ...], Any]],
        manifest: dict[str, Any],
        progress: bool,
    ) -> None:
        done = pack / "manifest.json"
        maps = {
            k: np.lib.format.open_memmap(pack / f"{k}.npy", "w+", dtype=dt, shape=shape)
            for k, (shape, dt) in shapes.items()
        }
        bar = self._bar(len(arrays), progress, "packing features")
        lo = 0
        for arrs, size in zip(arrays, self.sizes, strict=True):
            fields = self._scene_fields(arrs)
            for k in _FIELDS:
                v = fields[k]
                if k in ("visual", "det_features") and self.dtype == torch.bfloat16:
                    v = torch.from_numpy(v).to(torch.bfloat16).view(torch.uint16).numpy()
                maps[k][lo : lo + size] = v
            lo += size
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        for m in maps.values():
            m.flush()
        del maps
        tmp = done.with_suffix(".tmp")
        tmp.write_text(json.dumps(manifest, indent=1))
        os.replace(tmp, done)  # the pack counts only once its manifest is in place

    def _load_pack(self) -> None:
        """Copy the memory-mapped pack into RAM (then on the device) and drop the maps."""
        self.tensors = {}
        for k, m in self.memmaps.items():
            t = torch.from_numpy(np.array(m))  # a copy: one sequential read of the file
            if k in ("visual", "det_features") and self.dtype == torch.bfloat16:
                t = t.view(torch.bfloat16)
            self.tensors[k] = t.to(self.device)
        self.memmaps = {}

    # -- use ------------------------------------------------------------------------------------

    @property
    def nbytes(self) -> int:
        """Bytes held (in RAM / on the device, or on disk for a memory-mapped store)."""
        if self.memmaps:
            return int(sum(m.nbytes for m in self.memmaps.values()))
        return int(sum(t.numel() * t.element_size() for t in self.tensors.values()))

    def gather(self, view: Tensor, dtype: torch.dtype | None = None) -> dict[str, Tensor]:
        """Observation features of global views ``view (B,)``, on the store's device.

        ``dtype`` is the floating type of ``visual`` / ``det_features`` (default: float32, the
        observation contract); pass the store's own dtype to skip the conversion (bf16 autocast).
        Returns ``visual (B, 512, 7, 7)`` (a channels-last view), ``det_features (B, C, 256)``,
        ``det_boxes (B, C, 4)``, ``det_scores (B, C)``, ``det_mask (B, C)``.
        """
        out_dtype = dtype or torch.float32
        if self.memmaps:
            rows = view.detach().cpu().numpy()
            for m in self.memmaps.values():
                _prefetch_rows(m, rows)
            raw = {k: m[rows] for k, m in self.memmaps.items()}  # one fancy read per field
            out: dict[str, Tensor] = {}
            for k, v in raw.items():
                t = torch.from_numpy(np.ascontiguousarray(v))
                if k in ("visual", "det_features") and self.dtype == torch.bfloat16:
                    t = t.view(torch.bfloat16)
                out[k] = t.to(self.device)
        else:
            idx = view.to(self.device)
            out = {k: t.index_select(0, idx) for k, t in self.tensors.items()}
        for k in ("visual", "det_features"):
            out[k] = out[k].to(out_dtype)
        out["visual"] = out["visual"].permute(0, 3, 1, 2)  # (B, 512, 7, 7), channels-last strides
        return out

    def observe(
        self, obs: Mapping[str, Any], dtype: torch.dtype | None = None
    ) -> dict[str, Tensor]:
        """An ``observations="indices"`` batch (``view``, ``target``, ``target_category``,
        ``prev_action``; numpy or tensors) -> the full observation dict of tensors on the device."""
        small = {
            k: torch.as_tensor(np.asarray(obs[k]) if not isinstance(obs[k], Tensor) else obs[k]).to(
                self.device, non_blocking=True
            )
            for k in ("view", "target", "target_category", "prev_action")
        }
        out = self.gather(small["view"], dtype)
        out.update({k: small[k] for k in ("target", "target_category", "prev_action")})
        return out


def _advise(m: np.ndarray, advice: str, start: int = 0, length: int = 0) -> bool:
    """``madvise`` on a numpy memmap's mapping where the platform has it (Linux, macOS); a no-op
    elsewhere. Only the kernel's paging changes, never the bytes read."""
    import mmap

    mm = getattr(m, "_mmap", None)
    flag = getattr(mmap, advice, None)
    if mm is None or flag is None or not hasattr(mm, "madvise"):
        return False
    try:
        mm.madvise(flag, start, length) if length else mm.madvise(flag)
    except (OSError, ValueError):
        return False
    return True


def _prefetch_rows(m: np.ndarray, rows: np.ndarray) -> None:
    """Ask the kernel for exactly these rows' pages (``MADV_WILLNEED``) before they are read.

    Why: the maps are ``MADV_RANDOM`` (a page fault reads no more than the faulting page; with
    the default, a fault read ``read_ahead_kb`` around it, 8 MB on some VMs: ~1.5 MB of disk read
    for every 62-KB view gathered from a pack larger than the RAM). Without readahead a cold
    view would be read page by page, one synchronous fault at a time; this issues the batch's
    reads together. ``python benchmarks/bench_mmap_gather.py`` measures the three ways.
    """
    import mmap

    mm = getattr(m, "_mmap", None)
    if mm is None or not hasattr(mmap, "MADV_WILLNEED") or not hasattr(mm, "madvise"):
        return
    row = int(m.strides[0])
    base = int(getattr(m, "offset", 0)) % mmap.ALLOCATIONGRANULARITY  # the array's start in the map
    page = mmap.PAGESIZE
    try:  # one syscall a row on the gather's hot path: no per-row lookups
        for r in np.unique(rows).tolist():
            lo = base + r * row
            start = lo - lo % page
            mm.madvise(mmap.MADV_WILLNEED, start, lo + row - start)
    except (OSError, ValueError):
        return


# RAM stores at least this large are filled from a pack (see FeatureStore.for_env): ~5k views.
PACK_MIN_BYTES = 256 << 20


def _disk_free(folder: Path) -> int:
    """Free bytes on the file system that holds ``folder`` (:func:`cogrnav.offline.io.disk_free`)."""
    from cogrnav.offline.io import disk_free

    return disk_free(folder)


def _check_pack_space(pack: Path, shapes: dict[str, tuple[tuple[int, ...], Any]]) -> None:
    """Refuse a pack the disk cannot hold, before writing it.

    The pack's ``.npy`` files are sparse memory maps. A write that finds the disk full is then
    not an ``OSError``: the kernel kills the process with SIGBUS. A ``--jobs 2`` study would only
    say that a process died (exit code -7), with gigabytes of half-written pack on the disk."""
    need = sum(int(np.prod(shape)) * np.dtype(dt).itemsize for shape, dt in shapes.values())
    # A pack left half-written by a killed process is rewritten in place: its blocks free up.
    mine = 0
    for f in pack.glob("*.npy"):
        try:
            mine += f.stat().st_blocks * 512
        except (OSError, AttributeError):  # st_blocks is POSIX-only
            continue
    free = _disk_free(pack) + mine
    if need + (256 << 20) > free:  # headroom for the manifest, logs and checkpoints
        others = sorted(p.name for p in pack.parent.iterdir() if p.is_dir() and p != pack)
        stale = (
            f" {len(others)} other pack(s) in {pack.parent} ({', '.join(others)}) were built "
            "from other files or splits and can be deleted if no run uses them."
            if others
            else ""
        )
        raise DataError(
            f"the memory-mapped features of this split need {need / 1e9:.1f} GB in "
            f"{pack.parent}, but its disk has {free / 1e9:.1f} GB free. Free space there and "
            "rerun (the whole `.resident` folder can be deleted: it is rebuilt when needed)."
            f"{stale} Runs with --jobs 1 hold a split in RAM instead when it takes at most "
            "half the available memory."
        )


class _locked:
    """An exclusive ``flock`` on ``path`` for the ``with`` block (POSIX; no-op elsewhere)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd: int | None = None

    def __enter__(self) -> None:
        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            import fcntl

            fcntl.flock(self.fd, fcntl.LOCK_EX)
        except ImportError:
            pass

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing releases the lock
            self.fd = None


_CACHE: dict[tuple[Any, ...], FeatureStore] = {}
_CACHE_SIZE = 2  # e.g. the val and the test split while checkpoints are scored
_TRAIN_CACHE: dict[tuple[Any, ...], FeatureStore] = {}  # at most one: the last training split
TRAIN_CACHE_HEADROOM = 3
"""A training split's RAM store is kept for the next run only while the memory still available
is at least this many times its size (a memory-mapped store is always kept: it costs no RAM)."""


def _store_key(env: Any, dtype: str, device: Any) -> tuple[Any, ...]:
    """What a store's content depends on: the scenes, in order, their feature files (size and
    mtime, so a re-baked scene is read again), the detection threshold, dtype and device."""
    stamps: list[tuple[int, int] | None] = []
    for a in env.arrays:
        for fname in (RESNET, DETR):
            try:
                st = (a.scene.path / fname).stat()
                stamps.append((st.st_size, st.st_mtime_ns))
            except OSError:
                stamps.append(None)
    return (
        str(Path(env.dataset.root).resolve()),
        tuple(env.scene_names),
        tuple(stamps),
        float(env.config.detection_min_score),
        dtype,
        str(torch.device(device)),
    )


def cached_store(env: Any, dtype: StoreDtype = "float16", device: Any = "cpu") -> FeatureStore:
    """:meth:`FeatureStore.for_env`, reused across calls for the same scenes (checkpoint
    selection scores many checkpoints on one split: the features are read once).

    Keyed by :func:`_store_key`; at most ``_CACHE_SIZE`` stores are kept (least recently used
    dropped)."""
    key = _store_key(env, dtype, device)
    store = _CACHE.pop(key, None)
    if store is None:
        store = FeatureStore.for_env(env, dtype=dtype, device=device)
    _CACHE[key] = store  # most recent last
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    return store


def training_store(
    env: Any, dtype: StoreDtype = "float16", device: Any = "cpu", progress: bool = False
) -> FeatureStore:
    """The training split's store, reused by the next training run of this process on the same
    scenes (``cogrnav run`` / ``study`` train every row and seed on one split, one after another:
    without this each run reads the split's files again, a few seconds per 1,000 views from
    HDF5). Training only reads the store, so sharing it cannot change a run.

    One split is kept, and only a CPU store: memory-mapped, or in RAM when the memory still
    available is at least ``TRAIN_CACHE_HEADROOM`` times its size (a 120-room RAM store is not
    kept on a 23 GB machine; the quick one is)."""
    key = _store_key(env, dtype, device)
    store = _TRAIN_CACHE.get(key)
    if store is not None:
        return store
    _TRAIN_CACHE.clear()  # drop the previous split before reading the next
    store = FeatureStore.for_env(env, dtype=dtype, device=device, progress=progress)
    if store.device.type == "cpu" and (
        store.memmaps or store.nbytes * TRAIN_CACHE_HEADROOM <= available_memory()
    ):
        _TRAIN_CACHE[key] = store
    return store


def clear_cache() -> None:
    """Drop every cached store (frees their memory)."""
    _CACHE.clear()
    _TRAIN_CACHE.clear()
