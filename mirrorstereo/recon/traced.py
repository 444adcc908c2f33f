"""The ``traced`` depth model: each matched pair of rectified pixels back to its two physical rays.

A rectified pixel goes back through its view's rectification and distortion to a raw camera pixel; the
fitted rig (:class:`~mirrorstereo.rig.calibration.TracedRig`) traces that pixel's ray to its mirror and
reflects it; the two reflected rays of a match meet (closest approach, midpoint) at the point. Unlike the
pinhole model's Z = f B / d, nothing assumes that a convex mirror's view has one centre of projection, so
the depth stays right away from the calibration boards' depths.

Example:
    >>> import numpy as np
    >>> target = np.array([[10.0, 0.0, 80.0]])
    >>> o0, o1 = np.zeros((1, 3)), np.array([[60.0, 0.0, 0.0]])
    >>> unit = lambda v: v / np.linalg.norm(v, axis=1, keepdims=True)
    >>> triangulate_rays(o0, unit(target - o0), o1, unit(target - o1)).round(6).tolist()
    [[10.0, 0.0, 80.0]]
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from mirrorstereo.check import ConfigError, check_shape
from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
from mirrorstereo.sim.raytrace import trace_camera_rays


def triangulate_rays(o0: np.ndarray, d0: np.ndarray, o1: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Midpoint of the closest approach of rays (o0, d0) and (o1, d1), each (N, 3) mm (d of unit length).

    Returns (N, 3) mm; NaN for parallel rays.
    """
    w = o0 - o1
    b = np.sum(d0 * d1, axis=-1)
    d = np.sum(d0 * w, axis=-1)
    e = np.sum(d1 * w, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        den = 1.0 - b * b
        den = np.where(den > 1e-12, den, np.nan)
        s = (b * e - d) / den
        t = (e - b * d) / den
    return 0.5 * ((o0 + s[:, None] * d0) + (o1 + t[:, None] * d1))


def raw_pixels(calib: RigCalibration, view: ViewCalibration, rectified_px: np.ndarray) -> np.ndarray:
    """Raw camera pixels (N, 2) of rectified pixels (N, 2) of ``view`` (its own ``P_rect``): through the
    rectifying rotation and the view's distortion, then un-flipped (u = W - 1 - u')."""
    P = view.P_rect
    xy = np.stack([(rectified_px[:, 0] - P[0, 2]) / P[0, 0], (rectified_px[:, 1] - P[1, 2]) / P[1, 1]], axis=1)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ view.R_rect  # R_rect^T applied to each row
    uv, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), view.K, view.dist)
    uv = uv.reshape(-1, 2)
    uv[:, 0] = calib.frame_size[0] - 1 - uv[:, 0]
    return uv


def check_fit(calib: RigCalibration) -> None:
    """Raise ConfigError unless ``calib`` has a rig fit (the traced model's geometry)."""
    if calib.traced is None:
        raise ConfigError("depth model 'traced' needs a calibration with a rig fit (mirrorstereo calibrate "
                          "--fit-rig RIG)")


def _view_rays(calib: RigCalibration, view: ViewCalibration, rectified_px: np.ndarray):
    """(origin, direction) (N, 3) world mm of rectified pixels (N, 2) of ``view``; NaN off its own mirror."""
    origin, direction, _, _, mirror = trace_camera_rays(calib.traced.rig, raw_pixels(calib, view, rectified_px))
    direction[mirror != view.mirror] = np.nan
    return origin, direction


def _to_rectified_left(calib: RigCalibration, world: np.ndarray) -> np.ndarray:
    return (world @ calib.traced.R.T + calib.traced.t) @ calib.left.R_rect.T


def traced_points_at(calib: RigCalibration, left_px: np.ndarray, true_disparity_px: np.ndarray) -> np.ndarray:
    """Points (N, 3) of matches at rectified left pixels ``left_px`` (N, 2) with true disparities (N,) px
    (matched + ``calib.disparity_offset_px``), rectified left camera frame, mm; NaN where a ray misses its
    own mirror.

    Raises:
        ConfigError: the calibration has no rig fit.
    """
    check_fit(calib)
    left_px = np.asarray(left_px, dtype=np.float64)
    # the right view's P_rect holds the disparity offset: its pixel u - d_matched has x = (u - cx - d) / f
    right_px = np.stack([left_px[:, 0] - true_disparity_px + calib.disparity_offset_px, left_px[:, 1]], axis=1)
    world = triangulate_rays(*_view_rays(calib, calib.left, left_px), *_view_rays(calib, calib.right, right_px))
    return _to_rectified_left(calib, world)


RAY_CHUNK = 16384  # pixels traced at once by ray_tables


def ray_tables(calib: RigCalibration) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reflected ray of every rectified pixel of both views (traced afresh: the depth model keeps them in
    the rectified left frame instead, :func:`_rectified_ray_tables`).

    Returns:
        (left origin, left direction, right origin, right direction), each (H, W, 3) float64, world mm
        (H, W the rectified size); NaN where a pixel's ray misses its own mirror.
    """
    check_fit(calib)
    width, height = calib.rectified_size
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    px = np.stack([u.ravel(), v.ravel()], axis=1)
    tables = []
    for view in (calib.left, calib.right):
        # traced in chunks: the tracer's temporaries over all 190 000 pixels of a full view at once took the
        # edge runtime's peak resident set up by about 50 MB
        chunks = [_view_rays(calib, view, px[start:start + RAY_CHUNK]) for start in range(0, len(px), RAY_CHUNK)]
        tables += [np.concatenate(part).reshape(height, width, 3) for part in zip(*chunks)]
    return tuple(tables)


@functools.lru_cache(maxsize=4)
def _rectified_ray_tables(calib: RigCalibration) -> tuple[np.ndarray, ...]:
    """:func:`ray_tables` in the rectified left camera frame, flattened by component, once per calibration:
    (left origin, left direction, right origin, right direction), each (3, H W) float64 mm (H, W the
    rectified size)."""
    check_fit(calib)
    rotation = calib.left.R_rect @ calib.traced.R  # world -> rectified left, as _to_rectified_left
    shift = calib.left.R_rect @ np.asarray(calib.traced.t, np.float64)
    left_o, left_d, right_o, right_d = ray_tables(calib)
    out = []
    for table, moved in ((left_o, True), (left_d, False), (right_o, True), (right_d, False)):
        rays = table.reshape(-1, 3) @ rotation.T + (shift if moved else 0.0)
        out.append(np.ascontiguousarray(rays.T))
    return tuple(out)


def traced_depth(true_disparity_px: np.ndarray, calib: RigCalibration) -> np.ndarray:
    """(H, W) float64 depth Z of a disparity map of the rectified left view, rectified left camera frame, mm:
    each match's two reflected rays (:func:`ray_tables`, carried into that frame once) met at the midpoint of
    their closest approach.

    A right pixel between two columns takes the linear blend of their rays (the rays turn smoothly: on the
    default rig the depth is within 0.01 % of the one traced at the sub-pixel itself, median 5e-7, 20000
    random matches). About 7 ms for the 190 000 pixels of 528x360 on 2 cores (per component, on the rays
    already in the rectified frame; placing whole (N, 3) points in the world frame and carrying them over
    took 42 ms).

    Args:
        true_disparity_px: (H, W) true disparity, px (matched + ``calib.disparity_offset_px``), NaN where none;
            (H, W) = the calibration's rectified size.
        calib: a calibration with a rig fit (``calib.traced``).

    Returns NaN where there is no disparity, where the right pixel falls outside the right view, or where a
    ray misses its own mirror.

    Raises:
        ConfigError: the calibration has no rig fit. ShapeError: not the rectified size.
    """
    check_fit(calib)
    width, height = calib.rectified_size
    check_shape(true_disparity_px, (height, width), "true_disparity_px (the calibration's rectified size)")
    left_o, left_d, right_o, right_d = _rectified_ray_tables(calib)
    disparity = np.asarray(true_disparity_px, np.float64).ravel()
    out = np.full(height * width, np.nan)
    at = np.flatnonzero(np.isfinite(disparity))
    column = at % width - (disparity[at] - calib.disparity_offset_px)  # the match, right view pixels
    inside = (column >= 0) & (column <= width - 1)
    at, column = at[inside], column[inside]
    first = np.minimum(np.floor(column).astype(np.intp), width - 2)
    w = column - first
    right = at - at % width + first  # the flat index of the right pixel left of the match
    def take(table: np.ndarray, index: np.ndarray) -> np.ndarray:
        return np.take(table, index, axis=1)

    def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->j", a, b)

    o0, d0 = take(left_o, at), take(left_d, at)
    o1 = (1 - w) * take(right_o, right) + w * take(right_o, right + 1)
    d1 = (1 - w) * take(right_d, right) + w * take(right_d, right + 1)
    d1 /= np.sqrt(dot(d1, d1))
    # triangulate_rays's midpoint of closest approach, only its Z
    gap = o0 - o1
    b, d, e = dot(d0, d1), dot(d0, gap), dot(d1, gap)
    with np.errstate(divide="ignore", invalid="ignore"):
        den = 1.0 - b * b
        den = np.where(den > 1e-12, den, np.nan)
        s = (b * e - d) / den
        t = (e - b * d) / den
    out[at] = 0.5 * ((o0[2] + s * d0[2]) + (o1[2] + t * d1[2]))
    return out.reshape(height, width)


@functools.lru_cache(maxsize=4)
def left_rays(calib: RigCalibration) -> tuple[np.ndarray, np.ndarray]:
    """The left view's traced ray of every rectified pixel, as its point at depth Z: offset + Z slope, in the
    rectified left camera frame (so the offset's Z is 0 and the slope's 1, and Z is kept exactly).

    Where a pixel's ray misses its own mirror, the pinhole ray of ``P_rect`` stands in (offset 0, slope
    ((u - cx) / fx, (v - cy) / fy, 1)): those pixels have no traced depth anyway.

    Returns:
        (offset (H, W, 3) float32 mm, slope (H, W, 3) float32 mm per mm of depth), read only (cached); (H, W)
        the rectified size.

    Raises:
        ConfigError: the calibration has no rig fit.
    """
    width, height = calib.rectified_size
    # views of the cached tables, read only below
    origin, direction = (table.T.reshape(height, width, 3) for table in _rectified_ray_tables(calib)[:2])
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = direction / direction[..., 2:]
        offset = origin - origin[..., 2:] * slope
    from mirrorstereo.recon.cloud import points_from_pinhole  # here: cloud imports this module

    P = calib.left.P_rect
    pinhole = points_from_pinhole(np.ones((height, width)), (P[0, 0], P[1, 1], P[0, 2], P[1, 2]))  # Z = 1
    missing = ~(np.isfinite(offset).all(axis=-1) & np.isfinite(slope).all(axis=-1))
    offset[missing], slope[missing] = 0.0, pinhole[missing]
    offset[..., 2], slope[..., 2] = 0.0, 1.0
    out = offset.astype(np.float32), slope.astype(np.float32)
    for array in out:  # cached: read only
        array.setflags(write=False)
    return out


def points_on_rays(depth_mm: np.ndarray, offset_mm: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 points at depths ``depth_mm`` (H, W) on per-pixel rays X = ``offset_mm`` + Z ``slope``
    (each (H, W, 3), :func:`left_rays`), mm; NaN where Z is.

    Example:
        >>> offset = np.array([[[1.0, 0.0, 0.0]]]); slope = np.array([[[0.5, -0.25, 1.0]]])
        >>> points_on_rays(np.array([[400.0]]), offset, slope).tolist()
        [[[201.0, -100.0, 400.0]]]
    """
    depth = np.asarray(depth_mm, np.float32)[..., None]
    return (offset_mm + depth * slope).astype(np.float32)
