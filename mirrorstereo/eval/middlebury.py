"""Real-data benchmark of the classical matchers on Middlebury 2014 "Motorcycle" (ships with scikit-image).

``skimage.data.stereo_motorcycle()`` is already a quarter of Middlebury's full resolution (500 x 741,
disparity 7-60 px, +inf where there is no ground truth; its docstring says NaN, the file holds inf).
:func:`load_motorcycle` shrinks it further by ``factor`` (default 2: 250 x 370, disparity 3.6-30 px).

Reproduce the table (about 6 s on 2 cores, the graph cut being most of it; the images ship inside
scikit-image, nothing is downloaded)::

    python -m mirrorstereo.eval.middlebury

Columns: EPE, bad-1 and bad-2 over valid pixels with ground truth (``holes="skip"``), bad-2 all with
holes counted as errors (``holes="error"``), density of valid pixels among those with ground truth, and
the matcher's wall time.

Example:
    >>> rows = [BenchmarkRow("sad", 1.0, 20.0, 10.0, 9.0, 80.0, 0.1)]
    >>> print(format_table(rows))  # doctest: +NORMALIZE_WHITESPACE
    | matcher | EPE px | bad-1 % | bad-2 % | bad-2 all % | density % | time s |
    |---|---|---|---|---|---|---|
    | sad | 1.00 | 20.0 | 10.0 | 9.0 | 80.0 | 0.10 |
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from mirrorstereo.check import ValueRangeError
from mirrorstereo.eval.metrics import bad, density, epe
from mirrorstereo.match import (Disparity, GraphCutConfig, MatcherConfig, SgmConfig, from_fixed_point,
                                match)


@dataclass(frozen=True, eq=False)
class StereoPair:
    """A rectified pair with ground truth.

    Attributes:
        left_bgr, right_bgr: (H, W, 3) uint8 BGR, left is the reference.
        gt_disparity_px: (H, W) float32 px, +inf where there is no ground truth.
        name: what it is, for tables.
    """

    left_bgr: np.ndarray
    right_bgr: np.ndarray
    gt_disparity_px: np.ndarray
    name: str


def downsample_disparity(disparity_px: np.ndarray, factor: int) -> np.ndarray:
    """Shrink a ground-truth disparity map by an integer factor.

    Each output pixel is the mean of its ``factor x factor`` block divided by ``factor`` (disparity
    scales with image width), matching the block average that INTER_AREA makes of the images; a block
    with any pixel lacking ground truth has none (+inf), rather than a value biased toward its known part.

    Args:
        disparity_px: (H, W) float px, non-finite where unknown.
        factor: integer >= 1; H and W are cropped to multiples of it.

    Returns:
        (H // factor, W // factor) float32 px, +inf where unknown.

    Example:
        >>> downsample_disparity(np.array([[4.0, 6.0, 8.0, np.inf], [4.0, 6.0, 8.0, 8.0]]), 2)
        array([[2.5, inf]], dtype=float32)
    """
    if isinstance(factor, bool) or not isinstance(factor, int) or factor < 1:
        raise ValueRangeError(f"factor: expected an integer >= 1, got {factor!r}")
    height, width = (s // factor for s in disparity_px.shape)
    blocks = np.asarray(disparity_px[:height * factor, :width * factor], np.float64)
    blocks = blocks.reshape(height, factor, width, factor)
    known = np.isfinite(blocks).all(axis=(1, 3))
    with np.errstate(invalid="ignore"):  # inf - inf inside unknown blocks; they are replaced below
        mean = blocks.mean(axis=(1, 3)) / factor
    return np.where(known, mean, np.inf).astype(np.float32)


def load_motorcycle(factor: int = 2) -> StereoPair:
    """Middlebury 2014 Motorcycle from scikit-image, shrunk by ``factor`` (images INTER_AREA, disparity by
    :func:`downsample_disparity`).

    Returns:
        :class:`StereoPair` of (500 // factor, 741 // factor) images.
    """
    from skimage.data import stereo_motorcycle  # eval-only dependency

    left_rgb, right_rgb, gt = stereo_motorcycle()
    height, width = (s // factor for s in gt.shape)
    views = []
    for rgb in (left_rgb, right_rgb):
        bgr = cv2.cvtColor(rgb[:height * factor, :width * factor], cv2.COLOR_RGB2BGR)
        views.append(cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA) if factor > 1 else bgr)
    return StereoPair(views[0], views[1], downsample_disparity(gt, factor),
                      f"Middlebury 2014 Motorcycle, skimage 1/{factor}")


@dataclass(frozen=True)
class BenchmarkRow:
    """One matcher's figures on one pair.

    Attributes:
        name: the matcher (``MatcherConfig.name``, or ``sgbm-reference``).
        epe_px: end-point error over valid pixels with ground truth, px.
        bad1_percent, bad2_percent: error > 1 / > 2 px among valid pixels with ground truth, %.
        bad2_all_percent: error > 2 px among all pixels with ground truth, holes counted as errors, %.
        density_percent: valid pixels among those with ground truth, %.
        seconds: wall time of the matcher alone, s.
    """

    name: str
    epe_px: float
    bad1_percent: float
    bad2_percent: float
    bad2_all_percent: float
    density_percent: float
    seconds: float


def evaluate(name: str, disparity: Disparity, gt_disparity_px: np.ndarray, seconds: float) -> BenchmarkRow:
    """Score one result with the project's metrics (:mod:`mirrorstereo.eval.metrics`)."""
    d, valid, gt = disparity.disparity_px, disparity.valid, gt_disparity_px
    return BenchmarkRow(name, epe(d, gt, valid), bad(d, gt, valid, 1.0, holes="skip"),
                        bad(d, gt, valid, 2.0, holes="skip"), bad(d, gt, valid, 2.0, holes="error"),
                        density(valid, np.isfinite(gt)), seconds)


def sgbm_reference(left_bgr: np.ndarray, right_bgr: np.ndarray, max_disparity_px: int) -> Disparity:
    """Plain cv2.StereoSGBM with the settings most OpenCV examples use, as a yardstick for ``sgm``.

    blockSize 5, P1 = 8 * 3 * 5**2, P2 = 32 * 3 * 5**2, disp12MaxDiff 1 (its own left-right check),
    uniquenessRatio 10, speckleWindowSize 100, speckleRange 32, preFilterCap 63, mode SGBM, minDisparity 0.
    """
    block = 5
    sgbm = cv2.StereoSGBM.create(minDisparity=0, numDisparities=16 * int(np.ceil((max_disparity_px + 1) / 16)),
                                 blockSize=block, P1=8 * 3 * block ** 2, P2=32 * 3 * block ** 2,
                                 disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100, speckleRange=32,
                                 preFilterCap=63, mode=cv2.STEREO_SGBM_MODE_SGBM)
    disparity_px, has_value = from_fixed_point(sgbm.compute(left_bgr, right_bgr), min_disparity_px=0)
    return Disparity(np.where(has_value, disparity_px, 0.0).astype(np.float32), has_value)


def default_configs(max_disparity_px: int = 31) -> list[MatcherConfig]:
    """The settings of the benchmark table, one per matcher: library defaults except the window (chosen
    per matcher on this pair at factor 2: 9 px for the window matchers, 3 px for SGBM and graph cut)."""
    return [
        MatcherConfig("sad", max_disparity_px, window_size_px=9),
        MatcherConfig("ssd", max_disparity_px, window_size_px=9),
        MatcherConfig("sgm", max_disparity_px, window_size_px=3, sgm=SgmConfig()),
        MatcherConfig("graphcut", max_disparity_px, window_size_px=3, graphcut=GraphCutConfig()),
    ]


def benchmark_matchers(configs: Sequence[MatcherConfig], pair: StereoPair | None = None, *,
                       reference: bool = True, progress: bool = True) -> list[BenchmarkRow]:
    """Run each matcher on ``pair`` and score it.

    Args:
        configs: the matchers to run, in order.
        pair: the data; None: :func:`load_motorcycle` at factor 2.
        reference: append a ``sgbm-reference`` row (:func:`sgbm_reference`, range of the first config).
        progress: show a tqdm bar.

    Returns:
        one :class:`BenchmarkRow` per config, then the reference row.
    """
    from tqdm import tqdm

    pair = load_motorcycle() if pair is None else pair
    left, right = pair.left_bgr, pair.right_bgr
    jobs: list[tuple[str, Callable[[], Disparity]]] = [
        (config.name, functools.partial(match, left, right, config)) for config in configs]
    if reference and configs:
        jobs.append(("sgbm-reference",
                     functools.partial(sgbm_reference, left, right, configs[0].max_disparity_px)))
    rows = []
    for name, run in tqdm(jobs, desc="matchers", disable=not progress):
        start = time.perf_counter()
        result = run()
        rows.append(evaluate(name, result, pair.gt_disparity_px, time.perf_counter() - start))
    return rows


def format_table(rows: Sequence[BenchmarkRow]) -> str:
    """A Markdown table of benchmark rows."""
    lines = ["| matcher | EPE px | bad-1 % | bad-2 % | bad-2 all % | density % | time s |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r.name} | {r.epe_px:.2f} | {r.bad1_percent:.1f} | {r.bad2_percent:.1f} | "
              f"{r.bad2_all_percent:.1f} | {r.density_percent:.1f} | {r.seconds:.2f} |" for r in rows]
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_table(benchmark_matchers(default_configs())))
