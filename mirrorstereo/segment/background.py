"""The supporting background as a low-order surface in disparity, fitted robustly.

A plane in space is a plane in disparity on a rectified pinhole pair: with Z = f B / (d + offset) and
a plane n . X = c, ``d + offset = (f B / c) (n_x (u - cx) / f + n_y (v - cy) / f + n_z)``, linear in
(u, v). The matcher's constant offset keeps it linear. So a wall behind the objects is exactly
``order=1``; ``order=2`` absorbs a gently curved or folded background (wall plus floor seen far away,
residual lens model error at the periphery). ``order=3`` is for :func:`refit_background_surface` only:
once the objects are segmented, the wall's own pixels support a cubic, which follows the calibrated
model's residual at the top of a convex-mirror view that a quadratic leaves (volume closed against the
wall: median error 3.4 -> 2.2 % on development seeds 100-109).

Example:
    >>> import numpy as np
    >>> v, u = np.mgrid[0:40, 0:60].astype(np.float32)
    >>> disparity = 10 + 0.05 * u - 0.02 * v
    >>> disparity[10:20, 10:20] += 15  # an object in front
    >>> surface = fit_background_surface(disparity, np.ones_like(disparity, bool))
    >>> bool(np.allclose(surface.evaluate((40, 60))[30, 50], 10 + 0.05 * 50 - 0.02 * 30, atol=1e-3))
    True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirrorstereo.check import ValueRangeError, check_shape

MIN_FIT_PIXELS = 50  # below this a surface fit is meaningless (all-black or textureless frame)


def _design(u: np.ndarray, v: np.ndarray, order: int) -> np.ndarray:
    """(N, m) monomials of normalised coordinates: 1, u, v (order 1) plus u^2, u v, v^2 (order 2) plus
    u^3, u^2 v, u v^2, v^3 (order 3)."""
    columns = [np.ones_like(u), u, v]
    if order >= 2:
        columns += [u * u, u * v, v * v]
    if order >= 3:
        columns += [u ** 3, u * u * v, u * v * v, v ** 3]
    return np.stack(columns, axis=-1)


def _least_squares(A: np.ndarray, values: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(m,) coefficients minimising |A c - values| over the ``rows`` (N,) bool of A (N, m) and values (N,).

    By the normal equations, about twice as fast as ``np.linalg.lstsq`` on the ~100 000 rows of a full-size
    map: :func:`_design`'s monomials of coordinates normalised to about [-0.75, 0.75] keep their Gram
    matrix well conditioned (about 3e3 for the cubic), so the coefficients agree with lstsq's to ~1e-12 px.
    A nearly singular one (rows on a line or a curve too few to pin the surface) falls back to lstsq.
    """
    rows_A, rows_values = A[rows], values[rows]
    gram = rows_A.T @ rows_A
    if np.linalg.cond(gram) < 1e10:
        return np.linalg.solve(gram, rows_A.T @ rows_values)
    return np.linalg.lstsq(rows_A, rows_values, rcond=None)[0]


@dataclass(frozen=True, eq=False)
class BackgroundSurface:
    """d(u, v) = sum_i c_i m_i(u', v'), with u' = (u - w/2) / w, v' = (v - h/2) / w (px, normalised so the
    least squares are well conditioned).

    Attributes:
        coefficients: (3,), (6,) or (10,) for order 1, 2 or 3, float64, px.
        order: 1 (plane), 2 (quadratic) or 3 (cubic surface).
        size: (w, h) of the map the surface was fitted on, px.
        inlier_fraction: share of the fitted valid pixels within the inlier band, in [0, 1].
    """

    coefficients: np.ndarray
    order: int
    size: tuple[int, int]
    inlier_fraction: float

    def at(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Disparity of the surface at pixels (u, v) (any matching shapes), px, float64."""
        w, h = self.size
        un = (np.asarray(u, np.float64) - w / 2) / w
        vn = (np.asarray(v, np.float64) - h / 2) / w
        return _design(un, vn, self.order) @ self.coefficients

    def evaluate(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) float32 disparity of the surface at every pixel of a map of ``shape`` (H, W), px.

        Separable: each power of v' multiplies a polynomial in u' alone, so the map is a few outer products
        of 1-D arrays (the edge path evaluates a surface per frame; a per-pixel design matrix took ~1 ms).
        """
        w, h = self.size
        un = (np.arange(shape[1], dtype=np.float64) - w / 2) / w
        vn = (np.arange(shape[0], dtype=np.float64) - h / 2) / w
        # the monomials u'^a v'^b in _design's order
        powers = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0), (2, 1), (1, 2), (0, 3)]
        rows = {}
        for c, (a, b) in zip(self.coefficients, powers):
            rows[b] = rows.get(b, 0.0) + c * un ** a
        out = np.zeros(shape)
        for b, row in rows.items():
            out += np.outer(vn ** b, row)
        return out.astype(np.float32)


def fit_background_surface(disparity_px: np.ndarray, valid: np.ndarray, *, order: int = 1,
                           inlier_px: float = 1.0, hypotheses: int = 256, samples: int = 4000,
                           behind_weight: float = 0.5, seed: int = 0) -> BackgroundSurface | None:
    """RANSAC then least squares: the dominant far surface of a disparity map.

    Nearer objects only ever add disparity, so a hypothesis that leaves many pixels *behind* it (more
    than ``inlier_px`` below) is the front face of an object, not the wall: each such pixel costs
    ``behind_weight`` inliers in the score.

    Args:
        disparity_px: (H, W) float px (any positive-disparity convention with a constant offset).
        valid: (H, W) bool, the pixels to fit.
        order: 1 (plane) or 2 (quadratic).
        inlier_px: half width of the inlier band, px.
        hypotheses: RANSAC samples, all scored at once (vectorised).
        samples: valid pixels the hypotheses are scored on (a random subset).
        behind_weight: score penalty per pixel behind a hypothesis, in inliers.
        seed: seeds the random subsets.

    Returns:
        The surface, or None if fewer than ``MIN_FIT_PIXELS`` valid pixels exist.

    Raises:
        ShapeError: shapes differ or are not 2-D. ValueRangeError: bad order / band.
    """
    check_shape(disparity_px, ("H", "W"), "disparity_px")
    check_shape(valid, disparity_px.shape, "valid")
    if order not in (1, 2):
        raise ValueRangeError(f"order: expected 1 or 2, got {order}")
    if not inlier_px > 0:
        raise ValueRangeError(f"inlier_px: expected a positive number, got {inlier_px}")
    height, width = disparity_px.shape
    rows, cols = np.nonzero(valid & np.isfinite(disparity_px))
    if rows.size < MIN_FIT_PIXELS:
        return None
    values = disparity_px[rows, cols].astype(np.float64)
    un = (cols - width / 2) / width
    vn = (rows - height / 2) / width
    A = _design(un, vn, order)
    m = A.shape[1]
    rng = np.random.default_rng(seed)
    subset = rng.choice(rows.size, size=min(samples, rows.size), replace=False)
    A_s, d_s = A[subset], values[subset]
    picks = rng.integers(0, rows.size, size=(hypotheses, m))
    with np.errstate(all="ignore"):
        # normal equations with a tiny ridge: degenerate (collinear) samples stay solvable and score badly
        M = A[picks]
        coef = np.linalg.solve(np.einsum("hki,hkj->hij", M, M) + 1e-9 * np.eye(m),
                               np.einsum("hki,hk->hi", M, values[picks])[..., None])[..., 0]
    residual = d_s[None, :] - coef @ A_s.T  # (hypotheses, samples)
    score = (np.abs(residual) < inlier_px).sum(axis=1) - behind_weight * (residual < -inlier_px).sum(axis=1)
    score[~np.all(np.isfinite(coef), axis=1)] = -np.inf
    best = coef[int(np.argmax(score))]
    # least-squares polish on the inliers of all valid pixels (a few rounds: the band moves with the fit)
    for _ in range(3):
        inliers = np.abs(values - A @ best) < inlier_px
        if inliers.sum() < m:
            break
        best = _least_squares(A, values, inliers)
    fraction = float(np.mean(np.abs(values - A @ best) < inlier_px))
    return BackgroundSurface(best, order, (width, height), fraction)


def refit_background_surface(surface: BackgroundSurface, disparity_px: np.ndarray, valid: np.ndarray, *,
                             order: int = 3, inlier_px: float = 1.0, rounds: int = 3) -> BackgroundSurface:
    """Least squares from a fitted surface, on pixels known to be background, possibly at a higher order.

    :func:`fit_background_surface` has to tell the wall from the objects by RANSAC, which a cubic's ten
    coefficients would make fragile; once the objects are segmented, their pixels are left out and the
    inliers of the band around ``surface`` can carry a higher order.

    Args:
        surface: the starting surface (its band picks the first inliers).
        disparity_px: (H, W) float px, the map ``surface`` was fitted on.
        valid: (H, W) bool, the background pixels with a measured disparity.
        order: 1, 2 or 3, the order of the refitted surface.
        inlier_px: half width of the inlier band, px.
        rounds: least-squares rounds (the band moves with the fit).

    Returns:
        The refitted surface; ``surface`` itself where fewer inliers than coefficients remain.

    Raises:
        ShapeError: shapes differ. ValueRangeError: bad order / band.
    """
    check_shape(disparity_px, ("H", "W"), "disparity_px")
    check_shape(valid, disparity_px.shape, "valid")
    if order not in (1, 2, 3):
        raise ValueRangeError(f"order: expected 1, 2 or 3, got {order}")
    if not inlier_px > 0:
        raise ValueRangeError(f"inlier_px: expected a positive number, got {inlier_px}")
    height, width = disparity_px.shape
    rows, cols = np.nonzero(valid & np.isfinite(disparity_px))
    values = disparity_px[rows, cols].astype(np.float64)
    A = _design((cols - width / 2) / width, (rows - height / 2) / width, order)
    predicted = surface.at(cols, rows)
    best = None
    for _ in range(rounds):
        inliers = np.abs(values - predicted) < inlier_px
        if inliers.sum() < A.shape[1]:
            break
        best = _least_squares(A, values, inliers)
        predicted = A @ best
    if best is None:
        return surface
    fraction = float(np.mean(np.abs(values - predicted) < inlier_px))
    return BackgroundSurface(best, order, (width, height), fraction)
