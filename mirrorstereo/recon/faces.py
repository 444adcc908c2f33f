"""Flat-faced objects: the surface an object's area is triangulated on, where its points lie on a few planes.

:func:`~mirrorstereo.recon.surface.object_surface` smooths each object by a local quadric and completes its
rim along the outline's normal. That suits a curved object, and it fails a box in two ways: the quadric's
window rounds the edge where two faces meet, and the rim's profile replaces a side face narrower than the
rim by the front face's continuation. A face's slope is what its area hangs on (a face seen at 78 degrees
counts 4.8 times its footprint), and the few pixels across a steep face give it a noisy slope; a plane fitted
to all of a face's points gives it from hundreds.

So each object's measured points are split into planes (sequential RANSAC, refitted by total least squares
on the inliers). Where at most ``max_planes`` planes hold ``share`` of its points within ``band`` of its
depth, and they meet at ``min_angle_deg`` or more (a box's faces meet at 90 degrees; the planes that a
cylinder's curved side breaks into meet at 20-50), the object is taken as a convex flat-faced one: along each
pixel's ray the surface is entered where the ray meets the last of the object's planes, so each pixel of its
label takes the largest of its rays' depths on the planes, holes included. Spheres keep the quadric surface;
cylinders take theirs from :mod:`~mirrorstereo.recon.cylinders` (``faces_surface``'s ``cylinders``).

Main job (``mirrorstereo objects-check --seeds S --depth-model traced --bundle mirrorstereo/models/default``),
objects whose area lies within 5 % of the truth, quadric surface -> these faces: seeds 0-9 25 -> 27 of 30,
100-199 212 -> 246 of 300 (boxes 46 -> 79 of 100), 200-299 233 -> 263 (58 -> 87), 300-399 205 -> 238
(36 -> 70), 400-499 230 -> 251 (53 -> 73), 500-599 212 -> 243 (47 -> 79), 600-699 208 -> 243 of 297
(39 -> 74), 700-799 211 -> 246 (41 -> 75); fresh 900-999, measured once: 257 (boxes 85); spheres as they
were, cylinders within one either way; volumes, distances and labels do not change. The settings were chosen
on saved arrays of 200-299 (``--arrays DIR``, ``eval.objects.replay_areas``): a band of 0.2 % gave 254 of
300, 0.3 % with a share of 0.85 / 0.9 / 0.92 260 / 261 / 260; without the angle test the cylinders are taken
too (at a share of 0.85: cylinders 80 -> 48). With the true depth on the measured labels and no surface at
all, 295 of those 300 (boxes 100) are within 5 %: the boxes lacked depth, not labels. What still misses is
mostly a steep face that is mostly holes (seen only by the left view: seed 802's left face, 1147 pixels of
which 213 measured), which no plane finds and the adjacent face's plane covers, nearer than it is (-29.5 %;
the quadric's rim gave -18.5 %). A plane forced perpendicular to the ones found, fitted to the points left,
did worse (100-199: 236-240 against 240), as did leaving such objects to the quadric (217).

Example:
    >>> import numpy as np
    >>> v, u = np.mgrid[0:80, 0:80].astype(np.float64)
    >>> f = 400.0
    >>> slope = np.stack([(u - 40) / f, (v - 40) / f, np.ones_like(u)], axis=-1)
    >>> rays = (np.zeros_like(slope), slope)
    >>> # two faces of a box meeting at its nearest edge, vertical at u = 40: the planes Z = 600 -/+ X
    >>> x = (u - 40) / f
    >>> true = np.maximum(600 / (1 + x), 600 / (1 - x))
    >>> labels = np.zeros((80, 80), np.int32); labels[10:70, 10:70] = 1
    >>> noisy = true + np.random.default_rng(0).normal(0, 1.0, true.shape)
    >>> done = faces_surface(noisy, noisy, labels, rays)
    >>> inside = labels == 1
    >>> bool(np.abs(done - true)[inside].max() < 0.3)                    # the noise gone, the edge kept sharp
    True
    >>> ball = np.where(inside, 600 - np.sqrt(np.maximum(60 ** 2 - (u - 40) ** 2 - (v - 40) ** 2, 0)), 600)
    >>> bool(np.allclose(faces_surface(ball, ball, labels, rays), ball, atol=1e-3))  # no planes hold a ball
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mirrorstereo.check import check_shape
from mirrorstereo.recon.cylinders import CylinderConfig, cylinder_depth, object_cylinder
from mirrorstereo.recon.ransac import ransac_plane

MIN_FACE_POINTS = 200  # an object with fewer measured points keeps its quadric surface
CYLINDER_PLANES = 2  # objects on at most this many planes are tried as cylinders too (faces_surface)


@dataclass(frozen=True)
class FacesConfig:
    """Settings of :func:`faces_surface`.

    Attributes:
        band: a point lies on a plane within this fraction of the object's median depth (0.3 %: 1.8 mm at
            600 mm; the matcher's depth on a face facing the camera scatters by about 1 mm).
        share: the least share of the object's measured points the planes must hold, in (0, 1].
        min_angle_deg: the planes' normals must differ by at least this pairwise, degrees in [0, 90].
        max_planes: at most this many planes (a box shows at most 3 faces).
        min_plane_share: a plane holding less than this share of the object's points ends the search.
        steep_band_factor, steep_min_share: after that, with fewer than ``max_planes`` planes, one more is
            searched among the points left within ``steep_band_factor`` times the band, and kept where it
            holds ``steep_min_share`` of the points and meets the others at ``min_angle_deg``: a face seen
            almost edge-on is a few pixels wide and its depth scatters more (on saved arrays of seeds
            100-199 / 300-399 / 500-599, objects within 5 %: 240 / 234 / 241 -> 244 / 238 / 242, boxes
            75 / 66 / 79 -> 79 / 70 / 80; a factor of 2 or 6 gave 244 and 242 on 100-199, a share of 0.5 %
            or 2 % 244). ``steep_band_factor`` 0: no such search.
        hypotheses: RANSAC's three-point planes per search, scored all at once.
        seed: seeds the RANSAC samples.
    """

    band: float = 0.003
    share: float = 0.9
    min_angle_deg: float = 80.0
    max_planes: int = 3
    min_plane_share: float = 0.05
    steep_band_factor: float = 4.0
    steep_min_share: float = 0.01
    hypotheses: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.band > 0:
            raise ValueError(f"band: expected a value > 0, got {self.band}")
        if not 0 < self.share <= 1:
            raise ValueError(f"share: expected a value in (0, 1], got {self.share}")
        if not 0 <= self.min_angle_deg <= 90:
            raise ValueError(f"min_angle_deg: expected a value in [0, 90], got {self.min_angle_deg}")
        if self.max_planes < 1 or self.hypotheses < 1:
            raise ValueError(f"max_planes and hypotheses: expected at least 1, got {self.max_planes}, "
                             f"{self.hypotheses}")
        if not 0 < self.min_plane_share <= 1:
            raise ValueError(f"min_plane_share: expected a value in (0, 1], got {self.min_plane_share}")
        if not (self.steep_band_factor >= 0 and 0 < self.steep_min_share <= 1):
            raise ValueError(f"steep_band_factor, steep_min_share: expected >= 0 and a value in (0, 1], got "
                             f"{self.steep_band_factor}, {self.steep_min_share}")


def object_planes(points_mm: np.ndarray, config: FacesConfig = FacesConfig(),
                  rng: np.random.Generator | None = None) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The planes (centre (3,), unit normal (3,)) mm of one object's measured points (N, 3) mm, or None
    where they do not make a flat-faced object (see the module docstring)."""
    check_shape(points_mm, ("N", 3), "points_mm")
    if len(points_mm) < MIN_FACE_POINTS:
        return None
    rng = np.random.default_rng(config.seed) if rng is None else rng
    points = np.asarray(points_mm, np.float64)
    half_width = config.band * float(np.median(points[:, 2]))
    left = np.ones(len(points), bool)
    planes = []
    least = config.min_plane_share * len(points)
    for _ in range(config.max_planes):
        if left.sum() < max(least, 3):
            break
        found = ransac_plane(points[left], half_width, config.hypotheses, rng)
        if found is None or found[2].sum() < least:
            break
        centre, normal, inliers = found
        planes.append((centre, normal))
        left[np.flatnonzero(left)[inliers]] = False
    if not planes:
        return None
    steep = config.steep_min_share * len(points)
    if config.steep_band_factor > 0 and len(planes) < config.max_planes and left.sum() >= max(steep, 3):
        found = ransac_plane(points[left], config.steep_band_factor * half_width, config.hypotheses, rng)
        if found is not None and found[2].sum() >= steep and _least_angle_deg([*planes, found[:2]]) >= \
                config.min_angle_deg:
            planes.append(found[:2])
            left[np.flatnonzero(left)[found[2]]] = False
    if 1 - left.mean() < config.share or _least_angle_deg(planes) < config.min_angle_deg:
        return None
    return planes


def _least_angle_deg(planes: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """The smallest angle between two of the planes' normals, degrees (90 for a single plane)."""
    cosines = [abs(float(p[1] @ q[1])) for i, p in enumerate(planes) for q in planes[:i]]
    return math.degrees(math.acos(min(1.0, max(cosines)))) if cosines else 90.0


def faces_surface(depth_mm: np.ndarray, surface_mm: np.ndarray, labels: np.ndarray,
                  rays: tuple[np.ndarray, np.ndarray], config: FacesConfig | None = FacesConfig(),
                  cylinders: CylinderConfig | None = None) -> np.ndarray:
    """(H, W) float32 ``surface_mm`` with each flat-faced object's label taking its planes' depth, and with
    ``cylinders`` each object that makes a cylinder (:mod:`~mirrorstereo.recon.cylinders`) its cylinder's, mm.

    An object on at most two planes is tried as a cylinder first: a cylinder whose side shows as a narrow
    strip makes two planes at right angles too (seeds 100-199 and 400-499, saved arrays: cylinders 89 -> 91
    and 89 -> 91 of 100 within 5 %, boxes 80 -> 79 and 72 -> 74; trying those with three planes too cost 5
    boxes on 100-199).

    Args:
        depth_mm: (H, W) float measured depth, mm, NaN where none: the planes are fitted to its points.
        surface_mm: (H, W) float depth the other objects keep (:func:`~mirrorstereo.recon.object_surface`).
        labels: (H, W) int: objects 1..N, 0 background, negative no data.
        rays: (offset (H, W, 3), slope (H, W, 3)): each pixel's ray X = offset + Z slope, mm
            (:func:`~mirrorstereo.recon.pixel_rays`).
        config: see :class:`FacesConfig`; None: no object is taken on planes.
        cylinders: see :class:`~mirrorstereo.recon.cylinders.CylinderConfig`; None: no object on a cylinder.
    """
    check_shape(depth_mm, ("H", "W"), "depth_mm")
    for name, array in (("surface_mm", surface_mm), ("labels", labels)):
        check_shape(array, depth_mm.shape, name)
    offset, slope = rays
    check_shape(offset, (*depth_mm.shape, 3), "rays offset")
    check_shape(slope, (*depth_mm.shape, 3), "rays slope")
    out = np.array(surface_mm, np.float32)
    rng = None if config is None else np.random.default_rng(config.seed)
    depth = np.asarray(depth_mm, np.float64)
    measured = np.isfinite(depth)
    for label in np.unique(labels[labels > 0]):  # a loop over objects
        own = labels == label
        use = own & measured
        points = offset[use] + depth[use][:, None] * slope[use]
        planes = None if config is None else object_planes(points, config, rng)
        o, s = offset[own].astype(np.float64), slope[own].astype(np.float64)
        cylinder = None
        if cylinders is not None and (planes is None or len(planes) <= CYLINDER_PLANES):
            # each object's own samples: its fit does not depend on the other objects in the frame
            cylinder = object_cylinder(points, s.mean(axis=0), cylinders,
                                       np.random.default_rng((cylinders.seed, int(label))))
        if cylinder is not None:
            entry = cylinder_depth(cylinder, o, s)
        elif planes is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                # where the ray meets each plane; behind the camera (the plane faces away) is negative
                entry = np.max([((centre - o) @ normal) / (s @ normal) for centre, normal in planes], axis=0)
        else:
            continue
        out[own] = np.where(np.isfinite(entry) & (entry > 0), entry, out[own])
    return out
