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
from mirrorstereo.match.consistency import left_right_check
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


def check_left_right(left_bgr: np.ndarray, right_bgr: np.ndarray, disparity: Disparity, config: MatcherConfig,
                     tol_px: float = 1.0) -> Disparity:
    """``disparity`` with the left-right check of a second, right-reference pass, for a one-pass matcher.

    The right view's disparity comes from the same matcher on both views mirrored left-to-right (as a
    two-pass SGM makes it, :func:`~mirrorstereo.match.sgm`); a left pixel stays valid where its match
    points back to it within ``tol_px`` (:func:`~mirrorstereo.match.left_right_check`). The values are
    left as they are: only ``valid`` shrinks. It costs one more run of the matcher.

    Args:
        left_bgr, right_bgr: (H, W, 3) uint8 BGR rectified views, as given to :func:`match`.
        disparity: ``match(left_bgr, right_bgr, config)``.
        config: the matcher settings ``disparity`` came from.
        tol_px: largest disagreement between the two passes, px.

    Returns:
        :class:`Disparity`, the same values and cost, ``valid`` the pixels that also pass the check.

    Example:
        >>> import numpy as np
        >>> from mirrorstereo.match.config import SgmConfig
        >>> rng = np.random.default_rng(3)
        >>> right = rng.integers(0, 256, (32, 64, 3), dtype=np.uint8)
        >>> left = np.roll(right, 6, axis=1)  # 6 px everywhere; the first 6 columns have no match
        >>> edge = MatcherConfig("sgm", 16, lr_tolerance_px=float("inf"),
        ...                      sgm=SgmConfig(mode="sgbm_3way", disp12_max_diff=1))  # one pass
        >>> one_pass = match(left, right, edge)
        >>> checked = check_left_right(left, right, one_pass, edge)
        >>> bool(np.all(checked.valid <= one_pass.valid)), np.array_equal(checked.disparity_px, one_pass.disparity_px)
        (True, True)
        >>> round(float(np.median(checked.disparity_px[checked.valid])), 1)
        6.0
    """
    check_shape(disparity.disparity_px, left_bgr.shape[:2], "disparity")
    mirrored = match(np.ascontiguousarray(right_bgr[:, ::-1]), np.ascontiguousarray(left_bgr[:, ::-1]), config)
    right_px = np.where(mirrored.valid, mirrored.disparity_px, np.nan)[:, ::-1]
    left_px = np.where(disparity.valid, disparity.disparity_px, np.nan)
    valid = disparity.valid & left_right_check(left_px, right_px, tol_px)
    return Disparity(disparity.disparity_px, valid, disparity.cost)


def check_upside_down(left_bgr: np.ndarray, right_bgr: np.ndarray, disparity: Disparity, config: MatcherConfig,
                      tol_px: float = 1.0) -> Disparity:
    """``disparity`` kept where the same matcher on both views turned upside down agrees within ``tol_px``,
    and there the mean of the two.

    OpenCV's StereoSGBM aggregates its costs along paths that all come from above (its 5- and 3-direction
    modes make one pass down the image; only ``hh`` also goes back up), so a surface's top rows take the
    disparity of what lies above them: on rendered object scenes (seeds 200-299, the bundle's edge SGM) 31 %
    of the valid pixels in an object's top row, and 10 % in the next, lie nearer the wall's disparity than the
    object's, against 3.5 % and 0.8 % at its bottom. Upside down the pull is at the bottom instead; where the
    two passes disagree neither is kept. It costs one more run of the matcher.

    Args:
        left_bgr, right_bgr: (H, W, 3) uint8 BGR rectified views, as given to :func:`match`.
        disparity: ``match(left_bgr, right_bgr, config)`` (or a subset of its valid pixels).
        config: the matcher settings ``disparity`` came from.
        tol_px: largest disagreement between the two passes, px.

    Returns:
        :class:`Disparity`: valid where both passes are valid and agree, there their mean, elsewhere
        ``disparity``'s own values; its cost.

    Example:
        >>> from mirrorstereo.match.config import SgmConfig
        >>> rng = np.random.default_rng(3)
        >>> right = rng.integers(0, 256, (32, 64, 3), dtype=np.uint8)
        >>> left = np.roll(right, 6, axis=1)  # 6 px everywhere; the first 6 columns have no match
        >>> edge = MatcherConfig("sgm", 16, lr_tolerance_px=float("inf"),
        ...                      sgm=SgmConfig(mode="sgbm_3way", disp12_max_diff=1))
        >>> once = match(left, right, edge)
        >>> both = check_upside_down(left, right, once, edge)
        >>> bool(np.all(both.valid <= once.valid)), round(float(np.median(both.disparity_px[both.valid])), 1)
        (True, 6.0)
    """
    check_shape(disparity.disparity_px, left_bgr.shape[:2], "disparity")
    flipped = match(np.ascontiguousarray(left_bgr[::-1]), np.ascontiguousarray(right_bgr[::-1]), config)
    other_px, other_valid = flipped.disparity_px[::-1], flipped.valid[::-1]
    with np.errstate(invalid="ignore"):
        agree = disparity.valid & other_valid & (np.abs(disparity.disparity_px - other_px) <= tol_px)
    values = np.where(agree, 0.5 * (disparity.disparity_px + other_px), disparity.disparity_px)
    return Disparity(values.astype(np.float32), agree, disparity.cost)

