"""The one entry point of the classical matchers: :func:`match`.

Example:
    >>> import numpy as np
    >>> from mirrorstereo.match.config import MatcherConfig
    >>> rng = np.random.default_rng(3)
    >>> right = rng.integers(0, 256, (16, 48, 3), dtype=np.uint8)
    >>> left = np.roll(right, 5, axis=1)
    >>> result = match(left, right, MatcherConfig("ssd", max_disparity_px=10))
    >>> result.disparity_px.dtype, result.valid.shape
    (dtype('float32'), (16, 48))
"""

from __future__ import annotations

import numpy as np

from mirrorstereo.check import InputError, ShapeError, check_shape
from mirrorstereo.match.config import MatcherConfig
from mirrorstereo.match.disparity import Disparity
from mirrorstereo.match.graph_cut import graphcut
from mirrorstereo.match.local import sad, ssd
from mirrorstereo.match.semiglobal import sgm

_MATCHERS = {"sad": sad, "ssd": ssd, "sgm": sgm, "graphcut": graphcut}


def match(left_bgr: np.ndarray, right_bgr: np.ndarray, config: MatcherConfig) -> Disparity:
    """Compute the left view's disparity with the matcher ``config.name`` and the left-right check.

    Args:
        left_bgr: (H, W, 3) uint8 BGR rectified left view, the reference.
        right_bgr: (H, W, 3) uint8 BGR rectified right view, same size (left x matches right x - d).
        config: the matcher and its settings.

    Returns:
        :class:`Disparity`: (H, W) float32 px, positive, and the (H, W) bool valid mask.

    Raises:
        ShapeError: the views are not (H, W, 3) of one size.
        InputError: not uint8, or the image is narrower than the disparity range or smaller than the
            window.
    """
    check_shape(left_bgr, ("H", "W", 3), "left_bgr")
    if right_bgr.shape != left_bgr.shape:
        raise ShapeError(f"right_bgr: expected shape {left_bgr.shape} like left_bgr, got {right_bgr.shape}")
    for name, image in (("left_bgr", left_bgr), ("right_bgr", right_bgr)):
        if image.dtype != np.uint8:
            raise InputError(f"{name}: expected dtype uint8, got {image.dtype}")
    height, width = left_bgr.shape[:2]
    if width <= config.max_disparity_px:
        raise InputError(f"left_bgr: width {width} px leaves no pixel with a match at max_disparity_px "
                         f"{config.max_disparity_px}")
    if min(height, width) < config.window_size_px:
        raise InputError(f"left_bgr: size {height}x{width} px is smaller than the {config.window_size_px} px "
                         f"window")
    return _MATCHERS[config.name](np.ascontiguousarray(left_bgr), np.ascontiguousarray(right_bgr), config)
