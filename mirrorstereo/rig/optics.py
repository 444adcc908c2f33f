"""The transformation chain of the rig, one function per step, vectorised over leading axes.

world --(R, T)--> camera --(x/z, y/z)--> normalised --(k1, k2, k3)--> distorted --(K)--> pixel

plus the law of reflection. Arrays carry points in their last axis: (..., 3) for 3D points in mm,
(..., 2) for image points (x, y). Radial distortion follows OpenCV's convention (ideal -> distorted is the
forward polynomial) so that calibrated coefficients carry over unchanged.

Example:
    >>> import numpy as np
    >>> xy = np.array([[0.3, -0.2]])
    >>> k = (-0.2, 0.05, 0.01)
    >>> bool(np.allclose(undistort_normalised(distort_normalised(xy, k), k), xy, atol=1e-12))
    True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def world_to_camera(points_mm: np.ndarray, R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """X_c = R X_w + T. points_mm: (..., 3) mm; R: (3, 3); T: (3,) mm. Returns (..., 3) mm."""
    return points_mm @ np.asarray(R).T + np.asarray(T)


def camera_to_world(points_mm: np.ndarray, R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_camera`: X_w = R^T (X_c - T)."""
    return (points_mm - np.asarray(T)) @ np.asarray(R)


def project_normalised(points_mm: np.ndarray) -> np.ndarray:
    """Perspective division. points_mm: (..., 3) camera frame, z > 0. Returns (..., 2) (x/z, y/z)."""
    return points_mm[..., :2] / points_mm[..., 2:3]


def distort_normalised(xy: np.ndarray, k: Sequence[float]) -> np.ndarray:
    """Radial distortion x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6). xy: (..., 2) normalised; k: (k1, k2, k3)."""
    k1, k2, k3 = (float(v) for v in k)
    r2 = np.sum(xy * xy, axis=-1, keepdims=True)
    return xy * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))


def undistort_normalised(xy_d: np.ndarray, k: Sequence[float], iterations: int = 40) -> np.ndarray:
    """Invert :func:`distort_normalised` by Newton's method on the radius (vectorised).

    Valid inside the monotonic part of the polynomial (before its fold); ``xy_d``: (..., 2).
    """
    k1, k2, k3 = (float(v) for v in k)
    rd = np.sqrt(np.sum(xy_d * xy_d, axis=-1, keepdims=True))
    r = rd.copy()
    for _ in range(iterations):
        r2 = r * r
        f = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) - rd
        df = 1 + r2 * (3 * k1 + r2 * (5 * k2 + r2 * 7 * k3))
        step = f / df
        r = r - step
        if np.max(np.abs(step), initial=0.0) < 1e-15:  # Newton converges quadratically: stop early
            break
    scale = np.divide(r, rd, out=np.ones_like(rd), where=rd > 0)
    return xy_d * scale


def normalised_to_pixel(xy: np.ndarray, K: np.ndarray) -> np.ndarray:
    """u = fx x + s y + cx, v = fy y + cy. xy: (..., 2) normalised; K: (3, 3). Returns (..., 2) px."""
    u = K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2]
    v = K[1, 1] * xy[..., 1] + K[1, 2]
    return np.stack([u, v], axis=-1)


def pixel_to_normalised(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Inverse of :func:`normalised_to_pixel`. uv: (..., 2) px. Returns (..., 2)."""
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y], axis=-1)


def sensor_to_pixel(xy_mm: np.ndarray, pixel_size_mm: Sequence[float],
                    principal_point_px: Sequence[float]) -> np.ndarray:
    """The seed paper's pixel mapping: u = x / sx + cx, v = y / sy + cy (sensor mm -> px)."""
    return xy_mm / np.asarray(pixel_size_mm, dtype=np.float64) + np.asarray(principal_point_px, dtype=np.float64)


def project_points(points_mm: np.ndarray, K: np.ndarray, k: Sequence[float],
                   R: np.ndarray | None = None, T: np.ndarray | None = None) -> np.ndarray:
    """The whole chain world -> pixel. points_mm: (..., 3). Returns (..., 2) px."""
    if R is not None:
        points_mm = world_to_camera(points_mm, R, np.zeros(3) if T is None else T)
    return normalised_to_pixel(distort_normalised(project_normalised(points_mm), k), K)


def pixel_rays(uv: np.ndarray, K: np.ndarray, k: Sequence[float]) -> np.ndarray:
    """Unit ray directions (camera frame) through pixels ``uv`` (..., 2) of a distorted camera."""
    xy = undistort_normalised(pixel_to_normalised(uv, K), k)
    d = np.concatenate([xy, np.ones_like(xy[..., :1])], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def reflect(directions: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Law of reflection r = d - 2 (d . n) n. directions, normals: (..., 3), normals of unit length."""
    return directions - 2.0 * np.sum(directions * normals, axis=-1, keepdims=True) * normals


def reflection_matrix(normal: Sequence[float]) -> np.ndarray:
    """(3, 3) Householder matrix I - 2 n n^T of the plane with unit ``normal`` (det = -1)."""
    n = np.asarray(normal, dtype=np.float64)
    return np.eye(3) - 2.0 * np.outer(n, n)


def rotation_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """(3,) axis-angle vector of a proper rotation (OpenCV's Rodrigues, without OpenCV)."""
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    if angle < 1e-12:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(angle))
    return axis * angle


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (R, t) minimising |R source + t - target|^2 over (N, 3) point sets."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    U, _, Vt = np.linalg.svd((source - cs).T @ (target - ct))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, ct - R @ cs
