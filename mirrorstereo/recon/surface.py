"""The surface an object's area is triangulated on: its measured depth smoothed, and its rim completed.

A triangulated depth map counts what its noise adds as surface: the depth of a face differs from pixel to
pixel by about as much as a pixel is wide (1.3 mm error, 1.2 mm pixels at 650 mm on the default rig), and
every such step is area (a box facing the camera measured +10 % on average, up to +37 %). The rim is the
other way round: the outermost pixels of a curved object are its steepest surface (on a sphere the outer
three pixels hold about a quarter of the area), and there a window matcher returns a flattened plateau
mixed with the wall. The two errors cancel on average and scatter per object; each is fixed here.

* **Inside** (more than ``rim_px`` from the label's outline): a local quadric fit, z = a + b du + c dv +
  d du^2 + e du dv + f dv^2 around each pixel, weighted by a Gaussian of ``sigma_px`` over the object's
  measured pixels (moving least squares); the fit's value replaces the measured one. A quadric follows a
  plane and a curved face alike, so the smoothing removes the noise without flattening the shape.
* **The rim** (within ``rim_px``): each pixel takes the depth of a profile along the outline's normal,
  continued from where the fit is sound (``rim_px + 1`` inside). At an occluding contour a smooth surface
  turns parallel to the line of sight; so where the fit's curvature there agrees (within
  ``curvature_ratio``) with that of the circle through the fit's depths at the start and ``secant_px``
  further in that turns parallel to the line of sight at the outline (the fit's curvature taken at that
  inner point), the profile is that circle;
  elsewhere (a box's edge: a face that ends, with no curvature) it is the line through the same two
  depths. Holes in the rim are filled the same way. The two depths, not the fit's slope at the start,
  fix the profile: beside the outline the matcher's depth is mixed with the wall behind, so the slope
  there is noisy and biased (rendered spheres, 5 px in: median absolute error 7 degrees, +7 degrees and
  +2 mm deep where the wall lies to the left, the side only the left view sees); a secant over
  6 px averages it out. Where the inner depth is missing (a narrow object) the fit's own slope at the
  start sets the circle and the line.

The profile works in pixel columns times the fit's lateral pixel size (Z / f at its depth), in which a line
of sight is a vertical line: the circle meets the outline with a vertical tangent, exactly as a surface meets
its occluding contour in the depth map.

On the rendered rig frames (``mirrorstereo objects-check --depth-model traced --bundle
mirrorstereo/models/default``), objects whose area lies within 5 % of the truth, triangulated on the
measured points -> on this surface of the pixel-locking corrected depth
(:func:`~mirrorstereo.match.correct_pixel_locking`; the correction alone: 47, 19 and 156): development
seeds 100-129 50 -> 57 of 90 (the settings were chosen there), 130-199 102 -> 123 of 210, test seeds 0-9
19 -> 24 of 30, held-out seeds 200-299 153 -> 186 of 300; the worst error on the test seeds 37 -> 11 %.
With the rim's circle turned off (the tangent line everywhere) 46 of the 90, with the inside left
unsmoothed 33 (both at ``sigma_px`` 3, which gave 55). Those figures are with the fit's slope and
curvature at the start (``secant_px`` 0). The secant (6 px, chosen on seeds 100-199: 179 -> 195 of 300,
the curvature still at the start) gave test seeds 0-9 24 -> 26 of 30 and held-out 200-299 189 -> 192;
the curvature at the inner point then 195 -> 203 on 100-199, held-out 192 -> 210 (median 3.4 -> 2.9 %),
test 26 -> 24; over all 630 objects of those seeds 413 -> 437 within 5 % (the start's slope and
curvature: 392), more than 10 % off 91 -> 76 -> 65. The objects-check matcher (two-pass SGM) moves the
same way on the held-out seeds (188 -> 203 of 300 for the inner curvature) and the other way on 0-9 and
100-129 (24 -> 22, 64 -> 59).

Example:
    >>> import numpy as np
    >>> v, u = np.mgrid[0:60, 0:60].astype(np.float64)
    >>> r2 = (u - 30) ** 2 + (v - 30) ** 2
    >>> f, R = 500.0, 20.0                                       # px; a 20 px (40 mm) ball at 1000 mm
    >>> inside = r2 < R ** 2
    >>> true = np.where(inside, 1000 - 2 * np.sqrt(np.maximum(R ** 2 - r2, 0)), np.nan)
    >>> flat = true.copy(); edge = inside & (r2 > (R - 3) ** 2)
    >>> flat[edge] = np.nanmax(true[inside & ~edge])             # a flattened rim, as a matcher gives
    >>> labels = inside.astype(np.int32)
    >>> done = object_surface(flat.astype(np.float32), labels, (f, f))
    >>> bool(np.nanmean(np.abs(done - true)[edge]) < 0.3 * np.nanmean(np.abs(flat - true)[edge]))
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mirrorstereo.check import check_shape

# the quadric's monomials du^a dv^b, (a, b): value, slopes, curvatures
_BASIS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
MIN_FIT_PIXELS = 30  # an object with fewer measured pixels inside its rim keeps its depth as measured


@dataclass(frozen=True)
class SurfaceConfig:
    """Settings of :func:`object_surface`.

    Attributes:
        rim_px: the rim's width: pixels up to this far from the label's outline take the completed profile,
            px (> 0). On development seeds 100-129: 3 px 52, 4 px 55, 5 px 53 objects of 90 within 5 %.
        sigma_px: the Gaussian weight of the local quadric fit, px (> 0): 2 px 55, 2.5 px 57, 3 px 55, 3.5 px 55.
        curvature_ratio: the fit's curvature may differ by this factor from the circle's for the rim to be
            taken as an occluding contour (> 1): 1.5 gave 53, 2 gave 55, 3 gave 55 (at ``sigma_px`` 3).
        secant_px: the rim's profile passes through the fit's depths at its start and this far further in
            along the normal, and the fit's curvature there decides circle or line, px (>= 0; 0: the fit's
            slope and curvature at the start). On seeds 100-199, with the curvature still at the start: 0 px
            179, 3 px 189, 4 px 193, 6 px 195, 8 px 193, 10 px 189 objects of 300 within 5 %; with 6 px the
            other settings stay best on 100-129 (rim 3/4/5 px 49/58/50, sigma 2/2.5/3 px 56/58/57,
            curvature ratio 1.5/2/3 54/58/53; with the inner curvature 1.5/2/3 gave 171/203/191 on 100-199).
    """

    rim_px: float = 4.0
    sigma_px: float = 2.5
    curvature_ratio: float = 2.0
    secant_px: float = 6.0

    def __post_init__(self) -> None:
        if not self.rim_px > 0:
            raise ValueError(f"rim_px: expected a value > 0, got {self.rim_px}")
        if not self.sigma_px > 0:
            raise ValueError(f"sigma_px: expected a value > 0, got {self.sigma_px}")
        if not self.curvature_ratio > 1:
            raise ValueError(f"curvature_ratio: expected a value > 1, got {self.curvature_ratio}")
        if not self.secant_px >= 0:
            raise ValueError(f"secant_px: expected a value >= 0, got {self.secant_px}")


def fit_local_quadric(depth_mm: np.ndarray, mask: np.ndarray, sigma_px: float) -> dict[tuple[int, int], np.ndarray]:
    """Moving least squares: at every pixel, the quadric in (du, dv) fitted to the ``mask`` pixels around
    it, each weighted by a Gaussian of its distance.

    Args:
        depth_mm: (H, W) float depth, mm (read where ``mask``).
        mask: (H, W) bool, the pixels to fit.
        sigma_px: the Gaussian's sigma, px; the window reaches 3 sigma.

    Returns:
        {(a, b): (H, W) float64 coefficient of du^a dv^b}: (0, 0) the fitted depth, (1, 0) and (0, 1) its
        slopes, mm / px, (2, 0), (1, 1), (0, 2) half its second derivatives ... mm / px^2; NaN where the
        window holds too little to fit.
    """
    reach = int(math.ceil(3 * sigma_px))
    offset = np.arange(-reach, reach + 1, dtype=np.float64)
    gauss = np.exp(-offset ** 2 / (2 * sigma_px ** 2))
    known = np.asarray(mask, bool)
    ones, values = known.astype(np.float64), np.where(known, depth_mm, 0.0).astype(np.float64)

    def moment(image: np.ndarray, a: int, b: int) -> np.ndarray:
        # sum over offsets q = (du, dv) of g(du) du^a g(dv) dv^b image(p + q): the kernel is separable, and
        # sepFilter2D correlates (no flip), so odd moments keep their sign
        return cv2.sepFilter2D(image, cv2.CV_64F, gauss * offset ** a, gauss * offset ** b,
                               borderType=cv2.BORDER_CONSTANT)

    n = len(_BASIS)
    scale = np.array([sigma_px ** (a + b) for a, b in _BASIS])  # conditions the normal equations
    normal = np.empty(known.shape + (n, n))
    rhs = np.empty(known.shape + (n,))
    moments: dict[tuple[int, int], np.ndarray] = {}
    for i, (a1, b1) in enumerate(_BASIS):
        rhs[..., i] = moment(values, a1, b1) / scale[i]
        for j, (a2, b2) in enumerate(_BASIS):
            key = (a1 + a2, b1 + b2)
            if key not in moments:
                moments[key] = moment(ones, *key)
            normal[..., i, j] = moments[key] / (scale[i] * scale[j])
    total = normal[..., 0, 0].copy()
    ok = total > 1e-2  # about one pixel's weight at 3 sigma: nothing to fit
    normal[ok] += 1e-6 * total[ok, None, None] * np.eye(n)  # a ridge against windows on one line
    coefficients = np.full(known.shape + (n,), np.nan)
    coefficients[ok] = np.linalg.solve(normal[ok], rhs[ok][..., None])[..., 0] / scale
    return {basis: coefficients[..., i] for i, basis in enumerate(_BASIS)}


def _complete_object(depth: np.ndarray, inside: np.ndarray, focal_px: float, config: SurfaceConfig) -> np.ndarray:
    """(h, w) float64 surface of one object on its padded box (NaN where none), see the module docstring."""
    k = config.rim_px
    out = np.where(inside, depth, np.nan).astype(np.float64)
    outline_px = cv2.distanceTransform(np.pad(inside, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    outline_px = outline_px.astype(np.float64)
    sound = inside & np.isfinite(depth) & (outline_px > k)
    if sound.sum() < MIN_FIT_PIXELS:
        return out
    fit = fit_local_quadric(depth, sound, config.sigma_px)
    out[sound] = fit[(0, 0)][sound]

    # the inward normal of the outline: the gradient of the (slightly smoothed) distance to it
    smoothed = cv2.GaussianBlur(outline_px.astype(np.float32), (0, 0), 1.0)
    gu = cv2.Sobel(smoothed, cv2.CV_32F, 1, 0, ksize=3) / 8
    gv = cv2.Sobel(smoothed, cv2.CV_32F, 0, 1, ksize=3) / 8
    norm = np.hypot(gu, gv) + 1e-9
    rows, cols = np.nonzero(inside & (outline_px <= k))
    nu, nv = (gu / norm)[rows, cols].astype(np.float64), (gv / norm)[rows, cols].astype(np.float64)
    # each rim pixel's profile starts where the fit is sound, rim_px + 1 in along its normal; the secant's
    # inner point lies secant_px further in
    step = k + 1.0 - outline_px[rows, cols]

    def along(distance_px: np.ndarray):
        """A sampler of images at ``distance_px`` along each rim pixel's inward normal (bilinear, NaN outside)."""
        qu = (cols + distance_px * nu).astype(np.float32)[None]
        qv = (rows + distance_px * nv).astype(np.float32)[None]
        return lambda image: cv2.remap(image.astype(np.float32), qu, qv, cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)[0].astype(np.float64)

    def profile_curvature(at, pixel_mm):
        """The fit's outward slope (depth grows toward the outline) and the metric curvature of its profile
        along the normal, sampled by ``at``; ``pixel_mm``: the lateral size of a pixel there."""
        slope = -(at(fit[(1, 0)]) * nu + at(fit[(0, 1)]) * nv) / pixel_mm
        second = 2 * (at(fit[(2, 0)]) * nu ** 2 + at(fit[(1, 1)]) * nu * nv + at(fit[(0, 2)]) * nv ** 2) / pixel_mm ** 2
        with np.errstate(invalid="ignore"):
            return slope, second / (1 + slope ** 2) ** 1.5

    at, at_inner = along(step), along(step + config.secant_px)
    z0 = at(fit[(0, 0)])
    pixel_mm = z0 / focal_px  # lateral size of a pixel at the profile's start
    slope, curvature = profile_curvature(at, pixel_mm)
    start_px = at(outline_px)
    lateral_mm = (start_px - outline_px[rows, cols]) * pixel_mm  # from the start out to the pixel
    past_px = 0.5  # the outline lies half a pixel past the last pixel's centre
    to_outline_mm = (start_px - past_px) * pixel_mm
    z_inner = at_inner(fit[(0, 0)])
    rise_mm = z0 - z_inner
    # the curvature the secant's circle is checked against is the fit's at the inner point, farther from
    # the wall the matcher mixes in near the outline (a circle's curvature is the same all along it)
    _, inner_curvature = profile_curvature(at_inner, z_inner / focal_px)

    def agrees(curvature_per_mm: np.ndarray, radius_mm: np.ndarray) -> np.ndarray:
        """The fit's curvature is the circle's within ``curvature_ratio``: an occluding contour."""
        ratio = curvature_per_mm * radius_mm
        return (ratio > 1 / config.curvature_ratio) & (ratio < config.curvature_ratio)

    with np.errstate(invalid="ignore", divide="ignore"):
        # where the inner depth is missing (a narrow object), the fit's own slope at the start: the circle
        # through the start with that slope that turns parallel to the line of sight at the outline
        sin_start = np.sin(np.arctan(np.maximum(slope, 0.0)))
        radius_mm = to_outline_mm / np.maximum(1 - sin_start, 1e-6)
        sin_at = np.clip(sin_start + lateral_mm / radius_mm, -1.0, 1.0)
        circle = z0 + radius_mm * (np.sqrt(1 - sin_start ** 2) - np.sqrt(1 - sin_at ** 2))
        contour = (slope > 0) & agrees(curvature, radius_mm)
        tangent = z0 + slope * lateral_mm
        # elsewhere the secant's: the circle through both depths that turns parallel to the line of sight at
        # the outline, x (mm in from the outline) -> z_c - sqrt(2 R x - x^2); its depth s below z_c at the
        # start solves r s^2 - 2 rise s - ((x_b - x_a) x_b + rise^2) = 0, r = (x_b - x_a) / x_a
        near_mm, far_mm = to_outline_mm, to_outline_mm + config.secant_px * pixel_mm
        ratio = (far_mm - near_mm) / near_mm
        below = (rise_mm + np.sqrt(rise_mm ** 2 + ratio * ((far_mm - near_mm) * far_mm + rise_mm ** 2))) / ratio
        secant_radius_mm = (below ** 2 + near_mm ** 2) / (2 * near_mm)
        x_mm = (outline_px[rows, cols] - past_px) * pixel_mm
        secant_circle = z0 + below - np.sqrt(np.maximum(x_mm * (2 * secant_radius_mm - x_mm), 0.0))
        secant_contour = (rise_mm > 0) & agrees(inner_curvature, secant_radius_mm)
        secant_tangent = z0 + rise_mm / (far_mm - near_mm) * lateral_mm
    secant = np.isfinite(rise_mm) & (config.secant_px > 0)
    circle, tangent = np.where(secant, secant_circle, circle), np.where(secant, secant_tangent, tangent)
    contour = np.where(secant, secant_contour, contour)
    profile = np.where(contour, circle, tangent)
    done = np.isfinite(profile)
    out[rows[done], cols[done]] = profile[done]
    return out


def object_surface(depth_mm: np.ndarray, labels: np.ndarray, focal_px: tuple[float, float],
                   config: SurfaceConfig = SurfaceConfig()) -> np.ndarray:
    """Every object's smoothed, rim-completed surface (see the module docstring).

    Args:
        depth_mm: (H, W) float depth of the rectified left view, mm, NaN where no measurement.
        labels: (H, W) int: objects 1..N, 0 background, negative no data.
        focal_px: (fx, fy) of the view, px (their geometric mean sizes a pixel: rectified views have fx = fy).
        config: see :class:`SurfaceConfig`.

    Returns:
        (H, W) float32 depth, mm: on each object its surface (NaN where neither measured nor completed:
        holes inside, whose blocks :func:`~mirrorstereo.recon.block_areas` makes up); elsewhere ``depth_mm``
        as it is. Objects with fewer than ``MIN_FIT_PIXELS`` measured pixels inside their rim keep theirs.
    """
    check_shape(depth_mm, ("H", "W"), "depth_mm")
    check_shape(labels, depth_mm.shape, "labels")
    focal = math.sqrt(float(focal_px[0]) * float(focal_px[1]))
    out = np.array(depth_mm, np.float32, copy=True)
    height, width = labels.shape
    pad = int(math.ceil(3 * config.sigma_px + config.rim_px)) + 3
    for label in np.unique(labels[labels > 0]):  # a loop over objects, each on its own box
        rows, cols = np.nonzero(labels == label)
        box = (slice(max(rows.min() - pad, 0), min(rows.max() + pad + 1, height)),
               slice(max(cols.min() - pad, 0), min(cols.max() + pad + 1, width)))
        inside = labels[box] == label
        surface = _complete_object(np.asarray(depth_mm[box], np.float64), inside, focal, config)
        out[box][inside] = surface[inside].astype(np.float32)
    return out
