"""A synthetic rectified pair with known disparity and occlusions: a textured background plane at
disparity ``d_back`` and a textured fronto-parallel rectangle at ``d_front`` in front of it.

The right view is rendered, not shifted: a right pixel shows the rectangle where ``x_r + d_front`` falls
inside it and otherwise the background at ``x_r + d_back``. So the left view's background just left of
the rectangle (``d_front - d_back`` px wide) is hidden from the right camera, exactly as in a real pair,
and the first ``d_back`` columns have no match at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, eq=False)
class LayeredScene:
    """left_bgr / right_bgr: (H, W, 3) uint8; gt_px: (H, W) float32 left-reference disparity;
    occluded: (H, W) bool, left pixels without a match in the right view (the band beside the
    rectangle and the left border); band: (H, W) bool, the band beside the rectangle only."""

    left_bgr: np.ndarray
    right_bgr: np.ndarray
    gt_px: np.ndarray
    occluded: np.ndarray
    band: np.ndarray
    rectangle: tuple[int, int, int, int]  # top, bottom, left, right (exclusive) in the left view
    d_back: int
    d_front: int


def _texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    # iid noise with a light blur: every window is distinctive, and the cost is smooth enough around its
    # minimum for the parabola fit to behave as on real images.
    noise = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    return cv2.GaussianBlur(noise, (3, 3), 0.7)


def make_layered_scene(height: int = 48, width: int = 96, d_back: int = 4, d_front: int = 12,
                       rectangle: tuple[int, int, int, int] = (12, 36, 40, 72), seed: int = 0) -> LayeredScene:
    rng = np.random.default_rng(seed)
    background = _texture(rng, height, width + d_back)  # right view reaches back to x_r + d_back
    top, bottom, x0, x1 = rectangle
    foreground = _texture(rng, bottom - top, x1 - x0)
    rows_in = np.zeros(height, bool)
    rows_in[top:bottom] = True

    left = background[:, :width].copy()
    left[top:bottom, x0:x1] = foreground
    gt = np.full((height, width), d_back, np.float32)
    gt[top:bottom, x0:x1] = d_front

    right = background[:, d_back:d_back + width].copy()  # right x_r shows background at x_r + d_back
    columns = np.arange(width)
    front_x = columns + d_front  # the rectangle's column seen at right x_r
    shows_front = (front_x >= x0) & (front_x < x1)
    right[top:bottom][:, shows_front] = foreground[:, front_x[shows_front] - x0]

    band = np.zeros((height, width), bool)
    band[top:bottom, x0 - (d_front - d_back):x0] = True
    occluded = band.copy()
    occluded[:, :d_back] = True
    return LayeredScene(np.ascontiguousarray(left), np.ascontiguousarray(right), gt, occluded, band,
                        rectangle, d_back, d_front)
