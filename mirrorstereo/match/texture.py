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

# grey-level standard deviation over the matching window below which it counts as flat: on the noisy example
# frame no matched pixel lies below it, on a saturated or uniform frame every interior one does
FLAT_STD = 0.5


def channel_mean(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 mean of a (H, W, 3) image's channels: equal to ``image.astype(np.float32).mean(axis=2)``
    bit for bit (the same additions in the same order), ten times faster (numpy reduces a 3-long last axis
    slowly)."""
    f = np.asarray(image).astype(np.float32)
    return (f[:, :, 0] + f[:, :, 1] + f[:, :, 2]) / np.float32(3.0)


def window_inside(mask: np.ndarray, window_px: int) -> np.ndarray:
    """(H, W) bool: ``mask`` eroded by a ``window_px`` square (outside the image counts as False): the pixels
    whose whole matching window lies inside the mask."""
    k = 2 * (int(window_px) // 2) + 1
    if k == 1:
        return np.asarray(mask, bool)
    kernel = np.ones((k, k), np.uint8)
    return cv2.erode(np.asarray(mask, np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0


def textured(left_bgr: np.ndarray, window_px: int) -> np.ndarray:
    """(H, W) bool: where the grey level's standard deviation over the window reaches :data:`FLAT_STD`
    (a flat window matches every disparity equally well: no measurement)."""
    k = 2 * max(int(window_px) // 2, 1) + 1
    grey = channel_mean(left_bgr)
    mean = cv2.boxFilter(grey, -1, (k, k), borderType=cv2.BORDER_REFLECT)
    mean_sq = cv2.boxFilter(grey * grey, -1, (k, k), borderType=cv2.BORDER_REFLECT)
    return mean_sq - mean * mean >= FLAT_STD ** 2
