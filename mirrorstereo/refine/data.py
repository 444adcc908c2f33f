"""Training data for RefineNet: simulated pairs, the classical matcher's output, and one numpy -> torch
converter.

Every item is drawn from its own seed (``base_seed + index``), so a dataset is a pure function of its
arguments; the validation split uses seeds the training split never reaches. numpy and OpenCV do all
the work (:func:`make_item`); :func:`to_sample` is the only place where arrays become tensors.

Example:
    >>> from mirrorstereo.match import MatcherConfig
    >>> data = PairDataset(base_seed=5, length=2, size=(64, 48), max_disparity_px=16,
    ...                    matcher=MatcherConfig(name="sgm", max_disparity_px=16))
    >>> sample = data[1]
    >>> tuple(sample.left.shape), tuple(sample.disparity.shape), sample.valid.dtype
    ((3, 48, 64), (1, 48, 64), torch.float32)
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np
import torch
from torch.utils.data import Dataset

from mirrorstereo.check import ConfigError, InputError, check_shape
from mirrorstereo.config import to_mapping
from mirrorstereo.io.atomic import atomic_path
from mirrorstereo.match import Disparity, MatcherConfig, fill_scanline_background, fill_wls, match
from mirrorstereo.sim.pairs import make_pair

Fill = Literal["scanline", "wls", "none"]

# Bump when make_pair or make_item change what a seed produces: cached shards of older data are ignored.
DATA_VERSION = 2


class RefineSample(NamedTuple):
    """One training example as tensors (a batch of them has a leading B axis: DataLoader's default
    collate keeps the NamedTuple).

    Attributes:
        left: (3, H, W) float32 RGB in [0, 1], the rectified left view.
        disparity: (1, H, W) float32 px, the classical initialisation (holes filled), 0 where none.
        valid: (1, H, W) float32 in {0, 1}, 1 where the matcher measured the pixel.
        gt: (1, H, W) float32 px, exact ground truth (defined at every pixel of a simulated pair).
        occluded: (1, H, W) bool, left pixels hidden in the right view.
    """

    left: torch.Tensor
    disparity: torch.Tensor
    valid: torch.Tensor
    gt: torch.Tensor
    occluded: torch.Tensor


@dataclass(frozen=True, eq=False)
class RefineItem:
    """One training example as arrays, the form that is generated and cached.

    Attributes:
        left_bgr: (H, W, 3) uint8 BGR left view.
        init_px: (H, W) float32 px, the matcher's disparity with holes filled, 0 where none.
        measured: (H, W) bool, the matcher's valid mask (before filling).
        gt_px: (H, W) float32 px ground truth.
        occluded: (H, W) bool.
    """

    left_bgr: np.ndarray
    init_px: np.ndarray
    measured: np.ndarray
    gt_px: np.ndarray
    occluded: np.ndarray

    def __post_init__(self) -> None:
        check_shape(self.left_bgr, ("H", "W", 3), "left_bgr")
        size = self.left_bgr.shape[:2]
        for name in ("init_px", "measured", "gt_px", "occluded"):
            check_shape(getattr(self, name), size, name)


def initialise(left_bgr: np.ndarray, right_bgr: np.ndarray, matcher: MatcherConfig, fill: Fill = "scanline"
               ) -> tuple[Disparity, Disparity]:
    """The classical input of RefineNet: the matcher's disparity and its hole-filled version.

    Args:
        left_bgr, right_bgr: (H, W, 3) uint8 BGR rectified views.
        matcher: the classical matcher's settings.
        fill: ``scanline`` (:func:`fill_scanline_background`), ``wls`` (:func:`fill_wls`) or ``none``.

    Returns:
        (measured, filled): :class:`Disparity` as matched and after filling; ``filled.disparity_px`` is
        0 wherever ``filled.valid`` is False.
    """
    measured = match(left_bgr, right_bgr, matcher)
    if fill == "scanline":
        filled = fill_scanline_background(measured)
    elif fill == "wls":
        filled = fill_wls(measured, left_bgr)
    elif fill == "none":
        filled = measured
    else:
        raise ConfigError(f"fill: expected 'scanline', 'wls' or 'none', got {fill!r}")
    values = np.where(filled.valid, filled.disparity_px, 0.0).astype(np.float32)
    return measured, Disparity(values, filled.valid)


def make_item(seed: int, size: tuple[int, int], max_disparity_px: float, matcher: MatcherConfig,
              fill: Fill = "scanline", photometric: bool = True) -> RefineItem:
    """Simulate the pair of ``seed`` and run the classical stage on it (see :func:`initialise`)."""
    pair = make_pair(seed, size, max_disparity_px, photometric=photometric)
    measured, filled = initialise(pair.left_bgr, pair.right_bgr, matcher, fill)
    return RefineItem(pair.left_bgr, filled.disparity_px, measured.valid, pair.disparity_px, pair.occluded)


def to_sample(item: RefineItem) -> RefineSample:
    """The numpy -> torch border of the training data: BGR uint8 -> RGB float [0, 1], (H, W) -> (1, H, W)."""
    left = torch.from_numpy(np.ascontiguousarray(item.left_bgr[:, :, ::-1].transpose(2, 0, 1))).float() / 255.0

    def plane(array: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array)).to(dtype)[None]

    return RefineSample(left, plane(item.init_px, torch.float32), plane(item.measured, torch.float32),
                        plane(item.gt_px, torch.float32), plane(item.occluded, torch.bool))


class PairDataset(Dataset):
    """``length`` simulated examples with seeds ``base_seed .. base_seed + length - 1``.

    Args:
        base_seed: seed of item 0, >= 0.
        length: number of items, >= 1.
        size: (w, h) of the views, px.
        max_disparity_px: the simulator's disparity bound, px; the matcher must search at least as far.
        matcher: the classical matcher that makes the network input.
        fill: how the matcher's holes are filled (see :func:`initialise`).
        photometric: simulate camera effects (gain, gamma, blur, noise, vignetting).
        cache_dir: None: generate every item on the fly; a folder: read items from the npz shards that
            :meth:`write_shards` left in a sub-folder named by :meth:`cache_key`; a missing shard is an
            error (call :meth:`write_shards` first). Shards stay in memory once read.
        shard_size: items per cached shard.
    """

    def __init__(self, base_seed: int, length: int, size: tuple[int, int], max_disparity_px: int,
                 matcher: MatcherConfig, fill: Fill = "scanline", photometric: bool = True,
                 cache_dir: str | os.PathLike | None = None, shard_size: int = 64) -> None:
        if base_seed < 0 or length < 1 or shard_size < 1:
            raise ConfigError(f"PairDataset: expected base_seed >= 0, length >= 1, shard_size >= 1, got "
                              f"{base_seed}, {length}, {shard_size}")
        if matcher.max_disparity_px < max_disparity_px:
            raise ConfigError(f"matcher.max_disparity_px: expected at least the data's max_disparity_px "
                              f"({max_disparity_px}) so every true disparity can be found, got "
                              f"{matcher.max_disparity_px}")
        if fill not in ("scanline", "wls", "none"):
            raise ConfigError(f"fill: expected 'scanline', 'wls' or 'none', got {fill!r}")
        self.base_seed = int(base_seed)
        self.length = int(length)
        self.size = (int(size[0]), int(size[1]))
        self.max_disparity_px = max_disparity_px
        self.matcher = matcher
        self.fill = fill
        self.photometric = photometric
        self.shard_size = int(shard_size)
        self.cache_dir = None if cache_dir is None else Path(cache_dir) / self.cache_key()

    def __len__(self) -> int:
        return self.length

    def cache_key(self) -> str:
        """A folder name that changes with everything that decides the items' content."""
        settings = {"version": DATA_VERSION, "base_seed": self.base_seed, "length": self.length,
                    "size": list(self.size), "max_disparity_px": self.max_disparity_px,
                    "matcher": to_mapping(self.matcher), "fill": self.fill, "photometric": self.photometric,
                    "shard_size": self.shard_size}
        digest = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
        return f"seed{self.base_seed}-n{self.length}-{digest}"

    def item(self, index: int) -> RefineItem:
        """Item ``index`` as arrays (from the cache when there is one)."""
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} items")
        if self.cache_dir is not None:
            shard = _load_shard(self.shard_path(index // self.shard_size))
            k = index % self.shard_size
            return RefineItem(*(shard[name][k] for name in _FIELDS))
        return make_item(self.base_seed + index, self.size, self.max_disparity_px, self.matcher, self.fill,
                         self.photometric)

    def __getitem__(self, index: int) -> RefineSample:
        return to_sample(self.item(index))

    def shard_path(self, shard: int) -> Path:
        """The npz file of shard ``shard`` (items ``shard * shard_size ...``) in the cache folder."""
        if self.cache_dir is None:
            raise ConfigError("PairDataset: no cache_dir, so there are no shards")
        return self.cache_dir / f"shard{shard:05d}.npz"

    def write_shards(self, workers: int = 1, progress: bool = True) -> None:
        """Generate every missing shard of the cache (a no-op without ``cache_dir``), with a tqdm bar.

        Args:
            workers: processes that generate shards side by side (1: this process only).
            progress: show the bar.
        """
        if self.cache_dir is None:
            return
        from concurrent.futures import ProcessPoolExecutor

        from tqdm import tqdm

        count = -(-self.length // self.shard_size)
        missing = [k for k in range(count) if not self.shard_path(k).exists()]
        if not missing:
            return
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        with tqdm(total=len(missing), unit="shard", desc=f"caching {self.cache_dir.name}",
                  disable=not progress) as bar:
            if workers <= 1:
                for k in missing:
                    self._write_shard(k)
                    bar.update(1)
                return
            with ProcessPoolExecutor(workers, initializer=_single_threaded) as pool:
                for _ in pool.map(self._write_shard, missing):
                    bar.update(1)

    def _write_shard(self, shard: int) -> None:
        start = shard * self.shard_size
        items = [make_item(self.base_seed + index, self.size, self.max_disparity_px, self.matcher, self.fill,
                           self.photometric) for index in range(start, min(start + self.shard_size, self.length))]
        arrays = {name: np.stack([getattr(item, name) for item in items]) for name in _FIELDS}
        with atomic_path(self.shard_path(shard)) as tmp:
            np.savez(tmp, **arrays)


def _single_threaded() -> None:
    # One generating process per core: OpenCV's own thread pool would only oversubscribe them.
    import cv2

    cv2.setNumThreads(1)


_FIELDS = ("left_bgr", "init_px", "measured", "gt_px", "occluded")


# Shards stay in memory once read (per process), so a shuffled epoch reads each file once.
@functools.lru_cache(maxsize=None)
def _load_shard(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError(f"{path}: cached shard missing (run the DataModule's prepare_data first)")
    with np.load(path) as data:
        return {name: data[name] for name in _FIELDS}
