"""Where a matching window can measure anything: inside the view's data, and with texture.

Example:
    >>> import numpy as np
    >>> flat = np.full((20, 30, 3), 128, np.uint8)
    >>> bool(textured(flat, 5).any()), bool(window_inside(np.ones((20, 30), bool), 5)[2:-2, 2:-2].all())
    (False, True)
"""

from __future__ import annotations

import cv2
import numpy as np

from mirrorstereo.check import check_shape

# grey-level standard deviation over the matching window below which it counts as flat: on the noisy example
# frame no matched pixel lies below it, on a saturated or uniform frame every interior one does
FLAT_STD = 0.5


def channel_mean(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 mean of a (H, W, 3) image's channels: equal to ``image.astype(np.float32).mean(axis=2)``
    bit for bit (the same additions in the same order), ten times faster (numpy reduces a 3-long last axis
    slowly)."""
    f = np.asarray(image).astype(np.float32)
    return (f[:, :, 0] + f[:, :, 1] + f[:, :, 2]) / np.float32(3.0)


def view_data(view_bgr: np.ndarray) -> np.ndarray:
    """(H, W) bool: where a rectified view holds image data (rectification writes 0 outside the view).

    A dark pixel inside the view survives: the mask is the non-zero pixels closed by a 5 px disk and with
    holes that do not touch the border filled.
    """
    check_shape(view_bgr, ("H", "W", 3), "view_bgr")
    # cv2.max over the channels: numpy's max(axis=2) took 1.3 ms of the edge path's 1.6 ms here
    brightest = cv2.max(cv2.max(view_bgr[:, :, 0], view_bgr[:, :, 1]), view_bgr[:, :, 2])
    closed = cv2.morphologyEx((brightest > 0).astype(np.uint8), cv2.MORPH_CLOSE,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    # fill interior holes: flood the outside from the border, what the flood misses is inside
    flood = np.pad(1 - closed, 1, constant_values=1)
    cv2.floodFill(flood, None, (0, 0), 2)
    return (closed > 0) | (flood[1:-1, 1:-1] != 2)


def lands_on(disparity_px: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: left pixels whose match ``x - d`` (rounded, clipped into the row) falls on a True pixel
    of the right view's ``mask``.

    A match past the image's edge reads the edge pixel: off the image is not off the view's data (SGM
    matches there against replicated border columns, and on Middlebury those values are mostly right).

    Args:
        disparity_px: (H, W) float px, left reference (any value where there is none: mask the result).
        mask: (H, W) bool over the right view.
    """
    check_shape(mask, disparity_px.shape, "mask")
    height, width = disparity_px.shape
    x = np.rint(np.arange(width, dtype=np.float32)[None, :] - disparity_px).astype(np.int32)
    offset = (np.arange(height, dtype=np.int32) * np.int32(width))[:, None]
    return np.ascontiguousarray(mask).ravel()[offset + np.clip(x, 0, width - 1)]


def window_inside(mask: np.ndarray, window_px: int, outside: bool = False) -> np.ndarray:
    """(H, W) bool: ``mask`` eroded by a ``window_px`` square: the pixels whose whole matching window lies
    inside the mask; ``outside``: what lies past the image's edge counts as (False: not in the mask; True:
    as the edge pixel)."""
    k = 2 * (int(window_px) // 2) + 1
    if k == 1:
        return np.asarray(mask, bool)
    kernel = np.ones((k, k), np.uint8)
    border = dict(borderType=cv2.BORDER_REPLICATE) if outside else dict(borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.erode(np.asarray(mask, np.uint8), kernel, **border) > 0


def textured(left_bgr: np.ndarray, window_px: int) -> np.ndarray:
    """(H, W) bool: where the grey level's standard deviation over the window reaches :data:`FLAT_STD`
    (a flat window matches every disparity equally well: no measurement)."""
    k = 2 * max(int(window_px) // 2, 1) + 1
    grey = channel_mean(left_bgr)
    mean = cv2.boxFilter(grey, -1, (k, k), borderType=cv2.BORDER_REFLECT)
    mean_sq = cv2.boxFilter(grey * grey, -1, (k, k), borderType=cv2.BORDER_REFLECT)
    return mean_sq - mean * mean >= FLAT_STD ** 2
