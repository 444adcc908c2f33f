"""Disparity metrics: one function each, used by training validation, the ablation, benchmarks and tests.

Conventions:

* Arrays are (H, W) (or any one shape shared by all arguments, e.g. (B, 1, H, W)); numpy arrays or CPU
  torch tensors.
* ``gt`` is float disparity in px; NaN or +-inf means "no ground truth" and the pixel is never
  evaluated. To evaluate a region only (e.g. non-occluded pixels), set ``gt`` to NaN outside it.
* ``mask`` is the estimate's (H, W) bool valid mask (``Disparity.valid``); None means the estimate is
  dense (every pixel has a value).
* Holes (pixels with ground truth but ``mask`` False) count as **errors** in :func:`bad` by default
  (``holes="error"``): a sparse result cannot look better by leaving hard pixels out. ``holes="skip"``
  evaluates valid pixels only; report it next to :func:`density`. :func:`epe` always averages over
  valid pixels only, since a hole has no error size; fill the holes first (as Middlebury's SDK does)
  to get a whole-image EPE.
* Percentages are in [0, 100]; a metric with no pixel to evaluate is NaN.

Example:
    >>> import numpy as np
    >>> gt = np.array([[1.0, 2.0, 3.0, np.inf]])
    >>> est = np.array([[1.5, 4.5, 0.0, 9.0]], np.float32)
    >>> valid = np.array([[True, True, False, True]])
    >>> bad(est, gt, valid, 2.0)  # 3 pixels with gt: 4.5 is off by 2.5, the hole counts too
    66.66666666666667
    >>> bad(est, gt, valid, 2.0, holes="skip")  # of the 2 valid pixels with gt, 1 is off by > 2
    50.0
    >>> epe(est, gt, valid), density(valid, np.isfinite(gt))
    (1.5, 66.66666666666667)
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from mirrorstereo.check import ShapeError, ValueRangeError


def _as_numpy(array: Any) -> np.ndarray:
    # Training validation passes torch tensors; metrics never need gradients.
    return array.detach().cpu().numpy() if hasattr(array, "detach") else np.asarray(array)


def _prepare(disparity: np.ndarray, gt: np.ndarray, mask: np.ndarray | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors |d - gt| (float64), the has-gt mask and the valid mask, all of the disparity's shape."""
    disparity = _as_numpy(disparity)
    gt = _as_numpy(gt)
    if gt.shape != disparity.shape:
        raise ShapeError(f"gt: expected shape {disparity.shape} like the disparity, got {gt.shape}")
    if mask is None:
        valid = np.ones(disparity.shape, bool)
    else:
        valid = _as_numpy(mask).astype(bool)
        if valid.shape != disparity.shape:
            raise ShapeError(f"mask: expected shape {disparity.shape} like the disparity, got {valid.shape}")
    has_gt = np.isfinite(gt)
    with np.errstate(invalid="ignore"):  # inf - inf where there is no gt; masked out below
        error = np.abs(disparity.astype(np.float64) - gt.astype(np.float64))
    # A non-finite estimate at a "valid" pixel is an error of unknown size: count it as wrong, not skip it.
    error = np.where(np.isfinite(error) | ~has_gt, error, np.inf)
    return error, has_gt, valid


def bad(disparity: np.ndarray, gt: np.ndarray, mask: np.ndarray | None, px: float,
        holes: Literal["error", "skip"] = "error") -> float:
    """Percentage of pixels whose disparity error exceeds ``px`` (Middlebury's bad-px).

    Args:
        disparity: (H, W) float estimate, px.
        gt: (H, W) float ground truth, px; NaN/inf: no ground truth.
        mask: (H, W) bool valid mask of the estimate, or None for a dense estimate.
        px: threshold, px (> 0); an error equal to it is not bad.
        holes: ``error``: the denominator is every pixel with gt and holes count as bad;
            ``skip``: only pixels that are valid and have gt are evaluated.

    Returns:
        percent in [0, 100], NaN when no pixel is evaluated.
    """
    if not px > 0:
        raise ValueRangeError(f"px: expected a threshold > 0, got {px}")
    if holes not in ("error", "skip"):
        raise ValueRangeError(f"holes: expected 'error' or 'skip', got {holes!r}")
    error, has_gt, valid = _prepare(disparity, gt, mask)
    evaluated = has_gt if holes == "error" else has_gt & valid
    total = np.count_nonzero(evaluated)
    if total == 0:
        return float("nan")
    wrong = evaluated & (~valid | (error > px))
    return float(100.0 * np.count_nonzero(wrong) / total)


def epe(disparity: np.ndarray, gt: np.ndarray, mask: np.ndarray | None) -> float:
    """End-point error: mean ``|disparity - gt|`` in px over valid pixels that have ground truth.

    Args:
        disparity: (H, W) float estimate, px.
        gt: (H, W) float ground truth, px; NaN/inf: no ground truth.
        mask: (H, W) bool valid mask, or None for a dense estimate.

    Returns:
        px, NaN when no pixel is evaluated (inf if a valid estimate is NaN/inf).
    """
    error, has_gt, valid = _prepare(disparity, gt, mask)
    evaluated = has_gt & valid
    if not np.any(evaluated):
        return float("nan")
    return float(np.mean(error[evaluated]))


def density(valid: np.ndarray, gt_mask: np.ndarray | None = None) -> float:
    """Percentage of pixels with ground truth that have a valid estimate.

    Args:
        valid: (H, W) bool valid mask of the estimate.
        gt_mask: (H, W) bool, True where ground truth exists (``np.isfinite(gt)``); None: every pixel.

    Returns:
        percent in [0, 100], NaN when ``gt_mask`` is empty.
    """
    valid = _as_numpy(valid).astype(bool)
    region = np.ones(valid.shape, bool) if gt_mask is None else _as_numpy(gt_mask).astype(bool)
    if region.shape != valid.shape:
        raise ShapeError(f"gt_mask: expected shape {valid.shape} like valid, got {region.shape}")
    total = np.count_nonzero(region)
    if total == 0:
        return float("nan")
    return float(100.0 * np.count_nonzero(valid & region) / total)
