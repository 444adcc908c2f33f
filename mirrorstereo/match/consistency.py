"""Left-right consistency check, shared by every matcher.

A left pixel whose match in the right view does not point back to it (within a tolerance) is either
occluded in the right view or mismatched; either way its disparity cannot be trusted.

Example:
    >>> import numpy as np
    >>> left = np.array([[np.nan, 1, 1, 2]], np.float32)  # NaN: no estimate
    >>> right = np.array([[1, 1, 3, 3]], np.float32)  # right pixel x matches left pixel x + d
    >>> left_right_check(left, right, tol_px=0.5)  # left x=3 points at right x=1, which says 1, not 2
    array([[False,  True,  True, False]])
"""

from __future__ import annotations

import numpy as np

from mirrorstereo.check import ShapeError, ValueRangeError, check_shape


def left_right_check(disparity_left_px: np.ndarray, disparity_right_px: np.ndarray,
                     tol_px: float) -> np.ndarray:
    """Mark left pixels whose disparity agrees with the right view's disparity at their match.

    Args:
        disparity_left_px: (H, W) float, px, left view as reference (left x matches right x - d);
            NaN or inf where there is no estimate.
        disparity_right_px: (H, W) float, px, right view as reference (right x matches left x + d), also
            positive; NaN or inf where there is no estimate.
        tol_px: largest allowed ``|d_left(x) - d_right(round(x - d_left(x)))|``, px, >= 0.

    Returns:
        (H, W) bool, True where the left estimate exists, its match lies inside the right image, the right
        view has an estimate there and the two agree within ``tol_px``.
    """
    check_shape(disparity_left_px, ("H", "W"), "disparity_left_px")
    if disparity_right_px.shape != disparity_left_px.shape:
        raise ShapeError(f"disparity_right_px: expected shape {disparity_left_px.shape} like the left map, "
                         f"got {disparity_right_px.shape}")
    if not tol_px >= 0:  # also rejects NaN
        raise ValueRangeError(f"tol_px: expected a number >= 0, got {tol_px}")
    height, width = disparity_left_px.shape
    left = np.asarray(disparity_left_px, dtype=np.float64)
    has_left = np.isfinite(left)
    columns = np.arange(width)[None, :]
    match_x = np.rint(columns - np.where(has_left, left, 0.0)).astype(np.int64)
    inside = has_left & (match_x >= 0) & (match_x < width)
    rows = np.arange(height)[:, None]
    right_at_match = np.asarray(disparity_right_px, dtype=np.float64)[rows, np.clip(match_x, 0, width - 1)]
    with np.errstate(invalid="ignore"):  # NaN - NaN where neither view has an estimate
        agree = np.abs(left - right_at_match) <= tol_px
    return inside & agree
