"""Pixel-locking correction: sub-pixel disparities pulled toward whole pixels, pushed back.

A matcher that interpolates its sub-pixel estimate from the costs at whole disparities (a parabola through
three costs, as StereoSGBM and the window matchers do) pulls it toward the nearest whole pixel: on a slanted
surface the error is a periodic function of the fraction, which shows in a depth map as bands across the
surface and, once a surface is triangulated, as area (the bands' steps). On the rendered rig frames (seeds
0-9 and 100-129, the default bundle's SGBM, pixels more than 5 px inside an object or the wall) the mean
error was -0.07 to -0.10 px at fractions 0.06-0.44 and +0.04 to +0.09 px at 0.56-0.94, and a whole pixel
held 19 % of the estimates where an even spread would give 6 %.

The correction is histogram equalisation of the fractions (the peak-locking correction of particle image
velocimetry): over a frame with many surfaces and slopes the true fractions are evenly spread, so each
measured fraction is replaced by its mid-rank among all the frame's fractions. It needs no ground truth
and no model of the matcher, only that assumption: a frame filled by one surface facing the camera (all
true fractions alike) would be moved, which is why a histogram dominated by one bin is left as it is.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> true = rng.uniform(10, 20, (64, 64))
    >>> frac = true - np.floor(true + 0.5)                     # in [-0.5, 0.5)
    >>> locked = np.floor(true + 0.5) + 0.5 * frac + 2 * frac ** 3   # pulled toward whole pixels
    >>> fixed = correct_pixel_locking(Disparity(locked.astype(np.float32), np.ones((64, 64), bool)))
    >>> bool(np.abs(fixed.disparity_px - true).mean() < 0.3 * np.abs(locked - true).mean())
    True
"""

from __future__ import annotations

import numpy as np

from mirrorstereo.match.disparity import Disparity

LOCKING_BINS = 64  # histogram bins per pixel: finer than SGBM's 1/16 px, so its values never share a bin
MIN_PIXELS = 1000  # fewer valid pixels: no histogram worth equalising
MAX_BIN_SHARE = 0.5  # one bin holding more: one surface's fraction, not locking


def correct_pixel_locking(disparity: Disparity, bins: int = LOCKING_BINS) -> Disparity:
    """The disparity with each valid pixel's fraction replaced by its mid-rank among the frame's fractions.

    Args:
        disparity: a matcher's output, (H, W) px with its ``valid`` mask; only valid pixels are read and
            changed.
        bins: histogram bins per pixel; values in one bin move together.

    Returns:
        A :class:`Disparity` with the same ``valid`` mask (and cost); values move by less than half a pixel
        and keep their order. Unchanged when fewer than ``MIN_PIXELS`` pixels are valid, when one bin holds
        more than ``MAX_BIN_SHARE`` of them, or when the disparities are whole pixels only (one bin).
    """
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 2:
        raise ValueError(f"bins: expected an integer >= 2, got {bins!r}")
    valid = disparity.valid
    values = disparity.disparity_px[valid].astype(np.float64)
    if values.size < MIN_PIXELS:
        return disparity
    whole = np.floor(values + 0.5)
    index = np.minimum(((values - whole + 0.5) * bins).astype(np.int64), bins - 1)
    count = np.bincount(index, minlength=bins).astype(np.float64)
    if count.max() > MAX_BIN_SHARE * values.size:
        return disparity
    mid_rank = (np.cumsum(count) - count / 2) / values.size - 0.5  # in (-0.5, 0.5)
    out = disparity.disparity_px.copy()
    out[valid] = (whole + mid_rank[index]).astype(np.float32)
    return Disparity(out, valid, disparity.cost)
