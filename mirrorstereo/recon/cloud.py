"""Disparity -> depth -> 3D points in the rectified left camera frame, and coloured point clouds.

Two depth models, both from :mod:`mirrorstereo.rig.depth` (the only place a depth formula lives):

* ``pinhole``: the calibrated rectified pair, Z = f B / (d_matched + offset), with f = ``calib.focal_px``,
  B = ``calib.baseline_mm`` and offset = ``calib.disparity_offset_px`` (what ``Q`` encodes).
* ``mirror``: the seed paper's mirror-rig formula with k = ``rig.edge_distance_mm``, F the mirrors' focal
  length, λ = ``rig.camera.focal_mm`` and δX = ``calib.baseline_mm``. Its d is a disparity *on the sensor*,
  mm. A rectified view is a virtual camera whose focal length ``calib.focal_px`` stands for the lens's
  λ, so one rectified pixel spans λ / f_px mm of that virtual sensor (not the real sensor's pixel pitch:
  rectification rescales the image); d_mm = (d_matched + offset) λ / f_px. With this scale the
  formula's small-disparity term is k F / (2 (k + F)(k + 2F)) times the pinhole's λ δX / d, so on the
  default rig it is far from the calibrated depth: the formula is kept for comparison, not as the default.

* ``traced``: the physical rig fitted to the calibration boards (``calib.traced``): each match's two rays
  traced off the mirrors and triangulated (:mod:`mirrorstereo.recon.traced`); Z of the meeting point. A
  convex mirror's view has no single centre of projection, so the pinhole model's depth drifts away from
  the boards' depths (default rig: +0.4 % near, -0.3 % at 850-1070 mm); the traced depth does not.

Points (rectified left camera frame, mm; u, v pixel centres at integer coordinates): through the pinhole,
X = (u - cx) Z / fx, Y = (v - cy) Z / fy, Z (fx, fy, cx, cy from the left view's ``P_rect``); with the
``traced`` model, at Z on the pixel's own traced ray, so that a point is the one the two rays triangulate
(the pinhole ray of a convex mirror's view is off the traced one by 0.34 mm at the objects' depths, median,
0.84 at the 90th percentile, against 0.13 and 0.25 mm for the traced rays: rendered seeds 200-209, each
pixel's physical point placed at its own depth).

Example:
    >>> import numpy as np
    >>> from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
    >>> P = np.array([[500.0, 0, 40, 0], [0, 500.0, 30, 0], [0, 0, 1, 0]])
    >>> P_right = P.copy(); P_right[0, 2] = 45.0; P_right[0, 3] = -500.0 * 80  # offset 5 px, B 80 mm
    >>> view = lambda m, P: ViewCalibration(m, np.eye(3), np.zeros(5), np.eye(3), P)
    >>> calib = RigCalibration((100, 80), (80, 60), view(1, P), view(0, P_right), np.eye(3),
    ...                        np.array([-80.0, 0, 0]), np.eye(4))
    >>> depth = depth_from_disparity(np.full((60, 80), 15.0, np.float32), np.ones((60, 80), bool), calib)
    >>> float(depth[0, 0])  # 500 * 80 / (15 + 5)
    2000.0
    >>> points_from_depth(depth, calib)[30, 50].tolist()  # (50 - 40) * 2000 / 500
    [40.0, 0.0, 2000.0]
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mirrorstereo.check import ConfigError, InputError, ValueRangeError, check_positive, check_shape
from mirrorstereo.recon.traced import left_rays, points_on_rays, traced_depth
from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.depth import depth_mirror, depth_pinhole, disparity_pinhole
from mirrorstereo.rig.spec import RigSpec

DepthModel = Literal["pinhole", "mirror", "traced"]
DEPTH_MODELS = ("pinhole", "mirror", "traced")

# Nearest depth from the rectified left camera that the shipped commands search by default, mm. The
# default rig's scenes put object centres 300 mm and more from the mirrors' edge, and an object's front
# comes up to its half extent nearer: over the random acceptance scenes of seeds 0-9, 100-129 and 200-299
# (420 objects) the nearest surface is 332 mm away (seed 239's sphere), 4 fronts lie nearer than 353 mm
# and 27 nearer than 405 mm. On the default rig 330 mm gives a range of 0..111 px, which reaches 313 mm
# (max_disparity_px rounds up to a multiple of 16).
NEAR_MM = 330.0


def max_disparity_px(calib: RigCalibration, near_mm: float | None = None, multiple: int = 16) -> int:
    """Largest matched disparity a point ``near_mm`` (None: :data:`NEAR_MM`) from the left camera shows,
    rounded up to one below a multiple of ``multiple``.

    f B / near - offset (px), rounded up so that the search range 0..max, both ends included, holds a
    multiple of ``multiple`` disparities: SGBM's numDisparities (a multiple of 16) then wastes nothing.
    (Rounding the maximum itself up to 16 k searched 16 k + 1 values, which SGBM rounds to 16 (k + 1): a
    sixth to a third more work for nothing at the shipped ranges.)

    Example:
        >>> from types import SimpleNamespace
        >>> max_disparity_px(SimpleNamespace(focal_px=534.4, baseline_mm=82.0, disparity_offset_px=29.0), 400.0)
        95
    """
    near_mm = NEAR_MM if near_mm is None else near_mm
    check_positive(near_mm, "near_mm")
    true_px = float(disparity_pinhole(np.array(near_mm), calib.focal_px, calib.baseline_mm))
    needed = true_px - calib.disparity_offset_px
    if not needed > 0:
        # beyond f B / offset even the nearest point has a matched disparity <= 0
        raise ValueRangeError(f"near_mm: expected a depth below f B / offset = "
                              f"{calib.focal_px * calib.baseline_mm / calib.disparity_offset_px:.0f} mm, got {near_mm}")
    return int(multiple * math.ceil((needed + 1) / multiple)) - 1


def sensor_pitch_mm(calib: RigCalibration, rig: RigSpec) -> float:
    """Width of one rectified pixel on the virtual sensor whose focal length is the lens's λ, mm/px."""
    return rig.camera.focal_mm / calib.focal_px


def mirror_focal_mm(rig: RigSpec) -> float:
    """F of the rig's mirrors, mm (the formula assumes two equal mirrors).

    Raises:
        ConfigError: a planar mirror (F infinite: the formula carries no depth) or unequal mirrors.
    """
    focal = [m.focal_mm for m in rig.mirrors]
    if not all(math.isfinite(f) for f in focal):
        raise ConfigError(f"rig {rig.name!r}: the mirror formula needs convex mirrors, got a planar one")
    if not math.isclose(focal[0], focal[1], rel_tol=1e-6):
        raise ConfigError(f"rig {rig.name!r}: the mirror formula needs two equal mirrors, got F = {focal}")
    return focal[0]


def depth_from_disparity(disparity_px: np.ndarray, valid: np.ndarray, calib: RigCalibration,
                         model: DepthModel = "pinhole", rig: RigSpec | None = None) -> np.ndarray:
    """Depth of every valid pixel of the rectified left view.

    Args:
        disparity_px: (H, W) float matched disparity, px (the matcher's: true = matched + offset).
        valid: (H, W) bool.
        calib: the rectified pair (f, B, offset).
        model: ``pinhole``, ``mirror`` or ``traced`` (see the module docstring).
        rig: the physical rig; required by ``mirror`` (k, F, λ).

    Returns:
        (H, W) float32 Z in the rectified left camera frame, mm; NaN where invalid or where the true
        disparity is not positive.

    Raises:
        ShapeError: shapes differ. ConfigError: unknown model, ``mirror`` without a (convex) rig, or
        ``traced`` without a rig fit in ``calib``.
    """
    check_shape(disparity_px, ("H", "W"), "disparity_px")
    check_shape(valid, disparity_px.shape, "valid")
    true_px = np.where(valid, np.asarray(disparity_px, np.float64) + calib.disparity_offset_px, np.nan)
    if model == "pinhole":
        depth = depth_pinhole(true_px, calib.focal_px, calib.baseline_mm)
    elif model == "mirror":
        if rig is None:
            raise ConfigError("depth model 'mirror' needs the rig spec (k, F, lens focal length)")
        d_mm = true_px * sensor_pitch_mm(calib, rig)
        with np.errstate(invalid="ignore"):
            d_mm = np.where(d_mm > 0, d_mm, np.nan)  # the formula's own NaN for d <= 0
        depth = depth_mirror(d_mm, rig.edge_distance_mm, mirror_focal_mm(rig), rig.camera.focal_mm,
                             calib.baseline_mm)
    elif model == "traced":
        with np.errstate(invalid="ignore"):
            depth = traced_depth(np.where(true_px > 0, true_px, np.nan), calib)
    else:
        raise ConfigError(f"depth model: expected one of {DEPTH_MODELS}, got {model!r}")
    return depth.astype(np.float32)


def points_from_depth(depth_mm: np.ndarray, calib: RigCalibration, model: DepthModel = "pinhole") -> np.ndarray:
    """(H, W, 3) float32 points (X, Y, Z) of a depth map, rectified left camera frame, mm; NaN where Z is.

    Args:
        depth_mm: (H, W) float Z, mm, NaN where unknown.
        calib: gives fx, fy, cx, cy of the rectified left view (``left.P_rect``), and with ``traced`` its rays.
        model: the depth model the depth came from: ``traced`` puts each point on its pixel's traced left ray
            (:func:`~mirrorstereo.recon.traced.left_rays`; the pinhole ray where a pixel has none), the
            others on the pinhole's.

    Raises:
        ConfigError: ``traced`` without a rig fit. ShapeError: ``traced`` and not the rectified size.
    """
    if model == "traced":
        width, height = calib.rectified_size
        check_shape(depth_mm, (height, width), "depth_mm (the calibration's rectified size)")
        return points_on_rays(depth_mm, *left_rays(calib))
    P = calib.left.P_rect
    return points_from_pinhole(depth_mm, (P[0, 0], P[1, 1], P[0, 2], P[1, 2]))


def default_depth_model(calib: RigCalibration) -> DepthModel:
    """The depth model the commands and the edge pipeline take unless told: ``traced`` where the calibration
    has a rig fit (``calib.traced``), else ``pinhole``.

    Example:
        >>> from types import SimpleNamespace
        >>> default_depth_model(SimpleNamespace(traced=None)), default_depth_model(SimpleNamespace(traced=object()))
        ('pinhole', 'traced')
    """
    return "traced" if calib.traced is not None else "pinhole"


def pixel_rays(calib: RigCalibration, model: DepthModel = "pinhole") -> tuple[np.ndarray, np.ndarray]:
    """Each rectified left pixel's ray as :func:`points_from_depth` places its points: (offset (H, W, 3),
    slope (H, W, 3)) float32, the point at depth Z being offset + Z slope, mm; (H, W) the rectified size.

    ``traced``: the traced rays (:func:`~mirrorstereo.recon.traced.left_rays`); the others: the pinhole's,
    offset 0 and slope ((u - cx) / fx, (v - cy) / fy, 1).

    Example:
        >>> from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
        >>> K = np.array([[100.0, 0, 40], [0, 100, 30], [0, 0, 1]])
        >>> P = np.hstack([K, np.zeros((3, 1))])
        >>> view = ViewCalibration(mirror=0, K=K, dist=np.zeros(5), R_rect=np.eye(3), P_rect=P)
        >>> calib = RigCalibration((80, 60), (80, 60), view, view, np.eye(3), [-100.0, 0, 0], np.eye(4))
        >>> offset, slope = pixel_rays(calib)
        >>> depth = np.full((60, 80), 500.0, np.float32)
        >>> bool(np.allclose(offset + depth[..., None] * slope, points_from_depth(depth, calib)))
        True
    """
    if model == "traced":
        return left_rays(calib)
    P = calib.left.P_rect
    width, height = calib.rectified_size
    return pinhole_rays((float(P[0, 0]), float(P[1, 1]), float(P[0, 2]), float(P[1, 2])), (height, width))


@functools.lru_cache(maxsize=4)
def pinhole_rays(intrinsics_px: tuple[float, float, float, float],
                 shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A pinhole view's rays as :func:`pixel_rays` gives them: (offset (H, W, 3) zeros, slope (H, W, 3)
    ((u - cx) / fx, (v - cy) / fy, 1)) float32, for ``intrinsics_px`` (fx, fy, cx, cy) and ``shape`` (H, W);
    made once per view and read only."""
    slope = points_from_pinhole(np.ones(shape, np.float32), intrinsics_px)
    offset = np.zeros_like(slope)
    for array in (offset, slope):
        array.setflags(write=False)
    return offset, slope


def points_from_pinhole(depth_mm: np.ndarray, intrinsics_px: tuple[float, float, float, float]) -> np.ndarray:
    """(H, W, 3) float32 points (X, Y, Z) of a depth map through a pinhole view, mm; NaN where Z is.

    Args:
        depth_mm: (H, W) float Z, mm, NaN where unknown.
        intrinsics_px: (fx, fy, cx, cy) of the view, px.

    Example:
        >>> depth = np.array([[np.nan, 1000.0]], np.float32)      # one row: no depth, then 1 m
        >>> points_from_pinhole(depth, (500.0, 500.0, 0.0, 0.0))[0, 1].tolist()
        [2.0, 0.0, 1000.0]
    """
    check_shape(depth_mm, ("H", "W"), "depth_mm")
    fx, fy, cx, cy = (float(x) for x in intrinsics_px)
    height, width = depth_mm.shape
    u = (np.arange(width, dtype=np.float64) - cx) / fx
    v = (np.arange(height, dtype=np.float64) - cy) / fy
    z = np.asarray(depth_mm, np.float64)
    return np.stack([u[None, :] * z, v[:, None] * z, z], axis=-1).astype(np.float32)


@dataclass(frozen=True, eq=False)
class PointCloud:
    """Coloured 3D points of the rectified left view.

    Attributes:
        points_mm: (N, 3) float32 (X, Y, Z), rectified left camera frame, mm.
        colors_bgr: (N, 3) uint8 BGR from the rectified left view.
        pixel: (N, 2) int32 (u, v) = (column, row) of each point in the rectified left view.
        label: (N,) int32 object label of each point (0 background, 1.. objects), or None.
    """

    points_mm: np.ndarray
    colors_bgr: np.ndarray
    pixel: np.ndarray
    label: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.points_mm)
        for name, shape, dtype in (("points_mm", (n, 3), np.float32), ("colors_bgr", (n, 3), np.uint8),
                                   ("pixel", (n, 2), np.int32)):
            value = getattr(self, name)
            check_shape(value, shape, name)
            if value.dtype != dtype:
                raise InputError(f"{name}: expected dtype {np.dtype(dtype)}, got {value.dtype}")
        if self.label is not None:
            check_shape(self.label, (n,), "label")

    def __len__(self) -> int:
        return len(self.points_mm)


def point_cloud(points_mm: np.ndarray, left_bgr: np.ndarray, labels: np.ndarray | None = None,
                mask: np.ndarray | None = None) -> PointCloud:
    """The finite points of a (H, W, 3) point map, coloured from the left view, in row-major pixel order.

    Args:
        points_mm: (H, W, 3) float points, NaN where none (:func:`points_from_depth`).
        left_bgr: (H, W, 3) uint8 BGR rectified left view.
        labels: optional (H, W) int labels carried to each point.
        mask: optional (H, W) bool, further restricts the points (e.g. objects only: ``labels > 0``).
    """
    check_shape(points_mm, ("H", "W", 3), "points_mm")
    check_shape(left_bgr, points_mm.shape, "left_bgr")
    keep = finite_points(points_mm)
    if mask is not None:
        check_shape(mask, points_mm.shape[:2], "mask")
        keep &= mask
    if labels is not None:
        check_shape(labels, points_mm.shape[:2], "labels")
    # a gather by flat index in row-major order (np.take along axis 0 of the (H W, 3) views: boolean
    # indexing of the (H, W, 3) maps and isfinite(...).all(-1) took 2 of the edge path's 20 ms at 180x264)
    height, width = keep.shape
    index = np.flatnonzero(keep)
    pixel = np.empty((len(index), 2), np.int32)
    np.divmod(index, width, out=(pixel[:, 1], pixel[:, 0]), casting="unsafe")
    label = None if labels is None else np.take(labels.ravel(), index).astype(np.int32, copy=False)
    points = np.take(np.asarray(points_mm).reshape(-1, 3), index, axis=0).astype(np.float32, copy=False)
    colors = np.take(np.ascontiguousarray(left_bgr).reshape(-1, 3), index, axis=0).astype(np.uint8, copy=False)
    return PointCloud(points, colors, pixel, label)


def finite_points(points_mm: np.ndarray) -> np.ndarray:
    """(H, W) bool: where all three coordinates of a (H, W, 3) point map are finite.

    (Three strided isfinite calls; ``np.isfinite(points).all(axis=-1)`` reduces along the short last axis
    and is 15x slower.)
    """
    return np.isfinite(points_mm[..., 0]) & np.isfinite(points_mm[..., 1]) & np.isfinite(points_mm[..., 2])
