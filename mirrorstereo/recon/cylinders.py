"""Cylinders: the surface an object's area is triangulated on, where its points make a cap and a round side.

The local quadric of :func:`~mirrorstereo.recon.surface.object_surface` rounds the edge where a cylinder's
cap meets its side, and its rim profile guesses the side's steep strip beside the outline from a few noisy
pixels: a cylinder's area came out within 5 % for 71-81 of 100 cylinders per seed set. With its true depth
on the same labels the quadric gives 83 of 100 on seeds 100-199, and no surface at all 99 of 100: the
surface itself, not the labels, is what the cylinders lacked.

So a cylinder is fitted whole. Its cap is the plane most of its measured points lie on (RANSAC, as a box's
face in :mod:`~mirrorstereo.recon.faces`), holding at least ``cap_share`` of them; the axis is the cap's
normal. The points off the cap, projected along the axis, lie on a circle (RANSAC over three-point circles,
then a robust least-squares refit): the axis's position and the radius. The fit is taken where the cap and
the side together hold ``share`` of the points within the band, and where the side fits its circle clearly
better than any plane (``plane_ratio``: a box's second face fits a wide circle too). Every pixel of the
label then takes the depth at which its ray enters the solid (the infinite cylinder cut by the cap's
half-space), holes included; a pixel whose ray misses it keeps the surface it had. An object seen without
its cap (the side alone, axis across the view) keeps the quadric: a circle's arc alone fixed the axis badly
in the experiments below.

Where the cylinder's depth comes from: the matcher's depth on the steep side scatters by several mm along
the line of sight, which moves the points across the circle by a fraction of that; the fitted radius comes
out about 1-2 mm short of the one fitted to the true depth (saved arrays of seeds 100-199 and 200-299: the
remaining misses are mostly that).

Main job (saved arrays of ``objects-check --arrays DIR``, ``eval.objects.replay_areas``), cylinders within
5 % quadric -> this fit: seeds 100-199 78 -> 89 of 100, 200-299 81 -> 90, 300-399 71 -> 86, 500-599 71 ->
79; with the true depth on the same labels 83 -> 98 (100-199). Spheres and boxes unchanged. The settings
were chosen on 100-199 and 200-299 (cap share 0.05 / 0.1 / 0.2 alike; without the plane test 13 boxes the
faces did not take were fitted as cylinders, 11 better and 2 worse; refitting the axis jointly with the
circle: 200-299 86 -> 91, 100-199 91 -> 90, 300-399 88 -> 86, not used; the radius from the cap's outline
instead of the side: 89 -> 82).

Example:
    >>> import numpy as np
    >>> v, u = np.mgrid[0:120, 0:120].astype(np.float64)
    >>> slope = np.stack([(u - 60) / 400, (v - 60) / 400, np.ones_like(u)], axis=-1)
    >>> tilt = np.radians(30)                                     # the axis tilted 30 degrees from the view
    >>> truth = Cylinder(np.array([0.0, 0.0, 620.0]), np.array([0.0, np.sin(tilt), np.cos(tilt)]), 30.0,
    ...                  np.array([0.0, -40 * np.sin(tilt), 620 - 40 * np.cos(tilt)]))
    >>> depth = cylinder_depth(truth, np.zeros_like(slope), slope)
    >>> inside = np.isfinite(depth)
    >>> noisy = np.where(inside, depth + np.random.default_rng(0).normal(0, 0.5, depth.shape), np.nan)
    >>> points = (noisy[..., None] * slope)[inside]
    >>> found = object_cylinder(points, slope[inside].mean(axis=0))
    >>> round(found.radius_mm, 0), bool(abs(found.axis @ truth.axis) > np.cos(np.radians(1)))
    (30.0, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from mirrorstereo.check import check_shape
from mirrorstereo.recon.ransac import circle_algebraic, ransac_circle, ransac_plane

MIN_CYLINDER_POINTS = 200  # an object with fewer measured points keeps its surface
MIN_SIDE_POINTS = 100  # nor is a side of fewer points off the cap fitted


@dataclass(frozen=True)
class CylinderConfig:
    """Settings of :func:`object_cylinder`.

    Attributes:
        band: a point lies on the cap's plane within this fraction of the object's median depth (0.3 %, as
            :class:`~mirrorstereo.recon.faces.FacesConfig`).
        side_band_factor: a point lies on the side within this many bands of its circle (the side's depth
            scatters more than a face's: it is steep).
        cap_share: the cap's plane holds at least this share of the object's measured points, in (0, 1).
        share: the cap and the side together hold at least this share of them, in (0, 1].
        plane_ratio: the side's circle must hold more than this many times the points that the best plane
            through the side points holds (within the same band), >= 1.
        min_radius_mm, max_radius_mm: the circle's radius lies between these, mm.
        hypotheses: RANSAC's three-point samples per fit (planes and circles).
        seed: seeds the RANSAC samples.
    """

    band: float = 0.003
    side_band_factor: float = 2.0
    cap_share: float = 0.1
    share: float = 0.85
    plane_ratio: float = 1.1
    min_radius_mm: float = 5.0
    max_radius_mm: float = 200.0
    hypotheses: int = 400
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.band > 0 and self.side_band_factor >= 1):
            raise ValueError(f"band, side_band_factor: expected > 0 and >= 1, got {self.band}, "
                             f"{self.side_band_factor}")
        if not (0 < self.cap_share < 1 and 0 < self.share <= 1):
            raise ValueError(f"cap_share, share: expected values in (0, 1) and (0, 1], got {self.cap_share}, "
                             f"{self.share}")
        if not self.plane_ratio >= 1:
            raise ValueError(f"plane_ratio: expected a value >= 1, got {self.plane_ratio}")
        if not 0 < self.min_radius_mm < self.max_radius_mm:
            raise ValueError(f"min_radius_mm, max_radius_mm: expected 0 < min < max, got {self.min_radius_mm}, "
                             f"{self.max_radius_mm}")
        if self.hypotheses < 1:
            raise ValueError(f"hypotheses: expected at least 1, got {self.hypotheses}")


@dataclass(frozen=True, eq=False)
class Cylinder:
    """A cylinder cut by its visible cap, mm.

    Attributes:
        centre_mm: (3,) a point on the axis.
        axis: (3,) unit direction of the axis, pointing from the cap into the solid (away from the camera).
        radius_mm: the radius.
        cap_mm: (3,) a point on the cap's plane (normal ``axis``).
    """

    centre_mm: np.ndarray
    axis: np.ndarray
    radius_mm: float
    cap_mm: np.ndarray


def _across(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) that make a right-handed frame with the unit ``axis``."""
    first = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    first /= np.linalg.norm(first)
    return first, np.cross(axis, first)


def object_cylinder(points_mm: np.ndarray, view: np.ndarray, config: CylinderConfig = CylinderConfig(),
                    rng: np.random.Generator | None = None) -> Cylinder | None:
    """The cylinder of one object's measured points, or None where they do not make one (see the module
    docstring).

    Args:
        points_mm: (N, 3) float the object's measured points, mm.
        view: (3,) a direction the camera looks at the object along (e.g. the mean of its rays' slopes):
            the cap faces it, which orients the axis.
        config: see :class:`CylinderConfig`.
        rng: the RANSAC samples' generator; None: seeded with ``config.seed``.
    """
    check_shape(points_mm, ("N", 3), "points_mm")
    if len(points_mm) < MIN_CYLINDER_POINTS:
        return None
    rng = np.random.default_rng(config.seed) if rng is None else rng
    points = np.asarray(points_mm, np.float64)
    band = config.band * float(np.median(points[:, 2]))
    side_band = config.side_band_factor * band
    found = ransac_plane(points, band, config.hypotheses, rng)
    if found is None or found[2].sum() < config.cap_share * len(points):
        return None
    cap_mm, axis, on_cap = found
    side = points[~on_cap]
    if len(side) < MIN_SIDE_POINTS:
        return None
    first, second = _across(axis)
    across = np.c_[side @ first, side @ second]  # the side points projected along the axis, mm
    circle = ransac_circle(across, band, config.hypotheses, rng, (config.min_radius_mm, config.max_radius_mm))
    if circle is None:
        return None
    centre, radius, _ = circle
    near = np.abs(np.linalg.norm(across - centre, axis=1) - radius) < side_band
    if near.sum() < 3:
        return None
    # the circle refitted on the points near it; soft-l1 lets the wall-mixed ones beside the outline count less
    start_centre, start_radius = circle_algebraic(across[near])
    fit = least_squares(lambda p: np.linalg.norm(across[near] - p[:2], axis=1) - p[2],
                        [*start_centre, start_radius], loss="soft_l1", f_scale=band, max_nfev=100)
    centre, radius = fit.x[:2], float(fit.x[2])
    if not config.min_radius_mm < radius < config.max_radius_mm:
        return None
    on_side = np.abs(np.linalg.norm(across - centre, axis=1) - radius) < side_band
    if on_cap.sum() + on_side.sum() < config.share * len(points):
        return None
    plane = ransac_plane(side, side_band, config.hypotheses, rng)  # a flat face fits a wide circle too
    if plane is not None and config.plane_ratio * plane[2].sum() >= on_side.sum():
        return None
    inward = axis if float(np.asarray(view, np.float64) @ axis) > 0 else -axis
    return Cylinder(centre[0] * first + centre[1] * second, inward, radius, cap_mm)


def cylinder_depth(cylinder: Cylinder, offset: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """(...) float64 depth at which each ray X = offset + Z slope (offset, slope: (..., 3), mm) enters the
    cylinder cut by its cap's half-space, mm; NaN where the ray misses it."""
    check_shape(offset, slope.shape, "offset")
    o, s = np.asarray(offset, np.float64), np.asarray(slope, np.float64)
    a = cylinder.axis
    w = o - cylinder.centre_mm
    s_across, w_across = s - (s @ a)[..., None] * a, w - (w @ a)[..., None] * a
    quad = np.einsum("...k,...k->...", s_across, s_across)
    half = np.einsum("...k,...k->...", w_across, s_across)
    const = np.einsum("...k,...k->...", w_across, w_across) - cylinder.radius_mm ** 2
    disc = half * half - quad * const
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(disc)
        enter, leave = (-half - root) / quad, (-half + root) / quad
        along = s @ a  # > 0: the ray crosses the cap's plane into the solid's side
        at_cap = ((cylinder.cap_mm - o) @ a) / along
        enter = np.where(along > 0, np.maximum(enter, at_cap), enter)
        leave = np.where(along < 0, np.minimum(leave, at_cap), leave)
        hit = (disc > 0) & (enter < leave) & (enter > 0)
    return np.where(hit, enter, np.nan)

