"""What the learned refinement reads, computed with numpy and OpenCV only (training and the edge runtime
share this one definition, so a model never sees features made another way than it was trained on).

Every feature is a (1, C, H, W) float32 array named as the ONNX input that takes it:

* ``left``: (1, 3, H, W) RGB in [0, 1], the rectified left view.
* ``disparity``: (1, 1, H, W) px, the classical disparity with its holes filled, 0 where there is none.
* ``valid``: (1, 1, H, W) in {0, 1}, 1 where the matcher measured the pixel (before filling).
* ``error``: (1, 1, H, W) in [0, 1], the photometric error of ``disparity``: mean absolute difference
  of the left view and the right view sampled at x - d (bilinear), box-averaged over 5 x 5 px. Where
  the initial value is right this is sensor noise; where it is wrong (an occlusion filled from the
  wrong side, a mismatch) it is usually large, a cue the left image alone does not give.
* ``candidates``: (1, 2, H, W) px, two more values a hole may take: the *nearer* of its row's nearest
  measured neighbours (the larger disparity; the scanline fill in ``disparity`` takes the smaller, the
  background) and the *background surface* fitted to all measured pixels (:func:`surface_candidate`; the
  linear interpolation across the hole where no surface can be fitted). At measured pixels both are the
  pixel's own value. A network that picks among exact values, instead of regressing one, keeps the edges
  sharp: the choice, not a blend, is what lowers bad-2. The surface replaced the interpolation: at the
  holes of held-out rig pairs an oracle over fill, nearer and interpolation was 13.7 % bad-2 against the
  fill's 14.0 % (the periphery's holes have wrong row neighbours), with the surface 5.7 %; on Middlebury
  Motorcycle the surface is right at 79 % of the holes, the fill at 72 %, one of the two at 90 %.

A model asks for a subset by name (its ONNX inputs); :func:`network_inputs` computes the ones asked for.

Example:
    >>> import numpy as np
    >>> from mirrorstereo.match import Disparity
    >>> rng = np.random.default_rng(0)
    >>> right = rng.integers(0, 256, (20, 40, 3), dtype=np.uint8)
    >>> left = np.roll(right, 3, axis=1)  # left x matches right x - 3
    >>> filled = Disparity(np.full((20, 40), 3.0, np.float32), np.ones((20, 40), bool))
    >>> inputs = network_inputs(left, right, filled, filled.valid)
    >>> sorted(inputs), inputs["left"].shape, float(inputs["error"][0, 0, 10, 20])
    (['candidates', 'disparity', 'error', 'left', 'valid'], (1, 3, 20, 40), 0.0)
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from mirrorstereo.check import InputError, check_shape
from mirrorstereo.match.disparity import Disparity
from mirrorstereo.match.fill import row_neighbours, row_values
from mirrorstereo.match.texture import channel_mean

FEATURES = ("left", "disparity", "valid", "error", "candidates")
FEATURE_CHANNELS = {"left": 3, "disparity": 1, "valid": 1, "error": 1, "candidates": 2}  # C of each (1, C, H, W)
OUTPUT_NAME = "refined"
ERROR_WINDOW_PX = 5


def warp_error(left_bgr: np.ndarray, right_bgr: np.ndarray, disparity_px: np.ndarray) -> np.ndarray:
    """Photometric error of a disparity map, (H, W) float32 in [0, 1] (see the module docstring).

    Args:
        left_bgr, right_bgr: (H, W, 3) uint8 rectified views.
        disparity_px: (H, W) float32 px, left reference.
    """
    height, width = disparity_px.shape
    map_x = np.arange(width, dtype=np.float32)[None, :] - disparity_px.astype(np.float32)
    map_y = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], (height, width))
    warped = cv2.remap(right_bgr, map_x, np.ascontiguousarray(map_y), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    diff = channel_mean(cv2.absdiff(left_bgr, warped)) * (1.0 / 255.0)
    return cv2.blur(diff, (ERROR_WINDOW_PX, ERROR_WINDOW_PX))


def row_candidates(disparity_px: np.ndarray, valid: np.ndarray, interpolate: bool = True) -> np.ndarray:
    """(2, H, W) float32 px, [nearer row neighbour, interpolation across the hole]; 0 on a row without any
    measured pixel (the ``candidates`` feature where no background surface can be fitted).

    Args:
        disparity_px: (H, W) float32 px; read where ``valid``.
        valid: (H, W) bool, the measured pixels.
        interpolate: False: leave the second plane unset (the caller replaces it; saves its arithmetic).

    Example:
        >>> d = np.array([[4.0, 0, 0, 10.0, 0]], np.float32)
        >>> row_candidates(d, d > 0)[:, 0].tolist()  # a hole between 4 and 10, then one open to the right
        [[4.0, 10.0, 10.0, 10.0, 10.0], [4.0, 6.0, 8.0, 10.0, 10.0]]
    """
    height, width = disparity_px.shape
    left_col, right_col = row_neighbours(valid)
    has_left, has_right = left_col >= 0, right_col < width
    from_left, from_right = row_values(disparity_px, left_col), row_values(disparity_px, right_col)
    # one-sided holes take the side they have; a row without any measurement gets 0
    from_left = np.where(has_left, from_left, np.where(has_right, from_right, np.float32(0.0)))
    from_right = np.where(has_right, from_right, from_left)
    out = np.empty((2, height, width), np.float32)
    np.maximum(from_left, from_right, out=out[0])  # the nearer neighbour
    if not interpolate:
        return out
    span = np.maximum(right_col - left_col, 1)
    t = np.where(has_left & has_right, (np.arange(width, dtype=np.int32) - left_col) / span, 0.0)
    out[1] = from_left + t * (from_right - from_left)  # float64 arithmetic, rounded once
    return out


SURFACE_STEP_PX = 4  # the surface is fitted on every 4th row and column of the measured pixels (~2 ms at 180x264)
SURFACE_PLANE_INLIERS = 0.5  # a plane with fewer inliers gives way to a quadratic (Middlebury's 0.27; rig walls 0.6-0.8)


def surface_candidate(disparity_px: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
    """(H, W) float32 px: the dominant background surface of the measured disparity, evaluated everywhere:
    a RANSAC plane where one explains at least :data:`SURFACE_PLANE_INLIERS` of the measured pixels, else a
    quadratic (:func:`mirrorstereo.segment.background.fit_background_surface`); None without enough pixels.

    A hole whose row neighbours are wrong (the view's periphery, where the true match lies outside the other
    view and the matcher's last measured pixels are mismatches) still lies on the background surface.
    """
    from mirrorstereo.segment.background import fit_background_surface

    sparse = np.zeros(valid.shape, bool)
    sparse[::SURFACE_STEP_PX, ::SURFACE_STEP_PX] = True
    fit = dict(hypotheses=64, samples=1000)
    surface = fit_background_surface(disparity_px, valid & sparse, order=1, **fit)
    if surface is not None and surface.inlier_fraction < SURFACE_PLANE_INLIERS:
        surface = fit_background_surface(disparity_px, valid & sparse, order=2, inlier_px=2.0, **fit) or surface
    return None if surface is None else surface.evaluate(disparity_px.shape).astype(np.float32)


def network_inputs(left_bgr: np.ndarray, right_bgr: np.ndarray, filled: Disparity, measured_valid: np.ndarray,
                   names: Iterable[str] = FEATURES) -> dict[str, np.ndarray]:
    """The refinement's inputs for one rectified pair.

    Args:
        left_bgr, right_bgr: (H, W, 3) uint8 BGR rectified views.
        filled: the classical disparity after hole filling (its ``disparity_px`` is used where
            ``filled.valid``, 0 elsewhere).
        measured_valid: (H, W) bool, the matcher's own valid mask (before filling).
        names: the features to compute (a subset of :data:`FEATURES`).

    Returns:
        {name: (1, C, H, W) float32 array}, C = 3 for ``left``, 2 for ``candidates``, else 1.

    Raises:
        InputError: an unknown feature name.
        ShapeError: the views, disparity and mask do not share one (H, W).
    """
    names = tuple(names)
    unknown = sorted(set(names) - set(FEATURES))
    if unknown:
        raise InputError(f"refinement inputs: unknown feature(s) {unknown}; known: {list(FEATURES)}")
    check_shape(left_bgr, ("H", "W", 3), "left_bgr")
    size = left_bgr.shape[:2]
    check_shape(right_bgr, size + (3,), "right_bgr")
    check_shape(measured_valid, size, "measured_valid")
    disparity = np.where(filled.valid, filled.disparity_px, 0.0).astype(np.float32)
    check_shape(disparity, size, "disparity_px")
    out: dict[str, np.ndarray] = {}
    if "left" in names:
        out["left"] = np.multiply(left_bgr[:, :, ::-1].transpose(2, 0, 1)[None], np.float32(1.0 / 255.0),
                                  dtype=np.float32)
    if "disparity" in names:
        out["disparity"] = disparity[None, None]
    if "valid" in names:
        out["valid"] = np.asarray(measured_valid, dtype=np.float32)[None, None]
    if "error" in names:
        out["error"] = warp_error(left_bgr, right_bgr, disparity)[None, None]
    if "candidates" in names:
        measured = np.asarray(measured_valid, dtype=bool)
        surface = surface_candidate(disparity, measured)
        # [nearer neighbour, background surface]; the interpolation where no surface could be fitted
        candidates = row_candidates(disparity, measured, interpolate=surface is None)
        if surface is not None:
            candidates[1] = np.where(measured, disparity, surface)
        out["candidates"] = candidates[None]
    return out
