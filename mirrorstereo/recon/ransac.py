"""Robust fits of the simple shapes objects are measured on: planes in 3D, circles in 2D (RANSAC).

Each draws its minimal samples (three points) all at once, scores every hypothesis on one random subset of
the points, and refits the best on its inliers by least squares a few times: vectorised over hypotheses,
never a loop over points.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> xy = rng.uniform(-50, 50, (400, 2)); z = 600 + 0.5 * xy[:, 0]           # the plane Z = 600 + X / 2
    >>> points = np.c_[xy, z + rng.normal(0, 0.2, 400)]
    >>> points[:40, 2] += 30                                                     # a tenth of outliers
    >>> centre, normal, inliers = ransac_plane(points, 1.0, 100, rng)
    >>> bool(abs(abs(normal @ np.array([-0.5, 0, 1]) / np.hypot(0.5, 1)) - 1) < 1e-3), int(inliers.sum())
    (True, 360)
    >>> angle = rng.uniform(0, np.pi, 300)                                       # half of a circle of 25 mm
    >>> arc = np.c_[3 + 25 * np.cos(angle), -4 + 25 * np.sin(angle)] + rng.normal(0, 0.1, (300, 2))
    >>> found = ransac_circle(arc, 0.5, 200, rng, (5.0, 100.0))
    >>> np.round(found[0], 1).tolist(), round(found[1], 1)
    ([3.0, -4.0], 25.0)
"""

from __future__ import annotations

import numpy as np

from mirrorstereo.check import check_shape

SCORED_POINTS = 2000  # each hypothesis is scored on a random subset of this many points
REFITS = 3  # least-squares refits of the best hypothesis on its inliers


def plane_tls(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), unit normal (3,)) of the total-least-squares plane of points (N, 3)."""
    centre = points.mean(axis=0)
    return centre, np.linalg.svd(points - centre, full_matrices=False)[2][2]


def ransac_plane(points: np.ndarray, half_width: float, hypotheses: int, rng: np.random.Generator):
    """The plane most of ``points`` (N, 3) lie within ``half_width`` of: (centre (3,), unit normal (3,),
    inliers (N,) bool), the best of ``hypotheses`` three-point planes refitted on its inliers (total least
    squares); None where no three points span a plane."""
    check_shape(points, ("N", 3), "points")
    picks = rng.integers(0, len(points), (hypotheses, 3))
    a, b, c = points[picks[:, 0]], points[picks[:, 1]], points[picks[:, 2]]
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    usable = norm > 1e-9
    normals, a = normals[usable] / norm[usable, None], a[usable]
    if len(a) == 0:
        return None
    scored = points[rng.choice(len(points), min(len(points), SCORED_POINTS), replace=False)]
    distance = np.abs(scored @ normals.T - np.einsum("hk,hk->h", normals, a)[None, :])  # (scored, hypotheses)
    best = int(np.argmax((distance < half_width).sum(axis=0)))
    inliers = np.abs((points - a[best]) @ normals[best]) < half_width
    centre, normal = a[best], normals[best]
    for _ in range(REFITS):
        if inliers.sum() < 3:
            break
        centre, normal = plane_tls(points[inliers])
        inliers = np.abs((points - centre) @ normal) < half_width
    return centre, normal, inliers


def circle_algebraic(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """(centre (2,), radius) of the algebraic (Kasa) least-squares circle of points (N, 2), N >= 3."""
    design = np.c_[2 * xy, np.ones(len(xy))]
    solution = np.linalg.lstsq(design, (xy ** 2).sum(axis=1), rcond=None)[0]
    centre = solution[:2]
    return centre, float(np.sqrt(max(solution[2] + centre @ centre, 0.0)))


def ransac_circle(xy: np.ndarray, half_width: float, hypotheses: int, rng: np.random.Generator,
                  radius_range: tuple[float, float]):
    """The circle most of ``xy`` (N, 2) lie within ``half_width`` of, its radius in ``radius_range``:
    (centre (2,), radius, inliers (N,) bool), the best of ``hypotheses`` circles through three points refitted
    on its inliers (algebraic least squares); None where no three points make such a circle."""
    check_shape(xy, ("N", 2), "xy")
    picks = rng.integers(0, len(xy), (hypotheses, 3))
    (ax, ay), (bx, by), (cx, cy) = (xy[picks[:, k]].T for k in range(3))
    twice_area = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    usable = np.abs(twice_area) > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):  # the circumcentres of the samples
        a2, b2, c2 = ax ** 2 + ay ** 2, bx ** 2 + by ** 2, cx ** 2 + cy ** 2
        centres = np.stack([a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by),
                            a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)], axis=1) / twice_area[:, None]
    radii = np.hypot(ax - centres[:, 0], ay - centres[:, 1])
    usable &= (radii > radius_range[0]) & (radii < radius_range[1])
    centres, radii = centres[usable], radii[usable]
    if len(radii) == 0:
        return None
    scored = xy[rng.choice(len(xy), min(len(xy), SCORED_POINTS), replace=False)]
    # within half_width of the circle: (r - w)^2 < d^2 < (r + w)^2, no square root over (scored, hypotheses)
    squared = (scored[:, :1] - centres[:, 0]) ** 2 + (scored[:, 1:] - centres[:, 1]) ** 2
    near = (squared > np.maximum(radii - half_width, 0.0) ** 2) & (squared < (radii + half_width) ** 2)
    best = int(np.argmax(near.sum(axis=0)))
    centre, radius = centres[best], float(radii[best])
    for _ in range(REFITS):
        inliers = np.abs(np.linalg.norm(xy - centre, axis=1) - radius) < half_width
        if inliers.sum() < 3:
            break
        centre, radius = circle_algebraic(xy[inliers])
    return centre, radius, np.abs(np.linalg.norm(xy - centre, axis=1) - radius) < half_width
