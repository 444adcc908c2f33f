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

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from mirrorstereo.check import ConfigError, InputError, check_shape
from mirrorstereo.config import to_mapping
from mirrorstereo.io.atomic import atomic_path
from mirrorstereo.match import Disparity, MatcherConfig, fill_holes, match
from mirrorstereo.match.refine_input import network_inputs
from mirrorstereo.sim.pairs import Pair, make_pair

Fill = Literal["scanline", "wls", "none"]

# Bump when make_pair or make_item change what a seed produces: cached shards of older data are ignored.
# 3: items keep the right view (photometric-error input); 4: rig pairs can be mixed in; 5: the one-pass SGM
# checks that matches land on the right view's data; 6: the second candidate is the background surface
DATA_VERSION = 6


class RefineSample(NamedTuple):
    """One training example as tensors (a batch of them has a leading B axis: DataLoader's default
    collate keeps the NamedTuple).

    Attributes:
        left: (3, H, W) float32 RGB in [0, 1], the rectified left view.
        disparity: (1, H, W) float32 px, the classical initialisation (holes filled), 0 where none.
        valid: (1, H, W) float32 in {0, 1}, 1 where the matcher measured the pixel.
        gt: (1, H, W) float32 px, exact ground truth (defined at every pixel of a simulated pair).
        occluded: (1, H, W) bool, left pixels hidden in the right view.
        error: (1, H, W) float32 in [0, 1], the photometric error of ``disparity``
            (:func:`mirrorstereo.match.refine_input.warp_error`).
        candidates: (2, H, W) float32 px, the row neighbours' candidates
            (:func:`mirrorstereo.match.refine_input.row_candidates`).
    """

    left: torch.Tensor
    disparity: torch.Tensor
    valid: torch.Tensor
    gt: torch.Tensor
    occluded: torch.Tensor
    error: torch.Tensor
    candidates: torch.Tensor

    def inputs(self, names: tuple[str, ...]) -> tuple[torch.Tensor, ...]:
        """The network inputs ``names`` (a :attr:`RefineNet.input_names`), in that order."""
        return tuple(getattr(self, name) for name in names)


@dataclass(frozen=True, eq=False)
class RefineItem:
    """One training example as arrays, the form that is generated and cached.

    Attributes:
        left_bgr: (H, W, 3) uint8 BGR left view.
        right_bgr: (H, W, 3) uint8 BGR right view.
        init_px: (H, W) float32 px, the matcher's disparity with holes filled, 0 where none.
        measured: (H, W) bool, the matcher's valid mask (before filling).
        gt_px: (H, W) float32 px ground truth.
        occluded: (H, W) bool.
    """

    left_bgr: np.ndarray
    right_bgr: np.ndarray
    init_px: np.ndarray
    measured: np.ndarray
    gt_px: np.ndarray
    occluded: np.ndarray

    def __post_init__(self) -> None:
        check_shape(self.left_bgr, ("H", "W", 3), "left_bgr")
        size = self.left_bgr.shape[:2]
        check_shape(self.right_bgr, size + (3,), "right_bgr")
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
    filled = fill_holes(measured, left_bgr, fill)  # the runtime fills through the same function
    values = np.where(filled.valid, filled.disparity_px, 0.0).astype(np.float32)
    return measured, Disparity(values, filled.valid)


def make_item(seed: int, size: tuple[int, int], max_disparity_px: float, matcher: MatcherConfig,
              fill: Fill = "scanline", photometric: bool = True, rig: str | None = None,
              rig_fraction: float = 0.0) -> RefineItem:
    """Simulate the pair of ``seed`` and run the classical stage on it (see :func:`initialise`).

    With ``rig`` and ``rig_fraction`` > 0, that fraction of the seeds (drawn from the seed itself) is a rig
    pair (:func:`rig_item`) instead of a fast layered pair.
    """
    if rig is not None and rig_fraction > 0 and np.random.default_rng([int(seed), 0x4D4958]).random() < rig_fraction:
        pair = rig_item(seed, rig, size)
    else:
        pair = make_pair(seed, size, max_disparity_px, photometric=photometric)
    measured, filled = initialise(pair.left_bgr, pair.right_bgr, matcher, fill)
    return RefineItem(pair.left_bgr, pair.right_bgr, filled.disparity_px, measured.valid, pair.disparity_px,
                      pair.occluded)


@functools.lru_cache(maxsize=4)
def _rig_chain(name: str):
    # The rig's calibration from rendered boards (cached on disk after the first run, ~30 s) and its
    # remap rectifier (imported here lazily: only rig pairs need them).
    from mirrorstereo.calib.simulated import simulated_calibration
    from mirrorstereo.config import resolve_config
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.rig.spec import load_rig
    from mirrorstereo.runtime.remap import RemapRectifier

    rig = load_rig(resolve_config(name, "rig"))
    sim = simulated_calibration(rig, log=lambda _: None)
    rectifier = RemapRectifier(*rectification_maps(sim.calib), frame_size=sim.calib.frame_size)
    return rig, sim.calib, rectifier, sim.pose


def rig_item(seed: int, rig: str, size: tuple[int, int], windows: int = 8):
    """A rig pair (:func:`mirrorstereo.sim.rig_pairs.make_rig_pair` through the calibrated rig ``rig``)
    cropped to ``size``: of ``windows`` seeded windows, the one with the most trusted truth.

    Returns:
        a :class:`~mirrorstereo.sim.pairs.Pair`-like value with left_bgr, right_bgr, disparity_px (NaN
        where the truth is missing or not trusted: ``RigPair.trusted``) and occluded, each (h, w) = size.
    """
    from mirrorstereo.sim.rig_pairs import make_rig_pair

    rig_spec, calib, rectifier, pose = _rig_chain(rig)
    pair = make_rig_pair(int(seed), rig_spec, calib, rectifier, pose)
    width, height = size
    full_h, full_w = pair.shape
    if width > full_w or height > full_h:
        raise ConfigError(f"data.size {width}x{height}: larger than the {rig} rig's rectified view {full_w}x{full_h}")
    rng = np.random.default_rng([int(seed), 0x43524F50])
    corners = np.stack([rng.integers(0, full_h - height + 1, windows), rng.integers(0, full_w - width + 1, windows)], 1)
    integral = cv2.integral(pair.trusted.astype(np.uint8))
    counts = [integral[y + height, x + width] - integral[y, x + width] - integral[y + height, x] + integral[y, x]
              for y, x in corners]
    y, x = corners[int(np.argmax(counts))]
    window = np.s_[y:y + height, x:x + width]
    gt = np.where(pair.trusted, pair.disparity_px, np.nan).astype(np.float32)
    return Pair(pair.left_bgr[window].copy(), pair.right_bgr[window].copy(), gt[window].copy(),
                pair.occluded[window].copy())


def to_sample(item: RefineItem) -> RefineSample:
    """The numpy -> torch border of the training data, through the features the edge runtime computes
    (:func:`~mirrorstereo.match.refine_input.network_inputs`): the same definition on both sides."""
    filled = Disparity(item.init_px, item.init_px > 0)
    features = network_inputs(item.left_bgr, item.right_bgr, filled, item.measured)

    def plane(array: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array)).to(dtype)[None]

    return RefineSample(*(torch.from_numpy(features[name][0]) for name in ("left", "disparity", "valid")),
                        plane(item.gt_px, torch.float32), plane(item.occluded, torch.bool),
                        torch.from_numpy(features["error"][0]), torch.from_numpy(features["candidates"][0]))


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
        rig: a rig config name (e.g. ``default``) for rig pairs, or None (fast layered pairs only).
        rig_fraction: the fraction of items that are rig pairs (:func:`rig_item`), in [0, 1].
        cache_dir: None: generate every item on the fly; a folder: read items from the npz shards that
            :meth:`write_shards` left in a sub-folder named by :meth:`cache_key`; a missing shard is an
            error (call :meth:`write_shards` first). Shards stay in memory once read.
        shard_size: items per cached shard.
    """

    def __init__(self, base_seed: int, length: int, size: tuple[int, int], max_disparity_px: int,
                 matcher: MatcherConfig, fill: Fill = "scanline", photometric: bool = True,
                 cache_dir: str | os.PathLike | None = None, shard_size: int = 64, rig: str | None = None,
                 rig_fraction: float = 0.0) -> None:
        if base_seed < 0 or length < 1 or shard_size < 1:
            raise ConfigError(f"PairDataset: expected base_seed >= 0, length >= 1, shard_size >= 1, got "
                              f"{base_seed}, {length}, {shard_size}")
        if matcher.max_disparity_px < max_disparity_px:
            raise ConfigError(f"matcher.max_disparity_px: expected at least the data's max_disparity_px "
                              f"({max_disparity_px}) so every true disparity can be found, got "
                              f"{matcher.max_disparity_px}")
        if fill not in ("scanline", "wls", "none"):
            raise ConfigError(f"fill: expected 'scanline', 'wls' or 'none', got {fill!r}")
        if not 0.0 <= rig_fraction <= 1.0 or (rig_fraction > 0 and rig is None):
            raise ConfigError(f"rig_fraction: expected a value in [0, 1] (and a rig when above 0), got "
                              f"{rig_fraction} with rig {rig!r}")
        self.rig = rig
        self.rig_fraction = float(rig_fraction) if rig is not None else 0.0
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
        if self.rig_fraction > 0:  # older keys stay valid for fast-pair-only data
            settings.update(rig=self.rig, rig_fraction=self.rig_fraction)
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
                         self.photometric, self.rig, self.rig_fraction)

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
                           self.photometric, self.rig, self.rig_fraction)
                 for index in range(start, min(start + self.shard_size, self.length))]
        arrays = {name: np.stack([getattr(item, name) for item in items]) for name in _FIELDS}
        with atomic_path(self.shard_path(shard)) as tmp:
            np.savez(tmp, **arrays)


def _single_threaded() -> None:
    # One generating process per core: OpenCV's own thread pool would only oversubscribe them.
    import cv2

    cv2.setNumThreads(1)


_FIELDS = ("left_bgr", "right_bgr", "init_px", "measured", "gt_px", "occluded")


# Shards stay in memory once read (per process), so a shuffled epoch reads each file once.
@functools.lru_cache(maxsize=None)
def _load_shard(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError(f"{path}: cached shard missing (run the DataModule's prepare_data first)")
    with np.load(path) as data:
        return {name: data[name] for name in _FIELDS}
