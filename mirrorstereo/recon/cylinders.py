"""Cylinders: the surface an object's area is triangulated on, where its points make a cap and a round side.

The local quadric of :func:`~mirrorstereo.recon.surface.object_surface` rounds the edge where a cylinder's
cap meets its side, and its rim profile guesses the side's steep strip beside the outline from a few noisy
pixels: a cylinder's area came out within 5 % for 71-81 of 100 cylinders per seed set. With the true depth
on the same labels (saved arrays of seeds 200-299) the quadric gives 84 of 100, and no surface at all 99:
the surface itself, not the labels, is what the cylinders lacked.

So a cylinder is fitted whole. Its cap is the plane most of its measured points lie on (RANSAC, as a box's
face in :mod:`~mirrorstereo.recon.faces`), holding at least ``cap_share`` of them; the axis is the cap's
normal. The points off the cap, projected along the axis, lie on a circle (RANSAC over three-point circles,
then a robust least-squares refit): the axis's position and the radius. The fit is taken where the cap and
the side together hold ``share`` of the points within the band, and where the side fits its circle clearly
better than any plane (``plane_ratio``: a box's second face fits a wide circle too). Every pixel of the
label then takes the depth at which its ray enters the solid (the infinite cylinder cut by the cap's
half-space), holes included; a pixel whose ray misses it keeps the surface it had. An object seen without
its cap (the side alone, axis across the view) keeps the quadric: a circle's arc alone fixed the axis badly
in the experiments below. Where the side gives no circle (a side seen by the left view only is all holes, and
the faces would put it on the cap's plane: fresh seed 1486's cylinder -51 %), the circle is the cap's own
outline, where its points' convex hull is round to within a band (``disc_band_factor``; saved arrays of
0-699, objects within 5 %: +1 / 0 / +1 / 0 / 0 / +2 of 300 on 100-199 ... 600-699, boxes unchanged; seed
1440's cylinder +26 -> +13 %; 1486's hull is 1.3 bands round, so it stays at -51 %: at 1.5 bands it comes
to -3 %, but boxes' faces are taken too, four better and four worse).

What is left: in the misses, the cap's normal fitted to the matcher's depth comes out 1-2 degrees off the
one fitted to the true depth and the radius 1-2 mm short (saved arrays of 200-299 and 400-499, stable over
RANSAC's seeds), and a side seen at 70-80 degrees counts many times its footprint, so a degree there is
several per cent of area (seed 471's cylinder -25 %). Over all 200 cylinders of 100-199 and 400-499 the
cap's normal is 0.78 degrees off (median; a box's largest face 0.41), with no pattern by position in the view
or depth: the noise of a small plane, not a calibration tilt.

Main job (``mirrorstereo objects-check --seeds S --depth-model traced --bundle mirrorstereo/models/default``),
cylinders whose area lies within 5 % of the truth, before -> with this fit: seeds 0-9 10 -> 9 of 10, 100-199
79 -> 94 of 100, 200-299 81 -> 89, 300-399 71 -> 91, 400-499 80 -> 89, 500-599 72 -> 88, 600-699 79 -> 91
of 99, 700-799 76 -> 93, 800-899 72 -> 92, 900-999 77 -> 91; fresh 1400-1499, measured once before the cap's
outline was used: 88 (all objects 269 of 300; 89 and 270 now). Spheres unchanged, boxes within two either
way, volumes, distances and labels unchanged.
The settings were chosen on saved arrays (``--arrays DIR``, ``eval.objects.replay_areas``) of 100-199 and
400-499: a cap share of 0.05 / 0.1 / 0.2 alike; a plane ratio of 1.0-1.15 alike, 1.3 two cylinders fewer;
without the plane test, boxes the faces did not take were fitted as cylinders too. Not used: refitting the
axis jointly with the circle (saved 200-299: 86 -> 91, 100-199: 91 -> 90, 300-399: 88 -> 86), the circle
from the cap's outline (the label's outline rays on the cap's plane; 89 -> 82, and 78 with the true depth),
the cap's plane refitted on its points 2 or 4 px inside the outline (88 -> 86 / 85), the side fitted only on
points 1.5-3.5 px inside it (200-299: 86 -> 82-84), a free axis from the points' normals refitted with the
circle (the wall-mixed points beside the outline pull it off: on the true depth of 200-299 80 of 100, against
96 with the cap's normal and a RANSAC circle), and a check that the cap's points fill a disc of the side's
radius (no gain).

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
from scipy.spatial import ConvexHull, QhullError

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
        disc_cap_share, disc_band_factor: where the side gives no cylinder (too few points off the cap, or
            none that fit), one is made from the cap alone where its plane holds ``disc_cap_share`` of the
            points and the outline of its points is a circle: 90 % of their convex hull's corners lie within
            ``disc_band_factor`` bands of the circle fitted to them (a box's face misses it by a fifth of
            its size at the corners). ``disc_band_factor`` 0: never.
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
    disc_cap_share: float = 0.5
    disc_band_factor: float = 1.0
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
        if not (0 < self.disc_cap_share <= 1 and self.disc_band_factor >= 0):
            raise ValueError(f"disc_cap_share, disc_band_factor: expected a value in (0, 1] and >= 0, got "
                             f"{self.disc_cap_share}, {self.disc_band_factor}")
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


def _circle_residuals(circle: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N,) distance of points xy (N, 2) from the circle (centre x, centre y, radius), signed, mm."""
    return np.hypot(xy[:, 0] - circle[0], xy[:, 1] - circle[1]) - circle[2]


def _circle_jacobian(circle: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N, 3) derivatives of :func:`_circle_residuals` by the centre's x, y and the radius."""
    offset = xy - circle[:2]
    distance = np.maximum(np.hypot(offset[:, 0], offset[:, 1]), 1e-12)
    return np.c_[-offset / distance[:, None], -np.ones(len(xy))]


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
    found = ransac_plane(points, band, config.hypotheses, rng)
    if found is None or found[2].sum() < config.cap_share * len(points):
        return None
    cap_mm, axis, on_cap = found
    first, second = _across(axis)
    circle = _side_circle(points[~on_cap], first, second, band, on_cap.sum(), len(points), config, rng)
    if circle is None and config.disc_band_factor > 0 and on_cap.mean() >= config.disc_cap_share:
        circle = _cap_circle(np.c_[points[on_cap] @ first, points[on_cap] @ second],
                             config.disc_band_factor * band, config)
    if circle is None:
        return None
    centre, radius = circle
    inward = axis if float(np.asarray(view, np.float64) @ axis) > 0 else -axis
    return Cylinder(centre[0] * first + centre[1] * second, inward, radius, cap_mm)


def _side_circle(side: np.ndarray, first: np.ndarray, second: np.ndarray, band: float, on_cap: int, total: int,
                 config: CylinderConfig, rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    """(centre (2,), radius) in the frame (first, second) across the axis of the circle the points off the
    cap (M, 3) lie on, or None where they make none (see the module docstring)."""
    if len(side) < MIN_SIDE_POINTS:
        return None
    side_band = config.side_band_factor * band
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
    fit = least_squares(_circle_residuals, [*start_centre, start_radius], _circle_jacobian, loss="soft_l1",
                        f_scale=band, max_nfev=100, args=(across[near],))
    centre, radius = fit.x[:2], float(fit.x[2])
    if not config.min_radius_mm < radius < config.max_radius_mm:
        return None
    on_side = np.abs(np.linalg.norm(across - centre, axis=1) - radius) < side_band
    if on_cap + on_side.sum() < config.share * total:
        return None
    plane = ransac_plane(side, side_band, config.hypotheses, rng)  # a flat face fits a wide circle too
    if plane is not None and config.plane_ratio * plane[2].sum() >= on_side.sum():
        return None
    return centre, radius


def _cap_circle(across: np.ndarray, tolerance_mm: float,
                config: CylinderConfig) -> tuple[np.ndarray, float] | None:
    """(centre (2,), radius) of the circle the outline of the cap's points (N, 2, in the plane) makes, or None
    where 10 % of their convex hull's corners lie more than ``tolerance_mm`` off it."""
    if len(across) < 3:
        return None
    try:
        corners = across[ConvexHull(across).vertices]
    except QhullError:  # all on one line
        return None
    centre, radius = circle_algebraic(corners)
    off = np.abs(np.linalg.norm(corners - centre, axis=1) - radius)
    if np.quantile(off, 0.9) > tolerance_mm or not config.min_radius_mm < radius < config.max_radius_mm:
        return None
    return centre, radius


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

