"""Pictures for people: colour-mapped disparity and depth, and a point cloud seen from three viewpoints.

Example:
    >>> import numpy as np
    >>> d = np.linspace(0, 10, 12, dtype=np.float32).reshape(3, 4)
    >>> colour_map(d, np.ones((3, 4), bool)).shape
    (3, 4, 3)
"""

from __future__ import annotations

import cv2
import numpy as np


def colour_map(values: np.ndarray, valid: np.ndarray, lo: float | None = None, hi: float | None = None,
               invert: bool = False) -> np.ndarray:
    """(H, W) values -> (H, W, 3) uint8 BGR with the turbo colour map; invalid pixels black.

    ``lo``/``hi`` default to the 1st/99th percentile of the valid values; ``invert`` maps low values to
    warm colours (for depth, so that near looks like high disparity).
    """
    valid = valid & np.isfinite(values)
    out = np.zeros(values.shape + (3,), np.uint8)
    if not valid.any():
        return out
    vals = values[valid]
    lo = float(np.percentile(vals, 1)) if lo is None else lo
    hi = float(np.percentile(vals, 99)) if hi is None else hi
    scaled = np.clip((values - lo) / max(hi - lo, 1e-9), 0, 1)
    if invert:
        scaled = 1 - scaled
    mapped = cv2.applyColorMap(np.nan_to_num(scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    out[valid] = mapped[valid]
    return out


def _rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return rx @ ry


def render_cloud(points_mm: np.ndarray, colors_bgr: np.ndarray, yaw_deg: float, pitch_deg: float,
                 size: tuple[int, int] = (360, 300), point_px: int = 2) -> np.ndarray:
    """Perspective view of a cloud from a camera orbiting its median point, with a z-buffer.

    points_mm: (N, 3) in a camera frame (x right, y down, z forward); colors_bgr: (N, 3) uint8. The
    viewing camera keeps the original camera's distance to the median point, turned by ``yaw_deg`` about
    the vertical and ``pitch_deg`` about the horizontal axis. Returns (h, w, 3) uint8 BGR.
    """
    w, h = size
    image = np.full((h, w, 3), 24, np.uint8)
    if len(points_mm) == 0:
        cv2.putText(image, "empty cloud", (10, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (200, 200, 200), 1)
        return image
    centre = np.median(points_mm, axis=0)
    distance = max(float(np.linalg.norm(centre)), 1.0)
    p = (points_mm - centre) @ _rotation(yaw_deg, pitch_deg).T
    p[:, 2] += distance
    ahead = p[:, 2] > 0.05 * distance  # drop points behind (or at) the viewing camera
    p, colors_bgr = p[ahead], colors_bgr[ahead]
    xy = p[:, :2] / p[:, 2:3]
    extent = np.percentile(np.abs(xy), 98, axis=0)
    focal = 0.45 * min(w / max(extent[0], 1e-6), h / max(extent[1], 1e-6))
    u = np.round(xy[:, 0] * focal + w / 2).astype(np.int64)
    v = np.round(xy[:, 1] * focal + h / 2).astype(np.int64)
    depth = p[:, 2]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, depth, colors = u[inside], v[inside], depth[inside], colors_bgr[inside]
    # far to near, so nearer points overwrite: a z-buffer by painter's order, vectorised
    order = np.argsort(-depth, kind="stable")
    u, v, colors = u[order], v[order], colors[order]
    for du in range(point_px):
        for dv in range(point_px):
            uu, vv = np.clip(u + du, 0, w - 1), np.clip(v + dv, 0, h - 1)
            image[vv, uu] = colors
    return image


def cloud_three_views(points_mm: np.ndarray, colors_bgr: np.ndarray, size: tuple[int, int] = (360, 300)) -> np.ndarray:
    """The cloud from the front, from the left and from above, side by side, labelled."""
    views = []
    for label, yaw, pitch in (("front", 0.0, 0.0), ("left", 60.0, 0.0), ("above", 0.0, -70.0)):
        view = render_cloud(points_mm, colors_bgr, yaw, pitch, size)
        cv2.putText(view, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (230, 230, 230), 1)
        views.append(view)
    return np.hstack(views)
