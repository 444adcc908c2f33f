"""Cost volumes, winner-take-all and the sub-pixel parabola, shared by the window and graph-cut matchers.

A cost volume is (D, H, W) float32: slice i holds, for every left pixel, the cost of disparity
``disparities_px[i]`` (lower is better); +inf where the match would fall outside the right image.
Loops run over disparities, never over pixels.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> right = rng.integers(0, 256, (6, 20, 3), dtype=np.uint8)
    >>> left = np.roll(right, 3, axis=1)  # left x shows right x - 3: disparity 3
    >>> volume = window_cost_volume(left, right, np.arange(6), "sad", window_size_px=3)
    >>> disparity_px, _ = winner_take_all(volume, np.arange(6), subpixel=False)
    >>> float(disparity_px[:, 5:].min()), float(disparity_px[:, 5:].max())
    (3.0, 3.0)
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from mirrorstereo.check import ShapeError, check_shape


def shift_right_view(right: np.ndarray, disparity_px: int) -> np.ndarray:
    """The right image sampled where each left pixel's match lies: ``out[:, x] = right[:, x - d]``.

    Columns with ``x - d < 0`` repeat the right image's first column (so that windows near the border
    see plausible values; the callers mark those pixels as having no match).

    Args:
        right: (H, W, ...) any dtype.
        disparity_px: integer shift d >= 0, px.

    Returns:
        (H, W, ...) same dtype.
    """
    width = right.shape[1]
    columns = np.clip(np.arange(width) - disparity_px, 0, width - 1)
    return right[:, columns]


def window_cost_volume(left_bgr: np.ndarray, right_bgr: np.ndarray, disparities_px: np.ndarray,
                       kind: Literal["sad", "ssd"], window_size_px: int) -> np.ndarray:
    """Window-aggregated matching costs of the left view against the right view.

    The per-pixel cost is the absolute (``sad``) or squared (``ssd``) difference summed over the three
    channels; a box filter then takes its mean over a ``window_size_px`` square window.

    Args:
        left_bgr: (H, W, 3) uint8, rectified left view (reference).
        right_bgr: (H, W, 3) uint8, rectified right view.
        disparities_px: (D,) int, the disparities to evaluate, px, >= 0.
        kind: ``sad`` or ``ssd``.
        window_size_px: odd window side, px.

    Returns:
        (D, H, W) float32 cost (8-bit intensity units for ``sad``, squared for ``ssd``); +inf where
        ``x < d`` (the match is outside the right image).
    """
    check_shape(left_bgr, ("H", "W", 3), "left_bgr")
    if right_bgr.shape != left_bgr.shape:
        raise ShapeError(f"right_bgr: expected shape {left_bgr.shape} like left_bgr, got {right_bgr.shape}")
    left = left_bgr.astype(np.float32)
    right = right_bgr.astype(np.float32)
    height, width = left.shape[:2]
    volume = np.empty((len(disparities_px), height, width), np.float32)
    columns = np.arange(width)
    for i, d in enumerate(disparities_px):
        diff = left - shift_right_view(right, int(d))
        pixel_cost = np.abs(diff).sum(axis=2) if kind == "sad" else np.square(diff).sum(axis=2)
        volume[i] = cv2.blur(pixel_cost, (window_size_px, window_size_px))
        volume[i][:, columns < d] = np.inf
    return volume


def right_reference_volume(volume_left: np.ndarray, disparities_px: np.ndarray,
                           fill: float = np.inf) -> np.ndarray:
    """Re-index a left-reference cost volume so that the right view is the reference.

    Right pixel x at disparity d pairs with left pixel x + d; for window costs centred on the same pair of
    windows the cost is the same number, so ``C_R[i, y, x] = C_L[i, y, x + d_i]`` needs no recomputation.

    Args:
        volume_left: (D, H, W) float32 left-reference costs.
        disparities_px: (D,) int disparities of the slices, px, >= 0.
        fill: cost where ``x + d`` falls outside the left image.

    Returns:
        (D, H, W) float32 right-reference costs.
    """
    volume_right = np.full_like(volume_left, fill)
    width = volume_left.shape[2]
    for i, d in enumerate(disparities_px):
        d = int(d)
        if d < width:
            volume_right[i, :, :width - d] = volume_left[i, :, d:]
    return volume_right


def subpixel_offset(volume: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Sub-pixel offset of the cost minimum from a parabola through slices ``index - 1, index, index + 1``.

    Args:
        volume: (D, H, W) float costs.
        index: (H, W) int chosen slice per pixel.

    Returns:
        (H, W) float32 offset in slices, in [-0.5, 0.5]; 0 at the ends of the range, where a neighbour
        has no cost, or where the parabola is not convex.
    """
    depth = volume.shape[0]
    inner = (index > 0) & (index < depth - 1)
    below = np.take_along_axis(volume, np.clip(index - 1, 0, depth - 1)[None], axis=0)[0]
    centre = np.take_along_axis(volume, index[None], axis=0)[0]
    above = np.take_along_axis(volume, np.clip(index + 1, 0, depth - 1)[None], axis=0)[0]
    with np.errstate(invalid="ignore", divide="ignore"):  # inf - inf at the image border
        curvature = below - 2.0 * centre + above
        offset = 0.5 * (below - above) / curvature
    usable = inner & np.isfinite(offset) & (curvature > 0)
    # The minimum of a sampled cost lies within half a step of the best sample; larger offsets come from
    # flat or noisy costs and are clipped rather than trusted.
    return np.where(usable, np.clip(offset, -0.5, 0.5), 0.0).astype(np.float32)


def winner_take_all(volume: np.ndarray, disparities_px: np.ndarray,
                    subpixel: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Pick the cheapest disparity per pixel, optionally refined by a parabola fit.

    Args:
        volume: (D, H, W) float32 costs, +inf where a disparity is impossible.
        disparities_px: (D,) evenly spaced disparities of the slices, px.
        subpixel: add :func:`subpixel_offset` (scaled by the slice spacing).

    Returns:
        disparity_px: (H, W) float32, px; NaN where every cost is +inf.
        cost: (H, W) float32 cost at the chosen disparity (+inf where none).
    """
    index = np.argmin(volume, axis=0)
    cost = np.take_along_axis(volume, index[None], axis=0)[0]
    disparity = np.asarray(disparities_px, np.float32)[index]
    if subpixel and len(disparities_px) > 1:
        step = float(disparities_px[1] - disparities_px[0])
        disparity = disparity + step * subpixel_offset(volume, index)
    disparity = np.where(np.isfinite(cost), disparity, np.nan).astype(np.float32)
    return disparity, cost.astype(np.float32)
