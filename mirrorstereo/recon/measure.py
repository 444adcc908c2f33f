"""Per-object measurements from a point map and a label image: distance, visible area, volume, box.

* **distance**: |centroid| of the object's points, i.e. the distance of their mean from the rectified left
  camera's centre, mm.
* **visible surface area**: the depth map triangulated (in the pipeline, the object's smoothed and
  rim-completed surface, :mod:`mirrorstereo.recon.surface`, not its raw measured depth), two triangles per
  2x2 pixel block whose four pixels all belong to the object and have a depth, unless the block spans a
  depth jump: a depth step
  along one of the block's edges larger than a surface inclined ``max_slope_deg`` to the image plane
  makes over one pixel (tan(max_slope_deg) Z / f) is, in a depth map, a jump between surfaces (or a
  surface too oblique to measure), and its block carries no area. The test uses depth steps, not the
  triangles' normals: on matched (noisy) or resampled surfaces the normals of single triangles scatter.
  Blocks without four depths (matcher holes) are made up for by their neighbourhood: each takes the
  Gaussian-weighted (``fill_sigma_px``) mean area of the object's measured blocks around it. Most holes
  lie along the silhouette (a third of the outermost blocks, the occluded left limb and the matcher's
  rim), where a curved object's surface is steepest and its blocks largest; the object's mean block,
  which made up for them before, is smaller (on development seeds 100-109, with the true labels: median
  area error 6.6 % with the mean block, 4.2 % with the local one).
* **volume**, closed against the background: (Z_bg - Z) integrated over the object's footprint, each
  pixel with its area at the object's depth, (Z / fx)(Z / fy): sum (Z_bg - Z) Z^2 / (fx fy), Z_bg the
  supporting background surface behind the pixel. It is the visible surface extruded along the lines of
  sight to the wall, each pixel with its footprint at the object (a prism, not the widening pyramid, which would add
  the perspective flare of the hidden space behind the object). For a box standing against the wall,
  face on, it is exactly the box's volume; for an object in front of the wall, the object plus the free
  space it hides. The convex hull of the visible points was the alternative: it sees only the front of
  an object (about half a sphere), and one stray point or the matching noise inflates it, so it is not
  used. Footprint pixels without depth take the mean of the others.
* **3D box**: axis-aligned in the rectified left camera frame, from the ``box_quantile`` and
  ``1 - box_quantile`` quantiles of the points (a few stray points at an object's rim do not stretch it).

Example:
    >>> import numpy as np
    >>> v, u = np.mgrid[0:40, 0:50].astype(np.float64)
    >>> depth = np.full((40, 50), 1000.0)                     # a wall 1000 mm away ...
    >>> depth[10:30, 10:30] = 900.0                           # ... a 20 x 20 px plate 100 mm in front
    >>> f = 500.0
    >>> points = np.stack([(u - 25) * depth / f, (v - 20) * depth / f, depth], -1)
    >>> labels = np.zeros((40, 50), np.int32); labels[10:30, 10:30] = 1
    >>> (m,) = measure_objects(points, labels, (f, f), np.full((40, 50), 1000.0))
    >>> round(m.area_mm2), round(19 * 1.8 * 19 * 1.8)      # 19 x 19 blocks of 1.8 mm pixels
    (1170, 1170)
    >>> round(m.volume_mm3 / 1e3), round(20 * 1.8 * 20 * 1.8 * 100 / 1e3)  # a 36 x 36 x 100 mm prism
    (130, 130)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mirrorstereo.check import ValueRangeError, check_shape
from mirrorstereo.match.disparity import Disparity
from mirrorstereo.match.subpixel import correct_pixel_locking
from mirrorstereo.recon.cloud import (DepthModel, depth_from_disparity, finite_points, pixel_rays,
                                      points_from_depth)
from mirrorstereo.recon.cylinders import CylinderConfig
from mirrorstereo.recon.faces import FacesConfig, faces_surface
from mirrorstereo.recon.surface import SurfaceConfig, object_surface
from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.segment import WatershedConfig, segment_objects, view_data_mask


@dataclass(frozen=True)
class MeasureConfig:
    """Settings of :func:`measure_objects`.

    Attributes:
        max_slope_deg: surfaces inclined more than this to the image plane (along a pixel row or column)
            count as depth jumps and carry no area, degrees in (0, 90).
        box_quantile: the 3D box spans these quantiles of the points on each axis, in [0, 0.5).
        min_points: objects with fewer points with a depth get NaN measurements.
        fill_sigma_px: a block without four depths takes the mean area of the object's measured blocks
            weighted by a Gaussian of this sigma around it, px (0: the object's mean block). On
            development seeds 100-109 the median area error was 4.1 % with 1.5 px (1 and 2 px alike),
            5.9 % with the object's mean block.
        surface: the area is triangulated on each object's smoothed, rim-completed surface
            (:func:`~mirrorstereo.recon.surface.object_surface`, these settings); None: on its measured
            points. Distance, volume and box stay on the measured points.
        faces: where an object's measured points lie on a few planes meeting at large angles (a box), its
            area is triangulated on those planes instead (:func:`~mirrorstereo.recon.faces.faces_surface`,
            these settings); None: every object on ``surface``. Read only with ``surface`` set.
        cylinders: where the points of an object the faces did not take make a cap and a round side, its
            area is triangulated on the fitted cylinder (:mod:`~mirrorstereo.recon.cylinders`, these
            settings); None: those objects on ``surface``. Read only with ``surface`` set.
        pixel_locking: the objects' disparity gets :func:`~mirrorstereo.match.correct_pixel_locking` before
            their depth (all their measurements).
        wall_plane_band, wall_plane_share: the volumes close against a plane fitted in 3D to the points
            labelled background (:func:`planar_wall_depth`) where at least ``wall_plane_share`` of them lie
            within ``wall_plane_band`` (a fraction of their median depth) of it; else against the
            segmentation's background surface in disparity. ``wall_plane_share`` above 1: never a plane.

    ``surface`` and ``pixel_locking`` are read where the depth is made (:func:`reconstruct_objects`,
    :func:`~mirrorstereo.recon.reconstruct_frame`); :func:`measure_objects` triangulates the points it is
    given.
    """

    max_slope_deg: float = 80.0
    box_quantile: float = 0.005
    min_points: int = 10
    fill_sigma_px: float = 1.5
    surface: SurfaceConfig | None = SurfaceConfig()
    faces: FacesConfig | None = FacesConfig()
    cylinders: CylinderConfig | None = CylinderConfig()
    pixel_locking: bool = True
    wall_plane_band: float = 0.01
    wall_plane_share: float = 0.9

    def __post_init__(self) -> None:
        if not 0 < self.max_slope_deg < 90:
            raise ValueError(f"max_slope_deg: expected a value in (0, 90), got {self.max_slope_deg}")
        if not 0 <= self.box_quantile < 0.5:
            raise ValueError(f"box_quantile: expected a value in [0, 0.5), got {self.box_quantile}")
        if isinstance(self.min_points, bool) or not isinstance(self.min_points, int) or self.min_points < 1:
            raise ValueError(f"min_points: expected an integer >= 1, got {self.min_points!r}")
        if not self.fill_sigma_px >= 0:
            raise ValueError(f"fill_sigma_px: expected a value >= 0, got {self.fill_sigma_px}")
        if self.surface is not None and not isinstance(self.surface, SurfaceConfig):
            raise ValueError(f"surface: expected a SurfaceConfig or None, got {self.surface!r}")
        if not isinstance(self.pixel_locking, bool):
            raise ValueError(f"pixel_locking: expected true or false, got {self.pixel_locking!r}")
        if not self.wall_plane_band > 0:
            raise ValueError(f"wall_plane_band: expected a value > 0, got {self.wall_plane_band}")
        if not self.wall_plane_share > 0:
            raise ValueError(f"wall_plane_share: expected a value > 0, got {self.wall_plane_share}")


@dataclass(frozen=True, eq=False)
class ObjectMeasurement:
    """One object's measurements, rectified left camera frame, mm.

    Attributes:
        label: the object's label in the label image (1..N).
        pixel_count: pixels of its footprint.
        point_count: footprint pixels with a depth.
        centroid_mm: (3,) float64 mean of its points, mm.
        distance_mm: |centroid_mm|, mm.
        area_mm2: visible surface area, mm^2 (hole-compensated, see the module docstring).
        volume_mm3: volume closed against the background (see the module docstring), mm^3; NaN without a
            background.
        box_min_mm, box_max_mm: (3,) float64 corners of its axis-aligned 3D box, mm.
    """

    label: int
    pixel_count: int
    point_count: int
    centroid_mm: np.ndarray
    distance_mm: float
    area_mm2: float
    volume_mm3: float
    box_min_mm: np.ndarray
    box_max_mm: np.ndarray

    @property
    def box_size_mm(self) -> np.ndarray:
        """(3,) extent of the 3D box along X, Y, Z, mm."""
        return self.box_max_mm - self.box_min_mm


def triangle_areas(points_mm: np.ndarray, focal_px: tuple[float, float], max_slope_deg: float = 80.0) -> np.ndarray:
    """(H - 1, W - 1) float64 area of the two triangles of each 2x2 pixel block, mm^2; NaN where a corner
    has no point or the block spans a depth jump (see the module docstring).

    Args:
        points_mm: (H, W, 3) float points, NaN where none.
        focal_px: (fx, fy) of the view, px: a pixel step spans Z / fx (along a row), Z / fy (a column).
        max_slope_deg: steepest surface that still counts, degrees.
    """
    check_shape(points_mm, ("H", "W", 3), "points_mm")
    fx, fy = focal_px
    p = np.asarray(points_mm, np.float64)
    p00, p01, p10, p11 = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]  # p[row][col]
    # triangles (p00, p10, p11) and (p00, p11, p01)
    area = 0.5 * (np.linalg.norm(np.cross(p10 - p00, p11 - p00), axis=-1)
                  + np.linalg.norm(np.cross(p11 - p00, p01 - p00), axis=-1))
    z00, z01, z10, z11 = p00[..., 2], p01[..., 2], p10[..., 2], p11[..., 2]
    tan_max = math.tan(math.radians(max_slope_deg))
    with np.errstate(invalid="ignore"):
        # the depth step along each edge of the block against what a surface at max_slope_deg makes
        # over one pixel: the depth difference alone, not the (noisy) triangle normals, decides
        near = np.minimum(np.minimum(z00, z01), np.minimum(z10, z11))
        along_row = np.maximum(np.abs(z01 - z00), np.abs(z11 - z10)) > tan_max * near / fx
        along_column = np.maximum(np.abs(z10 - z00), np.abs(z11 - z01)) > tan_max * near / fy
    area[along_row | along_column] = np.nan
    return area


def _local_block_area(area: np.ndarray, block: np.ndarray, good: np.ndarray, holes: np.ndarray,
                      ids: np.ndarray, sigma_px: float) -> np.ndarray:
    """(H - 1, W - 1) float64 made-up area of each hole block, mm^2 (0 elsewhere): the Gaussian-weighted
    mean of the areas of its object's good blocks (normalised convolution), the object's mean block where
    none lies within reach.

    Args:
        area: (H - 1, W - 1) float block areas (:func:`triangle_areas`), mm^2.
        block: (H - 1, W - 1) int label of each block's top-left pixel.
        good: (H - 1, W - 1) bool, blocks inside one object with a finite area.
        holes: (H - 1, W - 1) bool, blocks inside one object without four depths.
        ids: the labels to fill (a loop over objects, each on its bounding box).
        sigma_px: the Gaussian's sigma, px.
    """
    out = np.zeros(area.shape)
    reach = int(math.ceil(4 * sigma_px)) + 1
    height, width = area.shape

    def blur(image: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_CONSTANT)

    for label in ids:
        rows, cols = np.nonzero(holes & (block == label))
        if rows.size == 0:
            continue
        box = (slice(max(rows.min() - reach, 0), min(rows.max() + reach + 1, height)),
               slice(max(cols.min() - reach, 0), min(cols.max() + reach + 1, width)))
        own = good[box] & (block[box] == label)
        if not own.any():
            continue  # nothing measured to make up from: the caller's scaling has nothing either
        weighted = blur(np.where(own, area[box], 0.0))
        weight = blur(own.astype(np.float64))
        mean = float(area[good & (block == label)].mean())
        with np.errstate(invalid="ignore", divide="ignore"):
            # weight 1e-3: no good block within about 3 sigma
            local = np.where(weight > 1e-3, weighted / weight, mean)
        target = holes[box] & (block[box] == label)
        out[box][target] = local[target]
    return out


def block_areas(points_mm: np.ndarray, labels: np.ndarray, focal_px: tuple[float, float],
                config: MeasureConfig = MeasureConfig()) -> tuple[np.ndarray, np.ndarray]:
    """The area each 2x2 pixel block adds to its object's visible surface area (see the module docstring).

    Args:
        points_mm: (H, W, 3) float points, NaN where no depth.
        labels: (H, W) int: objects 1..N, 0 background, negative no data.
        focal_px: (fx, fy) of the view, px.
        config: see :class:`MeasureConfig` (``max_slope_deg``, ``fill_sigma_px``).

    Returns:
        (area, label): (H - 1, W - 1) float64 area of each block whose four pixels belong to one object, mm^2
        (its triangles; 0 across a depth jump; a hole's made-up area), NaN elsewhere; (H - 1, W - 1) int64
        label of each block's top-left pixel (0 outside objects). An object's area is the sum of its blocks'.
    """
    fx, fy = (float(f) for f in focal_px)
    lab = np.where(labels > 0, labels, 0).astype(np.int64)
    has_point = finite_points(points_mm)
    area = triangle_areas(points_mm, (fx, fy), config.max_slope_deg)
    block = lab[:-1, :-1]
    same = (block == lab[:-1, 1:]) & (block == lab[1:, :-1]) & (block == lab[1:, 1:]) & (block > 0)
    four = same & has_point[:-1, :-1] & has_point[:-1, 1:] & has_point[1:, :-1] & has_point[1:, 1:]
    good = four & np.isfinite(area)
    holes = same & ~four
    out = np.where(good, area, 0.0)
    out[~same] = np.nan
    ids = np.unique(block[holes])
    if config.fill_sigma_px > 0:
        made_up = _local_block_area(area, block, good, holes, ids, config.fill_sigma_px)
    else:  # the object's mean block with four depths (those across a jump count 0)
        n = int(block.max()) + 1
        mean = np.bincount(block[good], area[good], minlength=n) / np.maximum(np.bincount(block[four], minlength=n), 1)
        made_up = mean[block]
    out[holes] = made_up[holes]
    return out, block


def measure_objects(points_mm: np.ndarray, labels: np.ndarray, focal_px: tuple[float, float],
                    background_depth_mm: np.ndarray | None = None,
                    config: MeasureConfig = MeasureConfig(),
                    area_points_mm: np.ndarray | None = None) -> tuple[ObjectMeasurement, ...]:
    """Measure every object (label > 0) of a label image.

    Args:
        points_mm: (H, W, 3) float points (rectified left camera frame), NaN where no depth.
        labels: (H, W) int: objects 1..N, 0 background, negative no data.
        focal_px: (fx, fy) of the rectified view, px.
        background_depth_mm: (H, W) float depth of the supporting background surface behind each pixel
            (e.g. the fitted background surface through the same depth model), mm; None: volumes are NaN.
        config: see :class:`MeasureConfig`.
        area_points_mm: (H, W, 3) float points the area is triangulated on (e.g. of
            :func:`~mirrorstereo.recon.surface.object_surface`), NaN where none; None: ``points_mm``.

    Returns:
        One :class:`ObjectMeasurement` per label present, in ascending label order.
    """
    check_shape(points_mm, ("H", "W", 3), "points_mm")
    check_shape(labels, points_mm.shape[:2], "labels")
    if area_points_mm is None:
        area_points_mm = points_mm
    check_shape(area_points_mm, points_mm.shape, "area_points_mm")
    fx, fy = (float(f) for f in focal_px)
    if not (fx > 0 and fy > 0):
        raise ValueRangeError(f"focal_px: expected two positive focal lengths, got {focal_px}")
    if background_depth_mm is not None:
        check_shape(background_depth_mm, labels.shape, "background_depth_mm")
    ids = np.unique(labels[labels > 0])
    if ids.size == 0:
        return ()
    n = int(ids.max()) + 1
    lab = np.where(labels > 0, labels, 0).astype(np.int64)
    has_point = finite_points(points_mm)

    # per-label sums by bincount: one pass over the image for every object at once
    pixels = np.bincount(lab.ravel(), minlength=n)
    counted = np.where(has_point, lab, 0).ravel()
    points = np.nan_to_num(np.asarray(points_mm, np.float64)).reshape(-1, 3)
    count = np.bincount(counted, minlength=n)
    sums = np.stack([np.bincount(counted, points[:, i], minlength=n) for i in range(3)], axis=1)

    area, block = block_areas(area_points_mm, labels, (fx, fy), config)
    inside = np.isfinite(area)
    area_sum = np.bincount(block[inside], area[inside], minlength=n)
    has_area_point = has_point if area_points_mm is points_mm else finite_points(area_points_mm)
    four = (inside & has_area_point[:-1, :-1] & has_area_point[:-1, 1:] & has_area_point[1:, :-1]
            & has_area_point[1:, 1:])
    blocks_four = np.bincount(block[four], minlength=n)

    volume_sum = np.full(n, np.nan)
    volume_count = np.zeros(n)
    if background_depth_mm is not None:
        z = np.asarray(points_mm[..., 2], np.float64)
        z_bg = np.asarray(background_depth_mm, np.float64)
        usable = has_point & np.isfinite(z_bg) & (lab > 0)
        with np.errstate(invalid="ignore"):
            slice_mm3 = np.maximum(z_bg - z, 0.0) * z * z / (fx * fy)
        volume_sum = np.bincount(lab[usable], slice_mm3[usable], minlength=n)
        volume_count = np.bincount(lab[usable], minlength=n)

    out = []
    q = config.box_quantile
    for label in ids:  # a loop over objects, not pixels
        c = int(count[label])
        nan3 = np.full(3, np.nan)
        if c < config.min_points:
            out.append(ObjectMeasurement(int(label), int(pixels[label]), c, nan3, math.nan, math.nan, math.nan,
                                         nan3, nan3.copy()))
            continue
        centroid = sums[label] / c
        own = points_mm[(lab == label) & has_point].astype(np.float64)
        box_min, box_max = np.quantile(own, q, axis=0), np.quantile(own, 1 - q, axis=0)
        area_mm2 = float(area_sum[label]) if blocks_four[label] else math.nan
        volume = (float(volume_sum[label] / volume_count[label] * pixels[label]) if volume_count[label]
                  else math.nan)
        out.append(ObjectMeasurement(int(label), int(pixels[label]), c, centroid, float(np.linalg.norm(centroid)),
                                     area_mm2, volume, box_min, box_max))
    return tuple(out)


MIN_WALL_POINTS = 100  # fewer background points than this fit no plane


def planar_wall_depth(depth_mm: np.ndarray, background: np.ndarray, calib: RigCalibration,
                      depth_model: DepthModel = "pinhole", band: float = 0.01, share: float = 0.9,
                      rounds: int = 3, start_mm: np.ndarray | None = None,
                      points_mm: np.ndarray | None = None) -> np.ndarray | None:
    """(H, W) float32 depth at which each pixel's ray meets the plane the background's points lie on, mm, or
    None where fewer than ``share`` of them lie within ``band`` of one.

    The plane is fitted in 3D (total least squares, then refitted on the points within ``band`` of it, a few
    rounds) to the points of ``background`` through the depth model's own rays, so a flat wall stays flat
    whatever the view's projection; the segmentation's background surface is a polynomial in disparity, which
    a convex mirror's view of a plane is not (on rendered scenes its depth behind an object near the wall was
    off by up to 0.7 %, which the volume closed over a short gap multiplies).

    Args:
        depth_mm: (H, W) float depth, mm, NaN where none.
        background: (H, W) bool, the pixels labelled background.
        calib: the calibration; depth_model: whose rays place the points and are met by the plane
            (:func:`~mirrorstereo.recon.points_from_depth`).
        band: the inlier band's half width, a fraction of the background points' median depth.
        share: the least share of the background points within the band for the plane to stand.
        rounds: refits on the inliers.
        start_mm: optional (H, W) float depth of a robust first guess of the background (the segmentation's
            surface): the first fit takes only the points within ``band`` of it, so that a matcher's gross
            outliers among the background's points do not tilt it; None: all the points.
        points_mm: optional (H, W, 3) points of ``depth_mm`` on the model's rays, where the caller has them
            already (:func:`~mirrorstereo.recon.points_from_depth`); None: made here.

    Example:
        >>> from mirrorstereo.rig.calibration import ViewCalibration
        >>> K = np.array([[100.0, 0, 40], [0, 100, 30], [0, 0, 1]])
        >>> P = np.hstack([K, np.zeros((3, 1))])
        >>> view = ViewCalibration(mirror=0, K=K, dist=np.zeros(5), R_rect=np.eye(3), P_rect=P)
        >>> calib = RigCalibration((80, 60), (80, 60), view, view, np.eye(3), [-100.0, 0, 0], np.eye(4))
        >>> v, u = np.mgrid[0:60, 0:80]
        >>> wall = (1000.0 / (1 + 0.2 * (u - 40) / 100)).astype(np.float32)   # a wall tilted about y
        >>> noisy = wall + np.random.default_rng(0).normal(0, 3, wall.shape).astype(np.float32)
        >>> fitted = planar_wall_depth(noisy, np.ones(wall.shape, bool), calib)
        >>> bool(np.abs(fitted - wall).max() < 1.0)                            # the noise averaged out
        True
        >>> bumpy = noisy + np.where(u > 40, 80.0, 0.0).astype(np.float32)    # no plane holds the two halves
        >>> planar_wall_depth(bumpy, np.ones(wall.shape, bool), calib) is None
        True
    """
    check_shape(depth_mm, ("H", "W"), "depth_mm")
    check_shape(background, depth_mm.shape, "background")
    points = points_from_depth(depth_mm, calib, depth_model) if points_mm is None else points_mm
    use = np.asarray(background, bool) & np.isfinite(points[..., 2])
    if use.sum() < MIN_WALL_POINTS:
        return None
    wall = points[use].astype(np.float64)
    half_width = band * float(np.median(wall[:, 2]))
    keep = np.ones(len(wall), bool)
    if start_mm is not None:
        check_shape(start_mm, depth_mm.shape, "start_mm")
        with np.errstate(invalid="ignore"):
            keep = np.abs(wall[:, 2] - np.asarray(start_mm, np.float64)[use]) < half_width
    reference = wall.mean(axis=0)
    wall -= reference  # the moments below about a point near the wall, so that they do not cancel
    for _ in range(rounds):
        count = int(keep.sum())
        if count < MIN_WALL_POINTS:
            return None
        # the plane through the inliers' mean whose normal is their covariance's least eigenvector (as the
        # SVD of the centred points gives, without copying the inliers out)
        weight = keep.astype(np.float64)
        mean = weight @ wall / count
        covariance = (wall * weight[:, None]).T @ wall / count - np.outer(mean, mean)
        normal = np.linalg.eigh(covariance)[1][:, 0]
        keep = np.abs((wall - mean) @ normal) < half_width
    if keep.mean() < share:
        return None
    return _plane_depth(calib, depth_model, depth_mm.shape, reference + mean, normal)


def _plane_depth(calib: RigCalibration, depth_model: DepthModel, shape: tuple[int, int], centre_mm: np.ndarray,
                 normal: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth at which each pixel's ray (:func:`~mirrorstereo.recon.pixel_rays`) meets the plane
    through ``centre_mm`` (3,) with unit ``normal`` (3,), mm; NaN where it meets none in front."""
    offset, slope = pixel_rays(calib, depth_model)
    check_shape(offset, (*shape, 3), "depth_mm (the calibration's rectified size)")
    # each pixel's ray X = offset + Z slope meets the plane at Z = (centre - offset) . n / (slope . n)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (centre_mm @ normal - offset @ normal) / (slope @ normal)
    return np.where(np.isfinite(z) & (z > 0), z, np.nan).astype(np.float32)


def area_points(depth_mm: np.ndarray, labels: np.ndarray, calib: RigCalibration,
                config: MeasureConfig = MeasureConfig(), model: DepthModel = "pinhole") -> np.ndarray | None:
    """The points :func:`measure_objects` triangulates the objects' areas on (its ``area_points_mm``): those of
    :func:`~mirrorstereo.recon.surface.object_surface` of ``depth_mm``, the flat-faced objects' on their planes
    and the cylinders' on their cylinders (:func:`~mirrorstereo.recon.faces.faces_surface`, ``config.faces``,
    ``config.cylinders``), or None where ``config.surface`` is None (the measured points themselves).

    Args:
        depth_mm: (h, w) float depth of the rectified left view, mm, NaN where none.
        labels: (h, w) int: objects 1..N, 0 background, negative no data.
        calib: the rig's calibration (the rectified left view's rays and focal length).
        config: see :class:`MeasureConfig` (``surface``, ``faces``, ``cylinders``).
        model: the depth model ``depth_mm`` came from, which places the points (:func:`points_from_depth`).

    Example:
        >>> from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
        >>> K = np.array([[500.0, 0, 40], [0, 500, 30], [0, 0, 1]])
        >>> P = np.hstack([K, np.zeros((3, 1))])
        >>> view = ViewCalibration(mirror=0, K=K, dist=np.zeros(5), R_rect=np.eye(3), P_rect=P)
        >>> calib = RigCalibration((80, 60), (80, 60), view, view, np.eye(3), [-100.0, 0, 0], np.eye(4))
        >>> depth = np.full((60, 80), 1000.0, np.float32)
        >>> labels = np.zeros((60, 80), np.int32); labels[10:50, 10:70] = 1      # a noisy plate 800 mm away
        >>> depth[10:50, 10:70] = 800 + np.random.default_rng(0).normal(0, 1, (40, 60))
        >>> points = area_points(depth, labels, calib)
        >>> inner = (slice(20, 40), slice(20, 60))
        >>> points.shape, bool(np.abs(points[inner][..., 2] - 800).max() < 0.6 * np.abs(depth[inner] - 800).max())
        ((60, 80, 3), True)
        >>> area_points(depth, labels, calib, MeasureConfig(surface=None)) is None
        True
    """
    if config.surface is None:
        return None
    P = calib.left.P_rect
    surface = object_surface(depth_mm, labels, (P[0, 0], P[1, 1]), config.surface)
    if config.faces is not None or config.cylinders is not None:
        surface = faces_surface(depth_mm, surface, labels, pixel_rays(calib, model), config.faces, config.cylinders)
    return points_from_depth(surface, calib, model)


@dataclass(frozen=True, eq=False)
class ObjectReconstruction:
    """What :func:`reconstruct_objects` makes of one disparity; (h, w) is the rectified size.

    Attributes:
        labels: (h, w) int32: -1 no data, 0 background, 1..N objects (the watershed's).
        depth_mm: (h, w) float32 Z in the rectified left camera frame, mm (pixel-locking corrected with
            ``measure.pixel_locking``); NaN where no valid disparity.
        background_depth_mm: (h, w) float32 depth of the fitted background, mm (with objects, the plane in 3D
            where the wall is one, :func:`~mirrorstereo.recon.planar_wall_depth`; else the segmentation's
            surface in disparity), or None where none could be fitted.
        points_mm: (h, w, 3) float points of ``depth_mm`` (:func:`points_from_depth`), NaN where none.
        objects: one measurement per object, in label order.
    """

    labels: np.ndarray
    depth_mm: np.ndarray
    background_depth_mm: np.ndarray | None
    points_mm: np.ndarray
    objects: tuple[ObjectMeasurement, ...]


def reconstruct_objects(left_bgr: np.ndarray, disparity: Disparity, calib: RigCalibration,
                        data_mask: np.ndarray | None = None, rig: RigSpec | None = None, *,
                        depth_model: DepthModel = "pinhole", segmentation: WatershedConfig = WatershedConfig(),
                        measure: MeasureConfig = MeasureConfig(),
                        background_bgr: np.ndarray | None = None) -> ObjectReconstruction:
    """The reconstruction after matching, on a given disparity: segment, depth, measure.

    The steps :func:`~mirrorstereo.recon.reconstruct_frame` runs on the objects' disparity (after its matcher
    and the objects' upside-down and left-right checks: its ``segmented``), for a disparity from elsewhere (an
    ablation's post-processing, a stored result).

    Args:
        left_bgr: (h, w, 3) uint8 BGR rectified left view.
        disparity: its left disparity (matched convention) with its valid mask.
        calib: the rig's calibration.
        data_mask: (h, w) bool, where the view has data; None: :func:`~mirrorstereo.segment.view_data_mask`.
        rig: the physical rig; needed by ``depth_model="mirror"``.
        depth_model: ``pinhole`` (calibrated) or ``mirror`` (the paper's formula).
        segmentation, measure: watershed and measurement settings.
        background_bgr: optional (h, w, 3) uint8 BGR rectified left view of the empty rig.

    Returns:
        :class:`ObjectReconstruction`.

    Raises:
        ShapeError: sizes differ. ConfigError: ``mirror`` without a convex rig.
    """
    data = view_data_mask(left_bgr) if data_mask is None else np.asarray(data_mask, bool)
    seg = segment_objects(left_bgr, disparity, segmentation, data_mask=data, background_bgr=background_bgr)
    if measure.pixel_locking:
        disparity = correct_pixel_locking(disparity)
    depth = depth_from_disparity(disparity.disparity_px, disparity.valid & data, calib, depth_model, rig)
    background_depth = None
    if seg.background is not None:
        surface = seg.background.evaluate(depth.shape)
        background_depth = depth_from_disparity(surface, np.ones(depth.shape, bool), calib, depth_model, rig)
    points = points_from_depth(depth, calib, depth_model)
    if seg.background is not None:
        wall = planar_wall_depth(depth, seg.labels == 0, calib, depth_model, measure.wall_plane_band,
                                 measure.wall_plane_share, start_mm=background_depth, points_mm=points)
        background_depth = background_depth if wall is None else wall
    P = calib.left.P_rect
    objects = measure_objects(points, seg.labels, (P[0, 0], P[1, 1]), background_depth, measure,
                              area_points(depth, seg.labels, calib, measure, depth_model))
    return ObjectReconstruction(seg.labels, depth, background_depth, points, objects)
