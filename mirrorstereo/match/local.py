"""Window matchers: sum of absolute (``sad``) or squared (``ssd``) differences, winner-take-all.

Example:
    >>> import numpy as np
    >>> from mirrorstereo.match.config import MatcherConfig
    >>> rng = np.random.default_rng(1)
    >>> right = rng.integers(0, 256, (12, 40, 3), dtype=np.uint8)
    >>> left = np.roll(right, 4, axis=1)
    >>> result = sad(left, right, MatcherConfig("sad", max_disparity_px=8))
    >>> round(float(np.median(result.disparity_px[result.valid])), 2)
    4.0
"""

from __future__ import annotations

import numpy as np

from mirrorstereo.match.config import MatcherConfig
from mirrorstereo.match.consistency import left_right_check
from mirrorstereo.match.cost import right_reference_volume, window_cost_volume, winner_take_all
from mirrorstereo.match.disparity import Disparity


def _window_match(left_bgr: np.ndarray, right_bgr: np.ndarray, config: MatcherConfig,
                  kind: str) -> Disparity:
    disparities = np.arange(config.min_disparity_px, config.max_disparity_px + 1)
    volume = window_cost_volume(left_bgr, right_bgr, disparities, kind, config.window_size_px)
    left, cost = winner_take_all(volume, disparities, config.subpixel)
    has_left = np.isfinite(left)
    if config.one_pass:
        valid = has_left
    else:
        right, _ = winner_take_all(right_reference_volume(volume, disparities), disparities, config.subpixel)
        valid = left_right_check(left, right, config.lr_tolerance_px)
    return Disparity(np.where(has_left, left, 0.0).astype(np.float32), valid,
                     np.where(has_left, cost, np.nan).astype(np.float32))


def sad(left_bgr: np.ndarray, right_bgr: np.ndarray, config: MatcherConfig) -> Disparity:
    """Sum-of-absolute-differences block matching with a left-right check.

    Args:
        left_bgr: (H, W, 3) uint8 BGR rectified left view (reference).
        right_bgr: (H, W, 3) uint8 BGR rectified right view.
        config: uses ``min/max_disparity_px``, ``window_size_px``, ``lr_tolerance_px``, ``subpixel``.

    Returns:
        :class:`Disparity` with ``cost`` the window's mean absolute difference summed over channels
        (8-bit units), NaN where no disparity fits in the image.
    """
    return _window_match(left_bgr, right_bgr, config, "sad")


def ssd(left_bgr: np.ndarray, right_bgr: np.ndarray, config: MatcherConfig) -> Disparity:
    """Sum-of-squared-differences block matching with a left-right check; as :func:`sad` otherwise,
    ``cost`` in squared 8-bit units."""
    return _window_match(left_bgr, right_bgr, config, "ssd")
