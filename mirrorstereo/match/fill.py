"""Classical hole filling of invalid (occluded or mismatched) pixels.

* :func:`fill_scanline_background`: along each row, a hole takes the smaller (farther) of its nearest
  valid neighbours' disparities. Holes left by the left-right check are mostly occlusions, and a pixel
  occluded in the right view lies on the background, i.e. on the smaller disparity.
* :func:`fill_wls`: the scanline seed smoothed by OpenCV's edge-aware weighted-least-squares filter,
  guided by the left image.

Both return a new :class:`Disparity` whose ``valid`` marks every pixel that now has a value (measured or
filled); keep the input to know which were measured.

Example:
    >>> import numpy as np
    >>> d = Disparity(np.array([[9, 0, 0, 4, 0]], np.float32), np.array([[1, 0, 0, 1, 0]], bool))
    >>> fill_scanline_background(d).disparity_px
    array([[9., 4., 4., 4., 4.]], dtype=float32)
"""

from __future__ import annotations

import cv2
import numpy as np

from mirrorstereo.check import ValueRangeError, check_shape
from mirrorstereo.match.disparity import Disparity
from mirrorstereo.match.semiglobal import from_fixed_point, to_fixed_point


def row_neighbours(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column of each pixel's nearest valid pixel on its row, to the left and to the right (itself if valid).

    Args:
        valid: (H, W) bool.

    Returns:
        (left, right): (H, W) int32 columns; -1 / W where the row has no valid pixel on that side.

    Example:
        >>> [c.tolist() for c in row_neighbours(np.array([[False, True, False, False, True, False]]))]
        [[[-1, 1, 1, 1, 4, 4]], [[1, 1, 4, 4, 4, 6]]]
    """
    check_shape(valid, ("H", "W"), "valid")
    width = valid.shape[1]
    columns = np.arange(width, dtype=np.int32)
    # running max / min of "own column if valid"
    left = np.maximum.accumulate(np.where(valid, columns, np.int32(-1)), axis=1)
    right = np.minimum.accumulate(np.where(valid, columns, np.int32(width))[:, ::-1], axis=1)[:, ::-1]
    return left, right


def row_values(values: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """``values[row, columns[row, x]]`` for (H, W) arrays, columns clipped into the row (a flat gather)."""
    height, width = values.shape
    offset = (np.arange(height, dtype=np.int32) * np.int32(width))[:, None]
    return np.ascontiguousarray(values).ravel()[offset + np.clip(columns, 0, width - 1)]


def fill_scanline_background(disparity: Disparity) -> Disparity:
    """Fill each invalid pixel with the smaller of its nearest valid left and right neighbours on its row.

    A hole with a valid neighbour on one side only takes that one; a row without any valid pixel stays
    invalid (and keeps its values).

    Args:
        disparity: the map to fill; ``disparity_px`` (H, W) float32 px, ``valid`` (H, W) bool.

    Returns:
        :class:`Disparity` with the holes filled, ``valid`` True wherever a value exists now, ``cost``
        dropped (a filled pixel has no matching cost).
    """
    values = disparity.disparity_px
    valid = disparity.valid
    width = values.shape[1]
    left_column, right_column = row_neighbours(valid)
    from_left = np.where(left_column >= 0, row_values(values, left_column), np.inf)
    from_right = np.where(right_column < width, row_values(values, right_column), np.inf)
    background = np.minimum(from_left, from_right)
    fillable = ~valid & np.isfinite(background)
    filled = np.where(fillable, background, values).astype(np.float32)
    return Disparity(filled, valid | fillable)


def fill_wls(disparity: Disparity, left_bgr: np.ndarray, *, smoothness: float = 2000.0,
             sigma_color: float = 1.0, keep_measured: bool = True) -> Disparity:
    """Fill holes with cv2.ximgproc's weighted-least-squares disparity filter guided by the left image.

    The holes are first seeded by :func:`fill_scanline_background`, then the whole map goes through
    ``DisparityWLSFilter`` (``createDisparityWLSFilterGeneric(False)``: the fast global smoother of
    Min et al., TIP 2014), which smooths the seeds along the image and stops at colour edges. The
    filter's own confidence mode is not used: it needs the right view's disparity in OpenCV's negative
    fixed-point convention, and a confidence-normalised smoother (the valid mask as confidence) filled
    occlusions worse than the background seed on Middlebury Motorcycle (bad-2 8.3 % vs 6.5 % for
    ``sgm``), because it averages foreground into occluded background.

    Args:
        disparity: the map to fill, left view reference.
        left_bgr: (H, W, 3) uint8 BGR left view (the guide).
        smoothness: the filter's lambda (OpenCV's default 8000 blurred more than it helped on
            Motorcycle); larger spreads values farther.
        sigma_color: the filter's colour sensitivity (OpenCV's default 1.5); smaller stops more at edges.
        keep_measured: True: only holes take the filtered value, measured pixels keep theirs (hole
            filling); False: return the filtered map everywhere (OpenCV's post-filter use).

    Returns:
        :class:`Disparity` with holes filled, ``valid`` as after the scanline seed (a row with no valid
        pixel at all stays invalid), ``cost`` dropped.
    """
    check_shape(left_bgr, disparity.shape + (3,), "left_bgr")
    if not smoothness > 0 or not sigma_color > 0:
        raise ValueRangeError(f"fill_wls: expected smoothness > 0 and sigma_color > 0, "
                              f"got {smoothness} and {sigma_color}")
    seeded = fill_scanline_background(disparity)
    wls = cv2.ximgproc.createDisparityWLSFilterGeneric(False)
    wls.setLambda(smoothness)
    wls.setSigmaColor(sigma_color)
    seed = np.where(seeded.valid, seeded.disparity_px, 0.0)
    raw = wls.filter(to_fixed_point(seed), np.ascontiguousarray(left_bgr))  # OpenCV takes px * 16 here
    filtered, _ = from_fixed_point(raw, min_disparity_px=0)
    filtered = np.nan_to_num(filtered, nan=0.0)  # a negative output (never seen) would be NaN
    keep = disparity.valid if keep_measured else ~seeded.valid
    result = np.where(keep, disparity.disparity_px, filtered).astype(np.float32)
    return Disparity(result, seeded.valid)


FILLS = ("scanline", "wls", "none")


def fill_holes(disparity: Disparity, left_bgr: np.ndarray, method: str = "scanline") -> Disparity:
    """Fill ``disparity``'s holes by ``method`` (one of :data:`FILLS`; ``none`` returns it as it is).

    The one place a fill is chosen by name: the refinement's training data and the edge runtime both use
    it, so a model always sees the fill it was trained on.

    Raises:
        ConfigError: an unknown ``method``.
    """
    from mirrorstereo.check import ConfigError

    if method == "scanline":
        return fill_scanline_background(disparity)
    if method == "wls":
        return fill_wls(disparity, left_bgr)
    if method == "none":
        return disparity
    raise ConfigError(f"fill: expected one of {list(FILLS)}, got {method!r}")
