"""Semi-global matching through OpenCV's StereoSGBM (Hirschmueller, PAMI 2008).

OpenCV returns int16 disparities in fixed point, 16 units per px. :func:`from_fixed_point` and
:func:`to_fixed_point` are the only places that scale by 16; everything else works in float px.

Example:
    >>> import numpy as np
    >>> raw = np.array([[-16, 0, 40, 16 * 7]], np.int16)  # -16 = (minDisparity - 1) * 16: no value
    >>> from_fixed_point(raw, min_disparity_px=0)
    (array([[nan, 0. , 2.5, 7. ]], dtype=float32), array([[False,  True,  True,  True]]))
    >>> to_fixed_point(np.array([[2.5, 7.0]], np.float32))
    array([[ 40, 112]], dtype=int16)
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mirrorstereo.check import check_shape
from mirrorstereo.match.config import MatcherConfig
from mirrorstereo.match.consistency import left_right_check
from mirrorstereo.match.disparity import Disparity
from mirrorstereo.match.texture import lands_on, view_data, window_inside

FIXED_POINT_SCALE = 16  # OpenCV's StereoMatcher::DISP_SCALE: 4 fractional bits

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


def from_fixed_point(raw: np.ndarray, min_disparity_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Convert OpenCV's fixed-point disparity to px.

    Args:
        raw: (H, W) int16 as returned by ``StereoSGBM.compute``: px * 16.
        min_disparity_px: the matcher's minDisparity; OpenCV marks "no value" with
            ``(minDisparity - 1) * 16``, i.e. anything below ``minDisparity * 16``.

    Returns:
        disparity_px: (H, W) float32, px; NaN where OpenCV has no value.
        has_value: (H, W) bool.
    """
    raw = np.asarray(raw)
    has_value = raw >= min_disparity_px * FIXED_POINT_SCALE
    disparity = raw.astype(np.float32) / FIXED_POINT_SCALE
    return np.where(has_value, disparity, np.nan).astype(np.float32), has_value


def to_fixed_point(disparity_px: np.ndarray) -> np.ndarray:
    """Convert float px to OpenCV's int16 fixed point (px * 16, rounded); for OpenCV filters that take it."""
    return np.clip(np.rint(np.asarray(disparity_px, np.float64) * FIXED_POINT_SCALE),
                   np.iinfo(np.int16).min, np.iinfo(np.int16).max).astype(np.int16)


def create_sgbm(config: MatcherConfig) -> cv2.StereoSGBM:
    """A StereoSGBM set up from ``config``; numDisparities is the range rounded up to OpenCV's multiple
    of 16 (disparities past ``max_disparity_px`` are discarded by :func:`sgm`)."""
    params = config.sgm
    p1, p2 = params.penalties(config.window_size_px)
    num_disparities = 16 * math.ceil(config.num_disparities / 16)
    return cv2.StereoSGBM.create(
        minDisparity=config.min_disparity_px,
        numDisparities=num_disparities,
        blockSize=config.window_size_px,
        P1=p1,
        P2=p2,
        disp12MaxDiff=params.disp12_max_diff,
        preFilterCap=params.pre_filter_cap,
        uniquenessRatio=params.uniqueness_ratio,
        speckleWindowSize=params.speckle_window_size,
        speckleRange=params.speckle_range,
        mode=_MODES[params.mode],
    )


def _compute_padded(matcher: cv2.StereoSGBM, reference_bgr: np.ndarray, other_bgr: np.ndarray,
                    config: MatcherConfig) -> np.ndarray:
    """``matcher.compute`` on both views padded on the left, cropped back to (H, W) int16.

    StereoSGBM leaves its first ``minDisparity + numDisparities`` columns without a value because it
    cannot try every disparity there; pixels in that band whose true match lies inside the image lose
    their estimate for nothing (8 % of a 370 px wide view at 32 disparities). Padding both views with
    replicated border columns lets SGBM evaluate them: a candidate that falls into the padding matches
    flat, featureless columns and costs more than a real match, and pixels whose match really is off
    the image are caught by the left-right check.
    """
    pad = config.min_disparity_px + matcher.getNumDisparities()
    padded = [cv2.copyMakeBorder(view, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
              for view in (reference_bgr, other_bgr)]
    return matcher.compute(padded[0], padded[1])[:, pad:]


HALF_PIXEL_SHIFT_PX = 0.25  # each view's shift in the half-pixel pass: the disparity moves by twice this


def _shift_columns(view: np.ndarray, shift_px: float, interpolation: int = cv2.INTER_CUBIC) -> np.ndarray:
    """``out[:, x] = view[:, x + shift_px]`` (replicated border), same dtype."""
    height, width = view.shape[:2]
    map_x = np.broadcast_to(np.arange(width, dtype=np.float32) + np.float32(shift_px), (height, width))
    map_y = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], (height, width))
    return cv2.remap(view, np.ascontiguousarray(map_x), np.ascontiguousarray(map_y), interpolation,
                     borderMode=cv2.BORDER_REPLICATE)


def _half_pixel_estimate(matcher: cv2.StereoSGBM, left_bgr: np.ndarray, right_bgr: np.ndarray,
                         config: MatcherConfig) -> np.ndarray:
    """(H, W) float32 disparity of a second SGBM pass, px, NaN where it has none.

    The left view is sampled a quarter pixel to the right, the right view a quarter pixel to the left, so
    the pass sees every disparity half a pixel smaller: its sub-pixel fractions, and the error SGBM's
    parabola makes as a function of the fraction (a pull toward whole pixels, odd about the half pixel),
    are shifted by half a period (Shimizu and Okutomi, "Sub-pixel estimation error cancellation on
    area-based matching", IJCV 2005). Its value at x belongs to x + 1/4; it is resampled back to x.
    """
    a = HALF_PIXEL_SHIFT_PX
    raw = _compute_padded(matcher, _shift_columns(left_bgr, a), _shift_columns(right_bgr, -a), config)
    shifted, _ = from_fixed_point(raw, config.min_disparity_px)
    # linear resampling: NaN (no value) spreads to the neighbours it touches, which then keep the first pass
    return _shift_columns(shifted, -a, cv2.INTER_LINEAR) + np.float32(2 * a)


def sgm(left_bgr: np.ndarray, right_bgr: np.ndarray, config: MatcherConfig) -> Disparity:
    """Semi-global matching with OpenCV's StereoSGBM plus the shared left-right check.

    The right-reference disparity comes from the same matcher run on both views mirrored left-to-right
    (mirroring turns "right x matches left x + d" into "x' matches x' - d", SGBM's own convention), so it
    uses exactly the same parameters and stays positive. With ``lr_tolerance_px`` infinite there is no
    second pass (the edge configuration: SGBM's ``disp12_max_diff`` checks in one), and a match must land
    with its whole window on the right view's data (:func:`~mirrorstereo.match.texture.view_data`).
    ``config.sgm.half_pixel_pass`` adds one SGBM pass on views shifted half a pixel apart
    (:func:`_half_pixel_estimate`) and averages it in where the two passes agree within 1 px: on a slanted
    plane the mean error falls from 0.12 to 0.05 px (tests/match/test_subpixel.py), on Middlebury
    Motorcycle at half size (3 px window, 0..127) the sub-pixel error of the pixels within 1 px 0.195 -> 0.177 px
    (EPE 0.571 -> 0.553 px, bad-2 4.45 -> 4.41 %) for 1.35x the time. The checks then see the averaged value.

    Args:
        left_bgr: (H, W, 3) uint8 BGR rectified left view (reference).
        right_bgr: (H, W, 3) uint8 BGR rectified right view.
        config: uses the disparity range, ``window_size_px`` (SGBM's blockSize), ``lr_tolerance_px`` and
            ``config.sgm``.

    Returns:
        :class:`Disparity` (``cost`` is None: SGBM does not expose it); invalid where SGBM has no value
        (uniqueness and speckle filters), past ``max_disparity_px`` (numDisparities is rounded up to a
        multiple of 16), failing the left-right check or (one pass) landing off the right view's data.
    """
    check_shape(left_bgr, ("H", "W", 3), "left_bgr")
    check_shape(right_bgr, left_bgr.shape, "right_bgr")
    matcher = create_sgbm(config)
    left, has_left = from_fixed_point(_compute_padded(matcher, left_bgr, right_bgr, config),
                                      config.min_disparity_px)
    has_left &= left <= config.max_disparity_px
    if config.sgm.half_pixel_pass:
        second = _half_pixel_estimate(matcher, left_bgr, right_bgr, config)
        with np.errstate(invalid="ignore"):
            # where the passes found the same match (within a pixel) the mean cancels the sub-pixel pull
            agree = has_left & (np.abs(second - left) < 1.0)
        left = np.where(agree, 0.5 * (left + second), left).astype(np.float32)
    if config.one_pass:
        # One pass (SGBM's own disp12MaxDiff check, if set): that check cannot see where the right view has
        # no data, which the second pass did (the right view's disparity is missing there). Keep only
        # matches whose window lies inside the right view's data: on held-out rig pairs the one-pass
        # check alone left 9.5 % of its pixels bad by 2 px, 6.4 % with this, 5.0 % with two passes.
        right_data = window_inside(view_data(right_bgr), config.window_size_px, outside=True)
        valid = has_left & lands_on(np.where(has_left, left, 0.0), right_data)
    else:
        mirrored = _compute_padded(matcher, np.ascontiguousarray(right_bgr[:, ::-1]),
                                   np.ascontiguousarray(left_bgr[:, ::-1]), config)
        right, _ = from_fixed_point(mirrored[:, ::-1], config.min_disparity_px)
        valid = left_right_check(np.where(has_left, left, np.nan), right, config.lr_tolerance_px)
    return Disparity(np.where(has_left, left, 0.0).astype(np.float32), valid)
