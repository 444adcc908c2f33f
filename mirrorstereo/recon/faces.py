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

The planes are then taken as faces of a cuboid (``FacesConfig.cuboid``, :func:`cuboid_planes`; session 24):
refitted with their normals at right angles, so that a steep face's slope comes from its neighbours' hundreds
of points as well as its own few; the faces no plane was found on completed through the found faces' edge,
at right angles to them (a steep face all holes, or a face past the cut seen as a strip of outline, took the
found planes' continuation before: seed 802's -29.5 %); a plane that leaves points outside it dropped; each
face counted only where it faces the ray. And an object whose points the planes do not hold within the band
is searched again within 1.5 bands (``wide_band_factor``: a face-on box whose depth scatters more fell to the
quadric; only where the planes held 75 % and the object is no cylinder). Each object draws its own RANSAC
samples. On saved arrays (``replay_areas``), boxes within 5 % of 100: 100-199 79 -> 87 -> 91 (cuboid, then the
wider band), 200-299 90 -> 95 -> 97, 300-399 72 -> 83 -> 87, 400-499 73 -> 85 -> 86, 500-599 79 -> 87 -> 91,
600-699 74 -> 88 -> 91 (the right angles alone: 82, 91, 76, 75, 78, 80); spheres and cylinders unchanged. Main
job (``objects-check``), areas within 5 %: 0-9 26 -> 27 of 30, 100-199 261 -> 273, 200-299 272 -> 280, 300-399
260 -> 276, 400-499 261 -> 273, 500-599 259 -> 271, 600-699 255 -> 272 of 297, 700-799 265 -> 273, 800-899
264 -> 278, 900-999 272 -> 278 (all of 0-999: 2395 -> 2501 of 2727, boxes 717 -> 822 of 909, cylinders 827 ->
828, spheres 851 as they were); fresh 1500-1599, measured once: 273 of 300 (boxes 89). Volumes,
distances and labels do not change. What the boxes still miss is mostly a face seen at 79-83 degrees whose
blocks the truth cuts in part and the estimate, a degree steeper or shallower, all or none of (24 of the 52
boxes still missed on the saved arrays of 100-199, 300-399, 400-499, 500-599, 600-699). Not used: leaving a ray
that misses the cuboid (entry after exit) to the quadric, where a completed side facing it only at a grazing
angle puts it 100 mm deep (boxes 4 fewer over those sets: the grazing pixels' blocks are cut either way).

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

import cv2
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
        wide_band_factor: where the planes do not hold the points within the band, they are searched again
            within this many times it (its steep search too): the matcher's depth on some faces scatters more,
            and a face-on box then fell to the quadric, which rounds its edges (seed 660's box +14 %; on saved
            arrays of 100-199 / 300-399 / 600-699 boxes 87 / 83 / 88 -> 92 / 86 / 91 of 100, cylinders and
            spheres unchanged; a factor of 2 gave 93 / 86 / 93 but cost cylinders 2 / 0 / 1). 0: no second search.
        wide_min_share: the second search only where the first one's planes hold this share of the points: a
            ball's hold 35-63 % (10th-90th percentile, saved arrays of 100-199 and 600-699) and no wider band
            makes it flat-faced, the boxes the wider band took held 88 % or more; the search cost 5 ms a frame.
        hypotheses: RANSAC's three-point planes per search, scored all at once.
        seed: seeds the RANSAC samples.
        cuboid: the planes are taken as faces of a cuboid (:func:`cuboid_planes`): refitted with their
            normals at right angles, the faces no plane was found on completed along the found ones' edges,
            and each counted only where it faces the ray. False: the planes as found, each pixel on the
            farthest of them.
        edge_quantile: a completed face lies at this quantile of the found faces' points along its normal
            (their edge; 0.999: a stray point or two does not move it; 0.995 gave 6 boxes fewer within 5 %
            on saved arrays of 100-199, 300-399, 400-499, 600-699).
        max_outside, outside_band_factor: a plane other than the largest that leaves more than
            ``max_outside`` of the object's points more than ``outside_band_factor`` bands outside it is
            no face of a convex object and is dropped (``max_outside`` 1: none dropped).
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
    wide_band_factor: float = 1.5
    wide_min_share: float = 0.75
    cuboid: bool = True
    edge_quantile: float = 0.999
    max_outside: float = 0.05
    outside_band_factor: float = 2.0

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
        if not (self.wide_band_factor == 0 or self.wide_band_factor >= 1) or not 0 <= self.wide_min_share <= 1:
            raise ValueError(f"wide_band_factor, wide_min_share: expected 0 or a value >= 1, and a value in [0, 1], "
                             f"got {self.wide_band_factor}, {self.wide_min_share}")
        if not 0.5 < self.edge_quantile <= 1:
            raise ValueError(f"edge_quantile: expected a value in (0.5, 1], got {self.edge_quantile}")
        if not (0 <= self.max_outside <= 1 and self.outside_band_factor > 0):
            raise ValueError(f"max_outside, outside_band_factor: expected a value in [0, 1] and > 0, got "
                             f"{self.max_outside}, {self.outside_band_factor}")


def object_planes(points_mm: np.ndarray, config: FacesConfig = FacesConfig(),
                  rng: np.random.Generator | None = None) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The planes (centre (3,), unit normal (3,)) mm of one object's measured points (N, 3) mm, or None
    where they do not make a flat-faced object (see the module docstring)."""
    check_shape(points_mm, ("N", 3), "points_mm")
    found = _planes_and_inliers(points_mm, config, np.random.default_rng(config.seed) if rng is None else rng)
    return None if found is None else found[0]


def _planes_and_inliers(points_mm: np.ndarray, config: FacesConfig, rng: np.random.Generator
                        ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray]] | None:
    """:func:`object_planes`'s planes and the indices into ``points_mm`` of each one's inliers."""
    first = _first_search(points_mm, config, rng)
    if first is None:
        return None
    return first[:2] if _flat_faced(*first, config) else _wider_search(points_mm, first[2], config, rng)


def _first_search(points_mm: np.ndarray, config: FacesConfig, rng: np.random.Generator
                  ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray], float] | None:
    """:func:`_plane_search` within the band; None where the object has too few points for planes."""
    if len(points_mm) < MIN_FACE_POINTS:
        return None
    points = np.asarray(points_mm, np.float64)
    return _plane_search(points, config.band * float(np.median(points[:, 2])), config, rng)


def _wider_search(points_mm: np.ndarray, held: float, config: FacesConfig, rng: np.random.Generator
                  ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray]] | None:
    """The planes within ``wide_band_factor`` bands where those within the band held ``held`` of the points,
    at least ``wide_min_share``; None where there is no such search or its planes make no flat-faced object."""
    if config.wide_band_factor == 0 or held < config.wide_min_share:
        return None
    points = np.asarray(points_mm, np.float64)
    found = _plane_search(points, config.wide_band_factor * config.band * float(np.median(points[:, 2])), config,
                          rng)
    return found[:2] if _flat_faced(*found, config) else None


def _flat_faced(planes: list[tuple[np.ndarray, np.ndarray]], inliers: list[np.ndarray], held: float,
                config: FacesConfig) -> bool:
    """Whether the planes make a flat-faced object: they hold ``share`` of its points and meet at
    ``min_angle_deg`` or more."""
    return bool(planes) and held >= config.share and _least_angle_deg(planes) >= config.min_angle_deg


def _plane_search(points: np.ndarray, half_width: float, config: FacesConfig, rng: np.random.Generator
                  ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray], float]:
    """Sequential RANSAC planes within ``half_width`` mm, then the steep search: the planes, each one's
    inliers (indices into the points (N, 3)) and the share of the points they hold."""
    left = np.ones(len(points), bool)
    planes, inliers = [], []
    least = config.min_plane_share * len(points)
    for _ in range(config.max_planes):
        if left.sum() < max(least, 3):
            break
        found = ransac_plane(points[left], half_width, config.hypotheses, rng)
        if found is None or found[2].sum() < least:
            break
        centre, normal, on = found
        planes.append((centre, normal))
        inliers.append(np.flatnonzero(left)[on])
        left[inliers[-1]] = False
    steep = config.steep_min_share * len(points)
    if planes and config.steep_band_factor > 0 and len(planes) < config.max_planes and left.sum() >= max(steep, 3):
        found = ransac_plane(points[left], config.steep_band_factor * half_width, config.hypotheses, rng)
        if found is not None and found[2].sum() >= steep and _least_angle_deg([*planes, found[:2]]) >= \
                config.min_angle_deg:
            planes.append(found[:2])
            inliers.append(np.flatnonzero(left)[found[2]])
            left[inliers[-1]] = False
    return planes, inliers, float(1 - left.mean())


def cuboid_planes(points_mm: np.ndarray, planes: list[tuple[np.ndarray, np.ndarray]], inliers: list[np.ndarray],
                  view: np.ndarray, config: FacesConfig = FacesConfig()) -> list[tuple[np.ndarray, np.ndarray]]:
    """The faces (point (3,), outward unit normal (3,)) mm of the cuboid that an object's planes bound.

    * Each plane's normal is turned to face the camera (against ``view``). A plane other than the first that
      leaves more than ``max_outside`` of the points more than ``outside_band_factor`` bands outside it is
      dropped: a convex object's points all lie behind its faces, and the steep search sometimes takes the
      strays of the outline for a face.
    * Two or three planes are refitted together with their normals at right angles, the rotation that
      least-squares their inliers' distances (:func:`_orthogonal_normals`): a steep face's few pixels give
      it a noisy normal of its own, its neighbours' hundreds a good one (its slope decides its area).
    * The cuboid's faces that no plane was found on (a steep face mostly holes, or one at 85 degrees seen as
      a strip of outline) are completed: along each axis the found faces do not hold (with two, the one at
      right angles to both; with one, the sides of the least-area rectangle that holds its points in its
      plane), a face on each side through the found faces' points' ``edge_quantile`` along it. Without
      them the strip beyond the found faces' edges took their continuation, a slope the face does not have.

    Args:
        points_mm: (N, 3) the object's measured points, mm.
        planes: from :func:`object_planes` (centre (3,), unit normal (3,)), the largest first.
        inliers: for each plane the indices into ``points_mm`` of its points.
        view: (3,) direction the camera sees the object along (the mean of its rays' slopes).
        config: the band, ``max_outside``, ``outside_band_factor`` and ``edge_quantile``.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> face = np.c_[rng.uniform(-30, 30, (400, 2)), np.full(400, 600.0)]   # a square face-on at 600 mm
        >>> faces = cuboid_planes(face, [(np.array([0, 0, 600.0]), np.array([0, 0, 1.0]))], [np.arange(400)],
        ...                       np.array([0, 0, 1.0]))
        >>> len(faces), faces[0][1].tolist()      # the face turned to the camera, and its four sides
        (5, [-0.0, -0.0, -1.0])
        >>> sorted(round(float(abs(p @ n))) for p, n in faces[1:])   # the sides at the points' edges
        [30, 30, 30, 30]
    """
    check_shape(points_mm, ("N", 3), "points_mm")
    points = np.asarray(points_mm, np.float64)
    view = np.asarray(view, np.float64)
    half_width = config.band * float(np.median(points[:, 2]))
    faces, kept = [], []
    for k, (centre, normal) in enumerate(planes):
        normal = -normal if normal @ view > 0 else normal
        outside = np.mean((points - centre) @ normal > config.outside_band_factor * half_width)
        if k == 0 or outside <= config.max_outside:
            faces.append((centre, normal))
            kept.append(inliers[k])
    if len(faces) >= 2:
        scatters = [np.cov(points[on].T, bias=True) * len(on) for on in kept]
        normals = _orthogonal_normals([n for _, n in faces], scatters)
        faces = [(points[on].mean(axis=0), n) for on, n in zip(kept, normals)]
    found = points[np.concatenate(kept)]
    if len(faces) == 2:
        axis = np.cross(faces[0][1], faces[1][1])
        axes = [axis / np.linalg.norm(axis)]
    elif len(faces) == 1:
        axes = _rectangle_axes(found, *faces[0])
    else:
        axes = []
    for axis in axes:
        along = found @ axis
        high, low = np.quantile(along, config.edge_quantile), np.quantile(along, 1 - config.edge_quantile)
        faces += [(high * axis, axis), (low * axis, -axis)]
    return faces


def convex_depth(faces: list[tuple[np.ndarray, np.ndarray]], offset: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """(N,) float64 depth, mm, at which each ray X = offset + Z slope enters the convex object the faces
    (point (3,), outward unit normal (3,)) bound: the largest of its depths on the faces it meets from outside
    (those facing it, slope . normal < 0); -inf where it faces none.

    Args:
        faces: e.g. from :func:`cuboid_planes`, mm.
        offset, slope: (N, 3) the rays, mm and mm per mm of depth.

    Example:
        >>> rays = (np.zeros((2, 3)), np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0]]))
        >>> edge = np.array([0.0, 0.0, 600.0])           # a wedge, its edge on the axis
        >>> wedge = [(edge, np.array([0.6, 0.0, -0.8])), (edge, np.array([-0.6, 0.0, -0.8]))]
        >>> convex_depth(wedge, *rays).round(1).tolist()
        [600.0, 960.0]
        >>> back = (np.array([0.0, 0.0, 700.0]), np.array([0.0, 0.0, 1.0]))   # faces away: not an entry
        >>> convex_depth(wedge + [back], *rays).round(1).tolist()
        [600.0, 960.0]
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        depths = [np.where(slope @ normal < 0, ((point - offset) @ normal) / (slope @ normal), -np.inf)
                  for point, normal in faces]
    return np.max(depths, axis=0)


def _orthogonal_normals(normals: list[np.ndarray], scatters: list[np.ndarray],
                        iterations: int = 20) -> list[np.ndarray]:
    """Two or three mutually orthogonal unit normals near ``normals``, the columns of the rotation that
    minimises sum_k n_k^T S_k n_k (S_k (3, 3): the scatter of face k's inliers about their mean, mm^2), each
    with the sign of the normal it replaces.

    Newton's method on a small rotation of the current frame (n_k -> exp([d]x) n_k, the cost's gradient and
    Hessian in d taken at 0), from the first normal and the second made orthogonal to it: a few steps to
    1e-12 rad, 0.2 ms (scipy's BFGS on the rotation vector: the same frame within 2e-6 degrees in 6.6 ms).
    """
    first = normals[0] / np.linalg.norm(normals[0])
    second = normals[1] - (normals[1] @ first) * first
    second /= np.linalg.norm(second)
    basis = np.stack([first, second, np.cross(first, second)], axis=1)
    for _ in range(iterations):
        gradient, hessian = np.zeros(3), np.zeros((3, 3))
        for normal, scatter in zip(basis.T, scatters):
            cross = np.cross(np.eye(3), normal)  # [n]x: [n]x d = n x d, so d x n = -[n]x d
            pulled = scatter @ normal
            gradient -= 2 * cross.T @ pulled
            hessian += 2 * (cross.T @ scatter @ cross + 0.5 * (np.outer(pulled, normal) + np.outer(normal, pulled))
                            - (normal @ pulled) * np.eye(3))
        values, vectors = np.linalg.eigh(hessian)
        # |eigenvalues|: away from the minimum a saddle's direction is still walked downhill
        step = -(vectors / np.maximum(np.abs(values), 1e-12 * np.abs(values).max())) @ (vectors.T @ gradient)
        step *= min(1.0, 0.1 / max(float(np.linalg.norm(step)), 1e-300))  # at most 0.1 rad a step
        basis = cv2.Rodrigues(step)[0] @ basis  # not scipy's Rotation: it looks for torch, which the edge must not load
        if np.linalg.norm(step) < 1e-12:
            break
    return [basis[:, k] * np.sign(basis[:, k] @ normal) for k, normal in enumerate(normals)]


def _rectangle_axes(points: np.ndarray, centre: np.ndarray, normal: np.ndarray) -> list[np.ndarray]:
    """The two in-plane directions (3,) of the sides of the least-area rectangle that holds the points
    (N, 3) projected into the plane (centre, unit normal)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    across = np.cross(normal, helper)
    across /= np.linalg.norm(across)
    down = np.cross(normal, across)
    flat = (points - centre) @ np.stack([across, down], axis=1)
    angle = math.radians(cv2.minAreaRect(flat.astype(np.float32))[2])
    side = math.cos(angle) * across + math.sin(angle) * down
    return [side, np.cross(normal, side)]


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
    boxes on 100-199). An object the planes do not hold within the band is tried as a cylinder before the
    wider band's planes (``FacesConfig.wide_band_factor``), which would take some cylinders as three planes.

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
    depth = np.asarray(depth_mm, np.float64)
    measured = np.isfinite(depth)
    for label in np.unique(labels[labels > 0]):  # a loop over objects
        own = labels == label
        use = own & measured
        points = offset[use] + depth[use][:, None] * slope[use]
        # each object its own samples: its fits do not depend on the frame's other objects
        rng = None if config is None else np.random.default_rng((config.seed, int(label)))
        first = None if config is None else _first_search(points, config, rng)
        found = first[:2] if first is not None and _flat_faced(*first, config) else None
        o, s = offset[own].astype(np.float64), slope[own].astype(np.float64)
        cylinder = None
        if cylinders is not None and (found is None or len(found[0]) <= CYLINDER_PLANES):
            cylinder = object_cylinder(points, s.mean(axis=0), cylinders,
                                       np.random.default_rng((cylinders.seed, int(label))))
        if cylinder is None and found is None and first is not None:
            # not flat-faced within the band, and no cylinder: planes within the wider band
            found = _wider_search(points, first[2], config, rng)
        planes = None if found is None else found[0]
        if cylinder is not None:
            entry = cylinder_depth(cylinder, o, s)
        elif planes is not None and config.cuboid:
            entry = convex_depth(cuboid_planes(points, *found, s.mean(axis=0), config), o, s)
        elif planes is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                # where the ray meets each plane; behind the camera (the plane faces away) is negative
                entry = np.max([((centre - o) @ normal) / (s @ normal) for centre, normal in planes], axis=0)
        else:
            continue
        out[own] = np.where(np.isfinite(entry) & (entry > 0), entry, out[own])
    return out
