"""The ablation runner: matchers x post-processing x datasets, each cell scored with the project's metrics.

``mirrorstereo ablate --config configs/ablation/default.yaml --out DIR`` is :func:`run_ablation` of the
file's :class:`AblationConfig` (:func:`load_ablation_config`). A *cell* is one (dataset, matcher,
post-processing) triple; its figures are means over the dataset's frames of the per-frame figures.

Columns of ``results.csv`` (:data:`COLUMNS`; a figure that a dataset cannot give is empty, NaN in Python):

Rig scenes (:func:`mirrorstereo.sim.rig_pairs.make_rig_pair`, the training generator, on held-out seeds) score
disparity on their **trusted** truth only (``RigPair.trusted``: where the calibrated pinhole model of the
convex view agrees with the images' own correspondence within 1.5 px; elsewhere, mostly the periphery,
f B / Z is not what any matcher can see, so counting it would measure the calibration, not the matcher).
Their depth and object figures use the full truth.

* ``epe_px``, ``bad1_pct``, ``bad2_pct``, ``bad3_pct``: over **all** pixels with ground truth, holes counted
  as errors in bad-x (:func:`mirrorstereo.eval.metrics.bad`, ``holes="error"``); EPE averages the pixels
  that have a value (a hole has no error size; after any filling that is every pixel).
* ``epe_valid_px``, ``bad1_valid_pct``, ... : on the **matcher's valid pixels** (its own mask before any
  filling, ``holes="skip"``): what the post-processing does to the pixels that were measured.
* ``density_pct``: pixels with a value among those with ground truth, after the post-processing.
* ``epe_noc_px``, ``bad2_noc_pct``, ``epe_occ_px``, ``bad2_occ_pct``: the all-pixel figures on non-occluded
  and occluded pixels. Occlusion is the simulator's (fast pairs; rig pairs: from the right view's own truth),
  a Middlebury ``mask0nocc.png`` where a folder has one, else :func:`occlusion_from_disparity` of the ground
  truth.
* rig scenes only: ``depth_absrel_pct`` (mean |Z / Z_true - 1| over pixels with a value and any true depth,
  trusted or not; calibrated pinhole depth) and ``distance_err_pct``, ``area_err_pct``, ``volume_err_pct``:
  median |relative error| over the true objects of the segmentation's measurement
  (:func:`mirrorstereo.recon.reconstruct_objects`) against the same measurement of the simulator's truth
  (:func:`mirrorstereo.eval.objects.true_objects`: the scene traced along the rig's ray of each rectified
  pixel),
  ``objects_found`` / ``objects_true``.
* ``ms_per_frame``: wall time of the matcher plus the post-processing, ms.

A second table (``depth_models.csv``, rig scenes only) puts the calibrated pinhole depth beside the
paper's mirror formula (both from :mod:`mirrorstereo.rig.depth` via
:func:`mirrorstereo.recon.depth_from_disparity`) against the simulator's depth, in bins of true depth, for
the true disparity (the models' own error) and for one matcher's disparity.

Resume: each finished cell is stored as ``DIR/cells/<key>.json`` (plus ``<key>.npz``, its disparity on the
first frame, for the figure), where the key hashes everything the cell depends on (dataset settings,
matcher settings, post-processing, the model file's hash, the package version); a rerun loads those and
computes only the rest. Every file is written atomically.

Example:
    >>> import numpy as np
    >>> gt = np.array([[2.0] * 8 + [5.0, 5.0] + [2.0] * 4])  # a bar at columns 8-9, 3 px nearer than the wall
    >>> occlusion_from_disparity(gt).astype(int)  # 5-6: the wall behind the bar; 0-1: matches leave the view
    array([[1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0]])
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from mirrorstereo import __version__
from mirrorstereo.check import ConfigError, InputError
from mirrorstereo.config import CONFIG_ROOT, from_mapping, to_mapping
from mirrorstereo.eval.metrics import bad, density, epe
from mirrorstereo.io import atomic_path, atomic_write_text, load_yaml, read_image, read_pfm, save_yaml
from mirrorstereo.match import (Disparity, GraphCutConfig, MatcherConfig, SgmConfig, fill_scanline_background,
                                fill_wls, match)
from mirrorstereo.match.config import MatcherName
from mirrorstereo.match.refine_input import network_inputs

PostName = Literal["none", "scanline", "wls", "refine_torch", "refine_onnx", "refine_int8"]
POST_NAMES: tuple[str, ...] = ("none", "scanline", "wls", "refine_torch", "refine_onnx", "refine_int8")
# Which file of the model folder each learned post-processing runs.
REFINE_FILES = {"refine_torch": "refine.pt", "refine_onnx": "refine_dynamic.onnx", "refine_int8": "refine_int8.onnx"}
BUILTIN_DATASETS = ("pairs", "rig", "motorcycle")
THRESHOLDS_PX = (1.0, 2.0, 3.0)
# Bump when a figure's definition changes: stored cells of an older definition are then recomputed.
# 2: rig scenes from make_rig_pair, disparity on trusted truth; 3: objects against the truth traced along
# the rectified rays (eval.objects.true_objects), not the resampled truth; 4: those rays the rig's own (what
# each rectified pixel shows), not the calibrated pinhole's
METRICS_VERSION = 4
OCCLUSION_TOLERANCE_PX = 1.0

KEY_COLUMNS = ("dataset", "matcher", "post", "frames")
METRIC_COLUMNS = (
    "epe_px", "bad1_pct", "bad2_pct", "bad3_pct",
    "epe_valid_px", "bad1_valid_pct", "bad2_valid_pct", "bad3_valid_pct", "density_pct",
    "epe_noc_px", "bad2_noc_pct", "epe_occ_px", "bad2_occ_pct",
    "depth_absrel_pct", "distance_err_pct", "area_err_pct", "volume_err_pct", "objects_found", "objects_true",
    "ms_per_frame",
)
COLUMNS = KEY_COLUMNS + METRIC_COLUMNS
_POOLED = ("distance_err_pct", "area_err_pct", "volume_err_pct")  # medians over all objects of a cell
_SUMMED = ("objects_found", "objects_true")


# ------------------------------------------------------------------------------------------ config schema


@dataclass(frozen=True)
class MatcherEntry:
    """One matcher of the grid; the disparity range comes from each dataset.

    Attributes:
        name: ``sad`` | ``ssd`` | ``sgm`` | ``graphcut``.
        window_size_px, lr_tolerance_px, subpixel, sgm, graphcut: as in :class:`MatcherConfig`.
        max_frames: evaluate at most this many frames of each dataset (None: all); the graph cut takes
            seconds per frame, so a grid may give it fewer (the ``frames`` column says how many).
    """

    name: MatcherName
    window_size_px: int = 5
    lr_tolerance_px: float = 1.0
    subpixel: bool = True
    max_frames: int | None = None
    sgm: SgmConfig = field(default_factory=SgmConfig)
    graphcut: GraphCutConfig = field(default_factory=GraphCutConfig)

    def __post_init__(self) -> None:
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"max_frames: expected an integer >= 1 or null, got {self.max_frames}")
        self.config(max(self.window_size_px, 1) + 1)  # MatcherConfig's own checks, with a placeholder range

    def config(self, max_disparity_px: int) -> MatcherConfig:
        """The :class:`MatcherConfig` for a dataset whose disparities reach ``max_disparity_px`` px."""
        return MatcherConfig(self.name, int(max_disparity_px), 0, self.window_size_px, self.lr_tolerance_px,
                             self.subpixel, self.sgm, self.graphcut)


HELD_OUT_SEED = 2_000_000  # training pairs use seeds from 0, validation from 1 000 000


def _check_held_out(name: str, first_seed: int) -> None:
    if first_seed < HELD_OUT_SEED:
        raise ValueError(f"{name}.first_seed: expected >= {HELD_OUT_SEED}, clear of the training (0...) and "
                         f"validation (1000000...) seeds, got {first_seed}")


@dataclass(frozen=True)
class PairsData:
    """Held-out fast pairs (:func:`mirrorstereo.sim.pairs.make_pair`).

    Attributes:
        count: number of pairs.
        size: (w, h) of each view, px.
        max_disparity_px: the pairs' disparity range, px (also the matchers' range).
        first_seed: seed of the first pair, then consecutive; far from training (0...) and validation
            (1 000 000...) seeds.
    """

    count: int = 4
    size: tuple[int, int] = (160, 120)
    max_disparity_px: int = 32
    first_seed: int = 9_000_000

    def __post_init__(self) -> None:
        if self.count < 1 or min(self.size) < 8 or self.max_disparity_px < 1:
            raise ValueError("pairs: expected count >= 1, size >= 8 x 8 px and max_disparity_px >= 1")
        _check_held_out("pairs", self.first_seed)


@dataclass(frozen=True)
class RigData:
    """Held-out rig pairs (:func:`mirrorstereo.sim.rig_pairs.make_rig_pair`, the generator training mixes
    in), through the rig's calibration from rendered boards (cached: the one training and the demo use).

    Attributes:
        count: number of pairs.
        rig: shipped rig name or rig file.
        first_seed: seed of the first pair, then consecutive; far from the training (0...) and validation
            (1 000 000...) seeds, which rig pairs in training share.
        near_mm: nearest depth searched, mm: sets the matchers' range (:func:`mirrorstereo.recon.max_disparity_px`).
        supersample: rays per pixel per axis of the render (training's pairs: 1).
        photometric: the generator's camera effects drawn per seed (gain, vignetting, blur, noise, per-view
            gain and gamma); False: the ideal frame.
    """

    count: int = 2
    rig: str = "default"
    first_seed: int = 9_100_000
    near_mm: float = 400.0
    supersample: int = 1
    photometric: bool = True

    def __post_init__(self) -> None:
        if self.count < 1 or not 1 <= self.supersample <= 8 or self.near_mm <= 0:
            raise ValueError("rig: expected count >= 1, supersample 1..8, near_mm > 0")
        _check_held_out("rig", self.first_seed)


@dataclass(frozen=True)
class MotorcycleData:
    """Middlebury 2014 Motorcycle from scikit-image (:func:`mirrorstereo.eval.middlebury.load_motorcycle`).

    Attributes:
        factor: shrink factor of the images and disparity (2: 250 x 370 px, disparity up to 30 px).
        max_disparity_px: the matchers' range, px; None: the largest true disparity, rounded up.
    """

    factor: int = 2
    max_disparity_px: int | None = None

    def __post_init__(self) -> None:
        if self.factor < 1:
            raise ValueError(f"motorcycle.factor: expected an integer >= 1, got {self.factor}")


@dataclass(frozen=True)
class FolderData:
    """Rectified pairs in Middlebury layout: ``path`` itself or each of its sub-folders holds ``im0.png``
    (left), ``im1.png`` (right) and the left ground truth ``disp0GT.pfm`` | ``disp0.pfm`` (PFM, inf = none)
    or ``disp0GT.png`` | ``disp0.png`` (16-bit: value / 256; 8-bit: value / ``png_scale``; 0 = none), and
    optionally ``mask0nocc.png`` (255 non-occluded, 128 occluded, as Middlebury v3).

    Attributes:
        name: the dataset's name in the grid and the table.
        path: the folder (relative paths: from the working directory).
        max_disparity_px: the matchers' range, px; None: the largest true disparity, rounded up.
        png_scale: 8-bit PNG ground truth holds disparity times this.
        max_frames: use at most this many pairs (sorted by folder name); None: all.
    """

    name: str
    path: Path
    max_disparity_px: int | None = None
    png_scale: float = 1.0
    max_frames: int | None = None

    def __post_init__(self) -> None:
        if self.name in BUILTIN_DATASETS or not self.name:
            raise ValueError(f"folders: name {self.name!r} is empty or taken by a built-in dataset")
        if self.png_scale <= 0:
            raise ValueError(f"folders.png_scale: expected > 0, got {self.png_scale}")


@dataclass(frozen=True)
class DataConfig:
    """Settings of each dataset; the grid's ``datasets`` says which of them run."""

    pairs: PairsData = field(default_factory=PairsData)
    rig: RigData = field(default_factory=RigData)
    motorcycle: MotorcycleData = field(default_factory=MotorcycleData)
    folders: tuple[FolderData, ...] = ()


@dataclass(frozen=True)
class RefineSettings:
    """The learned post-processing.

    Attributes:
        model_dir: the model folder (``refine.pt``, ``refine_dynamic.onnx``, ``refine_int8.onnx``); a
            relative path is taken from the working directory if it exists there, else from the project root.
        fill: the classical filling that makes the network's initial disparity (as in training).
        threads: CPU threads of torch and onnxruntime.
    """

    model_dir: Path = Path("mirrorstereo/models/default")
    fill: Literal["scanline", "wls"] = "scanline"
    threads: int = 2

    def __post_init__(self) -> None:
        if self.threads < 1:
            raise ValueError(f"refine.threads: expected an integer >= 1, got {self.threads}")

    def resolved_dir(self) -> Path:
        """``model_dir`` as a path that exists if the folder does (see ``model_dir``)."""
        path = Path(self.model_dir)
        if path.is_absolute() or path.exists():
            return path
        return CONFIG_ROOT.parent / path


@dataclass(frozen=True)
class DepthTableSettings:
    """The depth-model table (rig scenes only).

    Attributes:
        matcher: the matcher whose disparity (no post-processing) is converted; its entry in the grid's
            ``matchers`` gives the settings, else the library defaults.
        bins_mm: edges of the true-depth bins, mm (rectified left camera's Z), increasing.
    """

    matcher: MatcherName = "sgm"
    bins_mm: tuple[float, ...] = (600.0, 750.0, 900.0, 1050.0, 1200.0)

    def __post_init__(self) -> None:
        if len(self.bins_mm) < 2 or any(b <= a for a, b in zip(self.bins_mm, self.bins_mm[1:])):
            raise ValueError(f"depth_models.bins_mm: expected >= 2 increasing edges, got {list(self.bins_mm)}")


@dataclass(frozen=True)
class AblationConfig:
    """The schema of ``configs/ablation/*.yaml``.

    Attributes:
        matchers: the grid's matchers, each name at most once.
        post: the grid's post-processings: ``none``, ``scanline`` (:func:`fill_scanline_background`),
            ``wls`` (:func:`fill_wls`), ``refine_torch``, ``refine_onnx``, ``refine_int8`` (RefineNet on the
            ``refine.fill`` result, in torch, in onnxruntime, and its INT8 copy).
        datasets: the grid's datasets: ``pairs``, ``rig``, ``motorcycle`` or the name of one of
            ``data.folders``.
        data: each dataset's settings.
        refine: the learned post-processing's model and settings.
        depth_models: the depth-model table.
        figure_dataset: the dataset of the qualitative grid in ``figure.png`` (its first frame); None: the
            first of ``datasets``.
    """

    matchers: tuple[MatcherEntry, ...]
    post: tuple[PostName, ...]
    datasets: tuple[str, ...]
    data: DataConfig = field(default_factory=DataConfig)
    refine: RefineSettings = field(default_factory=RefineSettings)
    depth_models: DepthTableSettings = field(default_factory=DepthTableSettings)
    figure_dataset: str | None = None

    def __post_init__(self) -> None:
        for name, values in (("matchers", [m.name for m in self.matchers]), ("post", self.post),
                             ("datasets", self.datasets)):
            if not values:
                raise ValueError(f"{name}: expected at least one entry")
            twice = sorted({v for v in values if list(values).count(v) > 1})
            if twice:
                raise ValueError(f"{name}: {', '.join(twice)} listed more than once")
        folders = [f.name for f in self.data.folders]
        if len(set(folders)) != len(folders):
            raise ValueError("data.folders: two folders share one name")
        known = BUILTIN_DATASETS + tuple(folders)
        for name in self.datasets:
            if name not in known:
                raise ValueError(f"datasets: unknown dataset {name!r} (expected one of: {', '.join(known)})")
        if self.figure_dataset is not None and self.figure_dataset not in self.datasets:
            raise ValueError(f"figure_dataset: {self.figure_dataset!r} is not one of the grid's datasets")

    def dataset_settings(self, name: str) -> Any:
        """The settings dataclass of dataset ``name``."""
        if name in BUILTIN_DATASETS:
            return getattr(self.data, name)
        return next(f for f in self.data.folders if f.name == name)


def load_ablation_config(path: str | os.PathLike) -> AblationConfig:
    """Read and validate an ablation YAML file.

    Raises:
        ConfigError: naming the file, the field and the problem (unknown key, wrong type, bad value).
    """
    return from_mapping(AblationConfig, load_yaml(path), str(path))


# ------------------------------------------------------------------------------------------------- data


@dataclass(frozen=True, eq=False)
class RigTruth:
    """What only a rendered rig scene knows about a frame.

    Attributes:
        pair: the :class:`~mirrorstereo.sim.rig_pairs.RigPair` with its full truth (``disparity_px``,
            ``depth_mm``, ``object_id``, ``points_mm``; the frame's ``gt_disparity_px`` keeps only the
            trusted part).
        data_mask: (H, W) bool, where the rectified left view has data.
        true_objects: the measurements of the simulator's truth, by object id.
    """

    pair: Any
    data_mask: np.ndarray
    true_objects: Mapping[int, Any]


@dataclass(frozen=True, eq=False)
class EvalFrame:
    """One rectified pair with ground truth.

    Attributes:
        name: e.g. the seed or the folder.
        left_bgr, right_bgr: (H, W, 3) uint8 BGR, left is the reference.
        gt_disparity_px: (H, W) float32 px in the matcher's convention; NaN or inf where there is none.
        occluded: (H, W) bool, True where the left pixel is hidden in the right view; None: unknown.
        rig: the rig scene's extra truth, or None.
    """

    name: str
    left_bgr: np.ndarray
    right_bgr: np.ndarray
    gt_disparity_px: np.ndarray
    occluded: np.ndarray | None = None
    rig: RigTruth | None = None


@dataclass(frozen=True, eq=False)
class EvalDataset:
    """A dataset of the grid, its frames made on first use.

    Attributes:
        name: the grid's name.
        count: number of frames.
        max_disparity_px: the matchers' search range, px.
        load: frame index -> :class:`EvalFrame` (cached).
        calib, rig: the rig's calibration and spec (rig scenes only).
    """

    name: str
    count: int
    max_disparity_px: int
    load: Callable[[int], EvalFrame]
    calib: Any = None
    rig: Any = None


def occlusion_from_disparity(gt_disparity_px: np.ndarray, tolerance_px: float = OCCLUSION_TOLERANCE_PX,
                             right_valid: np.ndarray | None = None) -> np.ndarray:
    """Left pixels that the right view cannot see, from the left ground truth alone.

    Each left pixel with ground truth is splatted to the right view at ``x - d`` (both neighbouring
    columns, so a slanted surface leaves no gaps) keeping the largest disparity (the nearest surface); a
    pixel is occluded where a surface more than ``tolerance_px`` nearer lands on its match, or its match
    falls outside the right view (or outside ``right_valid``).

    Args:
        gt_disparity_px: (H, W) float px, left reference; NaN/inf: no ground truth (never occluded,
            never occluding).
        tolerance_px: disparity margin, px: neighbours on one slanted surface differ by less.
        right_valid: (H, W) bool, where the right view has data; None: everywhere.

    Returns:
        (H, W) bool.
    """
    d = np.asarray(gt_disparity_px, np.float64)
    height, width = d.shape
    known = np.isfinite(d)
    rows = np.broadcast_to(np.arange(height)[:, None], d.shape)
    x_right = np.arange(width)[None, :] - np.where(known, d, 0.0)
    nearest = np.full(d.shape, -np.inf)
    for column in (np.floor(x_right), np.ceil(x_right)):
        inside = known & (column >= 0) & (column <= width - 1)
        np.maximum.at(nearest, (rows[inside], column[inside].astype(np.int64)), d[inside])
    column = np.clip(np.rint(x_right), 0, width - 1).astype(np.int64)
    outside = (x_right < -0.5) | (x_right > width - 0.5)
    if right_valid is not None:
        outside |= ~np.asarray(right_valid, bool)[rows, column]
    hidden = nearest[rows, column] > d + tolerance_px
    return known & (outside | hidden)


def _max_disparity(gt: Sequence[np.ndarray]) -> int:
    values = [float(np.max(g[np.isfinite(g)])) for g in gt if np.isfinite(g).any()]
    return int(math.ceil(max(values, default=1.0))) + 1


def _pairs_dataset(settings: PairsData) -> EvalDataset:
    from mirrorstereo.sim.pairs import make_pair

    def load(i: int) -> EvalFrame:
        seed = settings.first_seed + i
        pair = make_pair(seed, tuple(settings.size), settings.max_disparity_px)
        return EvalFrame(f"seed {seed}", pair.left_bgr, pair.right_bgr, pair.disparity_px, pair.occluded)

    return EvalDataset("pairs", settings.count, settings.max_disparity_px, functools.lru_cache(maxsize=None)(load))


def _motorcycle_dataset(settings: MotorcycleData) -> EvalDataset:
    from mirrorstereo.eval.middlebury import load_motorcycle

    pair = load_motorcycle(settings.factor)
    frame = EvalFrame(pair.name, pair.left_bgr, pair.right_bgr, pair.gt_disparity_px,
                      occlusion_from_disparity(pair.gt_disparity_px))
    top = settings.max_disparity_px or _max_disparity([pair.gt_disparity_px])
    return EvalDataset("motorcycle", 1, top, lambda i: frame)


_GT_NAMES = ("disp0GT.pfm", "disp0.pfm", "disp0GT.png", "disp0.png")


def read_middlebury_pair(folder: Path, png_scale: float = 1.0) -> EvalFrame:
    """One pair in Middlebury layout (see :class:`FolderData`).

    Raises:
        InputError: a file is missing or unreadable, or the sizes differ.
    """
    left_path, right_path = folder / "im0.png", folder / "im1.png"
    gt_path = next((folder / n for n in _GT_NAMES if (folder / n).is_file()), None)
    for path in (left_path, right_path):
        if not path.is_file():
            raise InputError(f"{path}: left/right image not found (Middlebury layout: im0.png, im1.png)")
    if gt_path is None:
        raise InputError(f"{folder}: no ground truth ({' | '.join(_GT_NAMES)})")
    left, right = read_image(left_path), read_image(right_path)
    if gt_path.suffix == ".pfm":
        gt = read_pfm(gt_path)
    else:
        raw = cv2.imread(str(gt_path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.ndim != 2:
            raise InputError(f"{gt_path}: expected a single-channel PNG disparity")
        scale = 256.0 if raw.dtype == np.uint16 else png_scale  # 16-bit: the project's PNG16 convention
        gt = np.where(raw > 0, raw.astype(np.float32) / np.float32(scale), np.inf).astype(np.float32)
    if left.shape != right.shape or gt.shape != left.shape[:2]:
        raise InputError(f"{folder}: sizes differ: im0 {left.shape[:2]}, im1 {right.shape[:2]}, "
                         f"{gt_path.name} {gt.shape}")
    gt = np.where(np.isfinite(gt) & (gt >= 0), gt, np.inf).astype(np.float32)
    occluded = None
    mask_path = folder / "mask0nocc.png"
    if mask_path.is_file():
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if mask is None or mask.shape != gt.shape:
            raise InputError(f"{mask_path}: expected a {gt.shape[1]}x{gt.shape[0]} grey image")
        occluded = (mask > 0) & (mask < 255)
        gt = np.where(mask > 0, gt, np.inf).astype(np.float32)
    else:
        occluded = occlusion_from_disparity(gt)
    return EvalFrame(folder.name, left, right, gt, occluded)


def _folder_dataset(settings: FolderData) -> EvalDataset:
    root = Path(settings.path)
    if not root.is_dir():
        raise InputError(f"{root}: dataset folder {settings.name!r} not found")
    folders = [root] if (root / "im0.png").is_file() else sorted(
        p for p in root.iterdir() if p.is_dir() and (p / "im0.png").is_file())
    if not folders:
        raise InputError(f"{root}: no pair in Middlebury layout (im0.png, im1.png, disp0GT.pfm)")
    folders = folders[:settings.max_frames] if settings.max_frames else folders
    frames = [read_middlebury_pair(f, settings.png_scale) for f in folders]
    top = settings.max_disparity_px or _max_disparity([f.gt_disparity_px for f in frames])
    return EvalDataset(settings.name, len(frames), top, lambda i: frames[i])


def _rig_dataset(settings: RigData, log: Callable[[str], None]) -> EvalDataset:
    from mirrorstereo.calib.simulated import simulated_calibration
    from mirrorstereo.eval.objects import true_objects
    from mirrorstereo.recon import max_disparity_px
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.rig.spec import load_rig, rig_path
    from mirrorstereo.runtime.remap import RemapRectifier
    from mirrorstereo.segment import view_data_mask
    from mirrorstereo.sim.rig_pairs import make_rig_pair, rig_pair_scene

    # The chain of refine.data's rig pairs: the same cached calibration (simulated_calibration's defaults)
    # and remap rectifier, so these pairs are the training generator's on other seeds.
    rig = load_rig(rig_path(settings.rig))
    sim_calib = simulated_calibration(rig, log=log)
    calib = sim_calib.calib
    maps = rectification_maps(calib)
    rectifier = RemapRectifier(*maps, frame_size=calib.frame_size)
    left_valid = rectifier.valid_masks()[0]

    def load(i: int) -> EvalFrame:
        seed = settings.first_seed + i
        pair = make_rig_pair(seed, rig, calib, rectifier, sim_calib.pose, photometric=settings.photometric,
                             supersample=settings.supersample)
        data = view_data_mask(pair.left_bgr) & left_valid
        gt = np.where(pair.trusted & data, pair.disparity_px, np.nan).astype(np.float32)
        # the true objects traced along the rig's rays of the rectified pixels, volumes against the wall alone
        *_, objects = true_objects(rig, rig_pair_scene(seed, rig), calib, sim_calib.pose, data, left_maps=maps[0])
        return EvalFrame(f"seed {seed}", pair.left_bgr, pair.right_bgr, gt, pair.occluded,
                         RigTruth(pair, data, objects))

    top = max_disparity_px(calib, settings.near_mm)
    return EvalDataset("rig", settings.count, top, functools.lru_cache(maxsize=None)(load), calib, rig)


# ------------------------------------------------------------------------------------------ refinement


@dataclass(frozen=True, eq=False)
class RefineVariant:
    """One way of running RefineNet.

    Attributes:
        name: ``refine_torch`` | ``refine_onnx`` | ``refine_int8``.
        path: the model file.
        input_names: the features the model takes, in its order (:func:`network_inputs` names).
        run: {name: (1, C, H, W) float32} -> (1, 1, H, W) float32 px.
        sha256: the file's hash (part of the cell key: a new model recomputes its cells).
    """

    name: str
    path: Path
    input_names: tuple[str, ...]
    run: Callable[[dict[str, np.ndarray]], np.ndarray]
    sha256: str

    def __call__(self, left_bgr: np.ndarray, right_bgr: np.ndarray, filled: Disparity,
                 measured_valid: np.ndarray) -> Disparity:
        """The refined, dense disparity of a pair from its filled classical disparity."""
        features = network_inputs(left_bgr, right_bgr, filled, measured_valid, names=self.input_names)
        refined = np.asarray(self.run(features), np.float32)[0, 0]
        return Disparity(refined, np.isfinite(refined))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def refine_variants(bundle_dir: str | os.PathLike, names: Sequence[str] = tuple(REFINE_FILES),
                    threads: int = 2) -> dict[str, RefineVariant]:
    """Load the learned post-processings of a model folder.

    ``refine_torch`` loads ``refine.pt`` (:func:`mirrorstereo.refine.export.load_weights`) and feeds the
    net's own ``input_names``; ``refine_onnx`` and ``refine_int8`` run ``refine_dynamic.onnx`` and
    ``refine_int8.onnx`` in onnxruntime and feed the inputs the graph names. Either way the features are
    :func:`~mirrorstereo.match.refine_input.network_inputs` of those names, however many. Both run on
    ``threads`` CPU threads (torch's process-wide count is set to it on the first call), so their times
    compare.

    Args:
        bundle_dir: the model folder.
        names: which variants to load (keys of :data:`REFINE_FILES`).
        threads: CPU threads for torch and onnxruntime.

    Raises:
        InputError: the folder or a needed file is missing or unreadable.
    """
    folder = Path(bundle_dir)
    if not folder.is_dir():
        raise InputError(f"{folder}: model folder not found (needed by {', '.join(names)}; set refine.model_dir)")
    variants = {}
    for name in names:
        path = folder / REFINE_FILES[name]
        if not path.is_file():
            raise InputError(f"{path}: model file not found (needed by {name})")
        variant = _torch_variant(path, threads) if name == "refine_torch" else _onnx_variant(name, path, threads)
        # One call first: torch and onnxruntime set up kernels on their first run, which a frame's
        # timing must not include.
        blank = np.zeros((16, 16, 3), np.uint8)
        variant(blank, blank, Disparity(np.zeros((16, 16), np.float32), np.ones((16, 16), bool)),
                np.ones((16, 16), bool))
        variants[name] = variant
    return variants


def _torch_variant(path: Path, threads: int) -> RefineVariant:
    import torch

    from mirrorstereo.refine.export import load_weights

    net = load_weights(path)
    names = tuple(net.input_names)  # the net's own inputs, in its call order

    def run(features: dict[str, np.ndarray]) -> np.ndarray:
        # The ONNX sessions run on `threads`; torch's pool is process-wide (something else may have set
        # it since), so it is checked on each call. Not put back after: resizing the pool on every frame
        # would land in the frame's time.
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)
        with torch.no_grad():
            return net(*(torch.from_numpy(features[n]) for n in names)).numpy()

    return RefineVariant("refine_torch", path, names, run, _sha256(path))


def _onnx_variant(name: str, path: Path, threads: int) -> RefineVariant:
    from mirrorstereo.runtime.bundle import onnx_session

    sess = onnx_session(path, threads, spin=True)  # InputError naming the file if it does not load
    names = tuple(i.name for i in sess.get_inputs())
    output = sess.get_outputs()[0].name

    def run(features: dict[str, np.ndarray]) -> np.ndarray:
        return sess.run([output], {n: features[n] for n in names})[0]

    return RefineVariant(name, path, names, run, _sha256(path))


# -------------------------------------------------------------------------------------------- scoring


def _nanmean(values: Sequence[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def frame_metrics(result: Disparity, measured_valid: np.ndarray, frame: EvalFrame) -> dict[str, float]:
    """The disparity figures of one post-processed result (see the module docstring for each column).

    Args:
        result: the disparity after post-processing (its ``valid``: pixels that have a value).
        measured_valid: (H, W) bool, the matcher's own valid mask.
        frame: the pair and its ground truth.
    """
    d, gt, valid = result.disparity_px, frame.gt_disparity_px, result.valid
    out = {"epe_px": epe(d, gt, valid), "epe_valid_px": epe(d, gt, measured_valid),
           "density_pct": density(valid, np.isfinite(gt))}
    for t in THRESHOLDS_PX:
        out[f"bad{t:.0f}_pct"] = bad(d, gt, valid, t, holes="error")
        out[f"bad{t:.0f}_valid_pct"] = bad(d, gt, measured_valid, t, holes="skip")
    if frame.occluded is not None:
        for tag, region in (("noc", ~frame.occluded), ("occ", frame.occluded)):
            gt_region = np.where(region, gt, np.nan)  # NaN: not evaluated (metrics' convention)
            out[f"epe_{tag}_px"] = epe(d, gt_region, valid)
            out[f"bad2_{tag}_pct"] = bad(d, gt_region, valid, 2.0, holes="error")
    return out


def rig_metrics(result: Disparity, frame: EvalFrame, calib: Any) -> dict[str, Any]:
    """Depth and per-object figures of one result on a rig scene (pinhole depth, as the library's default).

    Returns:
        ``depth_absrel_pct`` and, per true object, lists of relative errors in % (``distance_err_pct``,
        ``area_err_pct``, ``volume_err_pct``; NaN for an object no segment matched), ``objects_found``,
        ``objects_true``.
    """
    from mirrorstereo.recon import reconstruct_objects
    from mirrorstereo.segment import match_objects

    rig = frame.rig
    truth = rig.pair  # the full truth: depth and objects are not limited to the trusted pixels
    recon = reconstruct_objects(frame.left_bgr, result, calib, rig.data_mask)
    depth = recon.depth_mm
    known = np.isfinite(depth) & np.isfinite(truth.depth_mm) & (truth.depth_mm > 0)
    absrel = float(100 * np.mean(np.abs(depth[known] / truth.depth_mm[known] - 1))) if known.any() else math.nan
    measured = {m.label: m for m in recon.objects}
    score = match_objects(recon.labels, truth.object_id.astype(np.int32))
    errors: dict[str, list[float]] = {k: [] for k in _POOLED}
    found = 0
    for true_id, label in zip(score.truth_ids, score.assignment):
        true, got = rig.true_objects.get(int(true_id)), measured.get(int(label))
        found += got is not None
        for key, attribute in zip(_POOLED, ("distance_mm", "area_mm2", "volume_mm3")):
            ratio = getattr(got, attribute) / getattr(true, attribute) if got is not None and true is not None \
                else math.nan
            errors[key].append(float(100 * abs(ratio - 1)))
    return {"depth_absrel_pct": absrel, **errors, "objects_found": found, "objects_true": len(score.truth_ids)}


def _aggregate(per_frame: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Cell figures: means over frames; per-object errors pooled over frames (median); counts summed."""
    out: dict[str, float] = {}
    for column in METRIC_COLUMNS:
        values = [f[column] for f in per_frame if column in f]
        if not values:
            out[column] = math.nan
        elif column in _POOLED:
            pooled = [v for vs in values for v in vs if math.isfinite(v)]
            out[column] = float(np.median(pooled)) if pooled else math.nan
        elif column in _SUMMED:
            out[column] = float(sum(values))
        else:
            out[column] = _nanmean(values)
    return out


# ------------------------------------------------------------------------------------------------- grid


@dataclass(frozen=True)
class Cell:
    """One (dataset, matcher, post-processing) of the grid."""

    dataset: str
    matcher: MatcherEntry
    post: str

    @property
    def method(self) -> str:
        return f"{self.matcher.name}+{self.post}"


@dataclass(frozen=True, eq=False)
class AblationResult:
    """What :func:`run_ablation` made.

    Attributes:
        columns: :data:`COLUMNS`.
        rows: one dict per cell in grid order (dataset, matcher, post), keyed by ``columns``.
        depth_rows: rows of the depth-model table (empty without rig scenes).
        computed: cells computed by this run; reused: cells loaded from ``DIR/cells``.
        out_dir: where the outputs are.
    """

    columns: tuple[str, ...]
    rows: tuple[dict[str, Any], ...]
    depth_rows: tuple[dict[str, Any], ...]
    computed: int
    reused: int
    out_dir: Path


def _frames(cell: Cell, dataset_count: int) -> int:
    return min(dataset_count, cell.matcher.max_frames or dataset_count)


def cell_key(config: AblationConfig, cell: Cell, model_hash: str | None) -> str:
    """A hash of everything a cell's figures depend on (16 hex digits)."""
    spec = {"dataset": cell.dataset, "data": to_mapping(config.dataset_settings(cell.dataset)),
            "matcher": to_mapping(cell.matcher), "post": cell.post, "model": model_hash,
            "fill": config.refine.fill if cell.post.startswith("refine") else None,
            "metrics": METRICS_VERSION, "version": __version__}
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no NaN; read back as NaN
    if isinstance(value, (list, tuple)):
        return [_json_value(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_value(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def _from_json(value: Any) -> Any:
    if value is None:
        return math.nan
    if isinstance(value, list):
        return [_from_json(v) for v in value]
    if isinstance(value, dict):
        return {k: _from_json(v) for k, v in value.items()}
    return value


def _post_process(post: str, measured: Disparity, left: np.ndarray, right: np.ndarray, fill: str,
                  variants: Mapping[str, RefineVariant]) -> Disparity:
    if post == "none":
        return measured
    if post == "scanline":
        return fill_scanline_background(measured)
    if post == "wls":
        return fill_wls(measured, left)
    filled = fill_scanline_background(measured) if fill == "scanline" else fill_wls(measured, left)
    return variants[post](left, right, filled, measured.valid)


def _compute_cell(cell: Cell, dataset: EvalDataset, measured: Callable[[int], tuple[Disparity, float]],
                  config: AblationConfig, variants: Mapping[str, RefineVariant]) -> tuple[dict, np.ndarray]:
    per_frame = []
    preview = None
    for i in range(_frames(cell, dataset.count)):
        frame = dataset.load(i)
        raw, match_s = measured(i)
        start = time.perf_counter()
        result = _post_process(cell.post, raw, frame.left_bgr, frame.right_bgr, config.refine.fill, variants)
        seconds = match_s + time.perf_counter() - start
        figures = frame_metrics(result, raw.valid, frame)
        if frame.rig is not None:
            figures.update(rig_metrics(result, frame, dataset.calib))
        figures["ms_per_frame"] = 1e3 * seconds
        figures["frame"] = frame.name
        per_frame.append(figures)
        if i == 0:
            preview = np.where(result.valid, result.disparity_px, np.nan).astype(np.float32)
    record = {"dataset": cell.dataset, "matcher": cell.matcher.name, "post": cell.post,
              "frames": len(per_frame), **_aggregate(per_frame), "per_frame": per_frame,
              "matcher_settings": to_mapping(cell.matcher)}
    return record, preview


def _depth_table(config: AblationConfig, dataset: EvalDataset, measured: Callable[[int], tuple[Disparity, float]]
                 ) -> list[dict[str, Any]]:
    """Pinhole vs mirror depth against the simulator's depth, per true-depth bin (median |Z/Z_true - 1|)."""
    from mirrorstereo.recon import depth_from_disparity

    edges = np.asarray(config.depth_models.bins_mm)
    rows = []
    # "ideal": the disparity a perfect matcher would measure (f B / Z_true - offset), so the pinhole row is
    # exact by construction and the mirror row shows the formula's own error; then a real matcher's.
    for source in ("ideal", config.depth_models.matcher):
        for model in ("pinhole", "mirror"):
            errors, depths = [], []
            try:
                for i in range(dataset.count):
                    frame = dataset.load(i)
                    truth = frame.rig.pair  # depth models against the full truth, trusted or not
                    if source == "ideal":
                        d = np.nan_to_num(truth.disparity_px, nan=0.0)
                        valid = np.isfinite(truth.disparity_px)
                    else:
                        result = measured(i)[0]
                        d, valid = result.disparity_px, result.valid & frame.rig.data_mask
                    depth = depth_from_disparity(d, valid, dataset.calib, model, dataset.rig)
                    known = np.isfinite(depth) & np.isfinite(truth.depth_mm) & (truth.depth_mm > 0)
                    errors.append(np.abs(depth[known] / truth.depth_mm[known] - 1))
                    depths.append(truth.depth_mm[known])
            except ConfigError:  # the mirror formula has no depth for a planar rig
                errors, depths = [np.zeros(0)], [np.zeros(0)]
            error, depth = np.concatenate(errors), np.concatenate(depths)
            row: dict[str, Any] = {"disparity": source, "model": model}
            for lo, hi in zip(edges, edges[1:]):
                inside = (depth >= lo) & (depth < hi)
                row[f"{lo:.0f}-{hi:.0f} mm"] = float(100 * np.median(error[inside])) if inside.any() else math.nan
                row[f"{lo:.0f}-{hi:.0f} mm pixels"] = int(inside.sum())
            rows.append(row)
    return rows


def _load_dataset(config: AblationConfig, name: str, log: Callable[[str], None]) -> EvalDataset:
    settings = config.dataset_settings(name)
    if name == "pairs":
        return _pairs_dataset(settings)
    if name == "rig":
        return _rig_dataset(settings, log)
    if name == "motorcycle":
        return _motorcycle_dataset(settings)
    return _folder_dataset(settings)


def run_ablation(config: AblationConfig, out_dir: str | os.PathLike, progress: bool = True,
                 log: Callable[[str], None] | None = None) -> AblationResult:
    """Run (or resume) the grid of ``config`` into ``out_dir``.

    Writes ``results.csv``, ``results.md``, ``depth_models.csv`` (with rig scenes), ``figure.png``,
    ``config.yaml`` (the config as run), ``versions.json`` and ``cells/`` (one stored result per cell).

    Args:
        config: the grid.
        out_dir: the output folder (created); cells stored there by an earlier run are reused.
        progress: show a tqdm bar over the grid's cells.
        log: where status lines go (None: quiet).

    Returns:
        :class:`AblationResult`.

    Raises:
        InputError: the model folder or a model file is missing (checked before any cell runs), a dataset
            folder is missing or unreadable.
    """
    from tqdm import tqdm

    log = log or (lambda message: None)
    out = Path(out_dir)
    cells_dir = out / "cells"
    refine_posts = [p for p in config.post if p in REFINE_FILES]
    variants = refine_variants(config.refine.resolved_dir(), refine_posts, config.refine.threads) if refine_posts \
        else {}
    cells_dir.mkdir(parents=True, exist_ok=True)
    save_yaml(out / "config.yaml", to_mapping(config))
    atomic_write_text(out / "versions.json", json.dumps(_versions(variants), indent=2) + "\n")

    grid = [Cell(d, m, p) for d in config.datasets for m in config.matchers for p in config.post]
    keys = {c: cell_key(config, c, variants[c.post].sha256 if c.post in variants else None) for c in grid}
    datasets: dict[str, EvalDataset] = {}
    measured_cache: dict[tuple[str, str], Callable[[int], tuple[Disparity, float]]] = {}

    def dataset(name: str) -> EvalDataset:
        if name not in datasets:
            datasets[name] = _load_dataset(config, name, log)
        return datasets[name]

    def measured(name: str, entry: MatcherEntry) -> Callable[[int], tuple[Disparity, float]]:
        # The matcher runs once per frame and its result serves every post-processing of the cell row.
        key = (name, entry.name)
        if key not in measured_cache:
            data = dataset(name)
            matcher = entry.config(data.max_disparity_px)

            @functools.lru_cache(maxsize=None)
            def run(i: int) -> tuple[Disparity, float]:
                frame = data.load(i)
                start = time.perf_counter()
                result = match(frame.left_bgr, frame.right_bgr, matcher)
                return result, time.perf_counter() - start

            measured_cache[key] = run
        return measured_cache[key]

    records, computed, reused = [], 0, 0
    bar = tqdm(grid, desc="ablation", unit="cell", disable=not progress)
    for cell in bar:
        bar.set_postfix_str(f"{cell.dataset} {cell.method}", refresh=False)
        record_path = cells_dir / f"{keys[cell]}.json"
        if record_path.is_file():
            records.append(_from_json(json.loads(record_path.read_text())))
            reused += 1
            continue
        record, preview = _compute_cell(cell, dataset(cell.dataset), measured(cell.dataset, cell.matcher), config,
                                        variants)
        with atomic_path(cells_dir / f"{keys[cell]}.npz") as tmp:
            np.savez_compressed(tmp, disparity_px=preview)
        atomic_write_text(record_path, json.dumps(_json_value(record), indent=1) + "\n")  # last: marks it done
        records.append(record)
        computed += 1
    bar.close()

    depth_rows: list[dict[str, Any]] = []
    if "rig" in config.datasets:
        depth_rows = _stored_depth_table(config, cells_dir, lambda: dataset("rig"), measured)
    rows = tuple({c: r.get(c, math.nan) for c in COLUMNS} for r in records)
    _write_csv(out / "results.csv", COLUMNS, rows)
    if depth_rows:
        _write_csv(out / "depth_models.csv", tuple(depth_rows[0]), depth_rows)
    atomic_write_text(out / "results.md", format_markdown(rows, depth_rows, config))
    figure_name = config.figure_dataset or config.datasets[0]
    write_figure(out / "figure.png", rows, dataset(figure_name).load(0),
                 [(c.method, cells_dir / f"{keys[c]}.npz") for c in grid if c.dataset == figure_name])
    log(f"ablation: {computed} cells computed, {reused} reused -> {out}")
    return AblationResult(COLUMNS, rows, tuple(depth_rows), computed, reused, out)


def _stored_depth_table(config: AblationConfig, cells_dir: Path, rig_dataset: Callable[[], EvalDataset],
                        measured: Callable[[str, MatcherEntry], Callable[[int], tuple[Disparity, float]]]
                        ) -> list[dict[str, Any]]:
    entry = next((m for m in config.matchers if m.name == config.depth_models.matcher),
                 MatcherEntry(config.depth_models.matcher))
    spec = {"data": to_mapping(config.data.rig), "matcher": to_mapping(entry),
            "bins": list(config.depth_models.bins_mm), "metrics": METRICS_VERSION, "version": __version__}
    path = cells_dir / f"depth-{hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]}.json"
    if path.is_file():
        return _from_json(json.loads(path.read_text()))
    rows = _depth_table(config, rig_dataset(), measured("rig", entry))
    atomic_write_text(path, json.dumps(_json_value(rows), indent=1) + "\n")
    return rows


# ---------------------------------------------------------------------------------------------- outputs


def _versions(variants: Mapping[str, RefineVariant]) -> dict[str, Any]:
    import importlib.metadata as metadata

    packages = {}
    for name in ("numpy", "opencv-python-headless", "opencv-contrib-python", "opencv-python", "torch",
                 "onnxruntime", "scikit-image", "gco-wrapper", "matplotlib"):
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return {"mirrorstereo": __version__, "python": sys.version.split()[0], "cv2": cv2.__version__,
            "packages": packages, "platform": platform.platform(), "cpu_count": os.cpu_count(),
            "models": {n: {"file": str(v.path), "sha256": v.sha256, "inputs": list(v.input_names)}
                       for n, v in variants.items()}}


def _csv_value(value: Any) -> Any:
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return value


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_csv_value(row.get(c, math.nan)) for c in columns])
    atomic_write_text(path, buffer.getvalue())


def read_results_csv(path: str | os.PathLike) -> list[dict[str, Any]]:
    """``results.csv`` back as rows of floats (empty cells NaN) and strings."""
    rows = []
    with open(path, newline="", encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            rows.append({k: (v if k in ("dataset", "matcher", "post") else (float(v) if v else math.nan))
                         for k, v in row.items()})
    return rows


RIG_NOTE = ("Rig pairs (`make_rig_pair`, held-out seeds): disparity figures (EPE, bad-x, density, noc / occ) on "
            "the **trusted** truth only, where the calibrated pinhole model of the convex views agrees with the "
            "images' own correspondence within 1.5 px (elsewhere, mostly the periphery, f B / Z is not what a "
            "matcher can see); depth abs-rel and the object errors against the full truth.")
_MD_COLUMNS = (("EPE px", "epe_px", 2), ("bad-1 %", "bad1_pct", 1), ("bad-2 %", "bad2_pct", 1),
               ("bad-3 %", "bad3_pct", 1), ("bad-2 valid %", "bad2_valid_pct", 1), ("density %", "density_pct", 1),
               ("EPE noc / occ px", ("epe_noc_px", "epe_occ_px"), 2),
               ("bad-2 noc / occ %", ("bad2_noc_pct", "bad2_occ_pct"), 1),
               ("depth abs-rel %", "depth_absrel_pct", 2),
               ("distance / area / volume err %", ("distance_err_pct", "area_err_pct", "volume_err_pct"), 1),
               ("ms / frame", "ms_per_frame", 0))


def _fmt(value: Any, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def format_markdown(rows: Sequence[Mapping[str, Any]], depth_rows: Sequence[Mapping[str, Any]],
                    config: AblationConfig | None = None) -> str:
    """``results.md``: one Markdown table per dataset (columns that the dataset cannot fill are left out),
    then the depth-model table."""
    lines = ["# Ablation", "",
             "bad-x and EPE over all pixels with ground truth (holes count as errors in bad-x; EPE over pixels "
             "with a value); *valid*: on the matcher's own valid pixels; noc / occ: non-occluded / occluded "
             "pixels; time: matcher + post-processing per frame. Means over frames; object errors: median over "
             "objects.", ""]
    for name in dict.fromkeys(r["dataset"] for r in rows):
        subset = [r for r in rows if r["dataset"] == name]
        columns = [c for c in _MD_COLUMNS if any(
            math.isfinite(r[k]) for r in subset for k in ((c[1],) if isinstance(c[1], str) else c[1]))]
        most = max(int(r["frames"]) for r in subset)
        fewer = sorted({f"{r['matcher']} {int(r['frames'])}" for r in subset if int(r["frames"]) < most})
        lines += [f"## {name} ({most} frames" + (f"; fewer for {', '.join(fewer)}" if fewer else "") + ")", ""]
        if name == "rig":
            lines += [RIG_NOTE, ""]
        lines += ["| matcher | post | " + " | ".join(c[0] for c in columns) + " |",
                  "|---|---|" + "---|" * len(columns)]
        for r in subset:
            cells = []
            for _, keys, digits in columns:
                keys = (keys,) if isinstance(keys, str) else keys
                cells.append(" / ".join(_fmt(r[k], digits) for k in keys))
            lines.append(f"| {r['matcher']} | {r['post']} | " + " | ".join(cells) + " |")
        lines.append("")
    if depth_rows:
        bins = [k for k in depth_rows[0] if k.endswith(" mm")]
        lines += ["## Depth model against the simulator (median |Z / Z_true - 1| %, by true depth)", "",
                  "*ideal*: the disparity a perfect matcher measures (the pinhole row is exact by construction, "
                  "the mirror row is the formula's own error); then the named matcher's valid pixels.", "",
                  "| disparity | model | " + " | ".join(bins) + " |", "|---|---|" + "---|" * len(bins)]
        for r in depth_rows:
            lines.append(f"| {r['disparity']} | {r['model']} | " + " | ".join(_fmt(r[b], 2) for b in bins) + " |")
        lines.append("")
    return "\n".join(lines)


def write_figure(path: Path, rows: Sequence[Mapping[str, Any]], frame: EvalFrame,
                 previews: Sequence[tuple[str, Path]]) -> None:
    """``figure.png``: bars of bad-2 and EPE per method and dataset, and a qualitative grid of one frame
    (image, ground truth, each method's disparity and its error map |d - gt|, 0-4 px; black: no value)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(dict.fromkeys(f"{r['matcher']}+{r['post']}" for r in rows))
    names = list(dict.fromkeys(r["dataset"] for r in rows))
    columns = max(2, min(6, len(previews)))
    grid_rows = 1 + 2 * math.ceil(len(previews) / columns)
    aspect = frame.left_bgr.shape[0] / frame.left_bgr.shape[1]
    width_in = max(10.0, 0.3 * len(methods) * len(names) + 3)
    panel_in = width_in / columns * aspect + 0.25
    bars_in = 4.0
    height_in = bars_in + panel_in * grid_rows
    fig = plt.figure(figsize=(width_in, height_in))
    # Fixed margins (constrained layout took longer than the whole quick grid for ~50 panels).
    bars = fig.add_gridspec(1, 2, left=0.06, right=0.98, top=1 - 0.2 / height_in,
                            bottom=1 - (bars_in - 0.2) / height_in + 1.5 / height_in, wspace=0.15)
    width = 0.8 / max(len(names), 1)
    for k, (column, label) in enumerate((("bad2_pct", "bad-2 % (all pixels)"), ("epe_px", "EPE px"))):
        ax = fig.add_subplot(bars[0, k])
        for j, name in enumerate(names):
            by_method = {f"{r['matcher']}+{r['post']}": r[column] for r in rows if r["dataset"] == name}
            values = [by_method.get(m, math.nan) for m in methods]
            ax.bar(np.arange(len(methods)) + (j - (len(names) - 1) / 2) * width, values, width, label=name)
        ax.set_xticks(np.arange(len(methods)), methods, rotation=70, fontsize=7)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        if k == 0:
            ax.legend(fontsize=8)
    panels = fig.add_gridspec(grid_rows, columns, left=0.01, right=0.99, top=1 - bars_in / height_in,
                              bottom=0.01, hspace=0.25, wspace=0.04)
    turbo = matplotlib.colormaps["turbo"].with_extremes(bad="black")
    magma = matplotlib.colormaps["magma"].with_extremes(bad="black")
    gt = np.where(np.isfinite(frame.gt_disparity_px), frame.gt_disparity_px, np.nan)
    lo, hi = (np.nanpercentile(gt, 1), np.nanpercentile(gt, 99)) if np.isfinite(gt).any() else (0.0, 1.0)

    def show(row: int, col: int, image: np.ndarray, title: str, **kwargs: Any) -> None:
        ax = fig.add_subplot(panels[row, col])
        ax.imshow(image, interpolation="nearest", **kwargs)
        ax.set_title(title, fontsize=7, pad=2)
        ax.set_axis_off()

    show(0, 0, frame.left_bgr[:, :, ::-1], f"left ({frame.name})")
    show(0, 1, gt, "ground truth" if frame.rig is None else "trusted truth", cmap=turbo, vmin=lo, vmax=hi)
    for n, (method, npz) in enumerate(previews):
        if not npz.is_file():
            continue
        disparity = np.load(npz)["disparity_px"]
        row, col = 1 + 2 * (n // columns), n % columns
        show(row, col, disparity, method, cmap=turbo, vmin=lo, vmax=hi)
        show(row + 1, col, np.abs(disparity - gt), "|error| 0-4 px", cmap=magma, vmin=0.0, vmax=4.0)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=72)
    plt.close(fig)
