"""The ray tracer of the physical rig: camera ray -> mirror cap (law of reflection) -> nearest surface.

The first half of every path (camera to mirror) depends only on the rig, so :class:`MirrorRays` traces it
once per rig and supersampling factor and every frame reuses it; a frame then costs one intersection
per primitive over all reflected rays. Everything is vectorised over rays (float64 numpy).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from mirrorstereo.rig.optics import pixel_rays, reflect
from mirrorstereo.rig.spec import MirrorSpec, RigSpec


def intersect_mirror(mirror: MirrorSpec, side: int, o: np.ndarray, d: np.ndarray):
    """Hit of rays (o, d) (N, 3) with one mirror cap, clipped to its half-space ``side * x > 0``.

    Returns:
        t: (N,) ray parameter, inf for a miss.
        normal: (N, 3) outward unit surface normal at the hit (toward the camera).
    """
    n = np.asarray(mirror.normal)
    vertex = np.asarray(mirror.vertex_mm)
    if mirror.planar:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((vertex - o) @ n) / (d @ n)
        normal = np.broadcast_to(n, d.shape)
        axis_point = vertex
    else:
        centre = mirror.centre_mm
        oc = o - centre
        b = np.sum(oc * d, axis=1)
        c = np.sum(oc * oc, axis=1) - mirror.radius_mm**2
        disc = b * b - c
        t = -b - np.sqrt(np.maximum(disc, 0.0))  # the near (convex, outer) side of the sphere
        t = np.where(disc >= 0, t, np.inf)
        normal = None
        axis_point = centre
    t = np.where(np.isfinite(t) & (t > 1e-9), t, np.inf)
    p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
    rel = p - axis_point
    along = rel @ n
    radial = np.linalg.norm(rel - along[:, None] * n, axis=1)
    inside = (radial <= mirror.aperture_mm / 2) & (side * p[:, 0] > 0)
    if not mirror.planar:
        inside &= along > 0  # the cap faces the camera, not the far side of the sphere
        normal = (p - mirror.centre_mm) / mirror.radius_mm
    t = np.where(inside, t, np.inf)
    return t, np.asarray(normal)


def trace_camera_rays(rig: RigSpec, uv: np.ndarray):
    """Trace camera rays through pixels ``uv`` (N, 2) to the mirrors and reflect them.

    Returns:
        origin: (N, 3) hit points on the mirrors, world mm (NaN where no mirror is hit).
        direction: (N, 3) reflected unit directions (NaN where no mirror is hit).
        incident: (N, 3) unit camera-ray directions.
        normal: (N, 3) mirror surface normals at the hits (NaN where none).
        mirror_id: (N,) int8, 0 or 1, -1 where the camera ray misses both mirrors.
    """
    d = pixel_rays(uv, rig.camera.K, rig.camera.distortion)
    o = np.zeros_like(d)
    best_t = np.full(len(d), np.inf)
    normal = np.full_like(d, np.nan)
    mirror_id = np.full(len(d), -1, dtype=np.int8)
    for index, mirror in enumerate(rig.mirrors):
        t, nrm = intersect_mirror(mirror, -1 if index == 0 else 1, o, d)
        closer = t < best_t
        best_t = np.where(closer, t, best_t)
        normal[closer] = np.broadcast_to(nrm, d.shape)[closer]
        mirror_id[closer] = index
    hit = np.isfinite(best_t)
    origin = np.where(hit[:, None], np.where(hit, best_t, 0.0)[:, None] * d, np.nan)
    direction = np.where(hit[:, None], reflect(d, np.nan_to_num(normal)), np.nan)
    return origin, direction, d, normal, mirror_id


class MirrorRays:
    """Reflected rays of every (sub)pixel of a rig's camera; computed once, shared by all frames.

    Attributes:
        origin, direction, incident, surface_normal, mirror_id: as :func:`trace_camera_rays` returns them,
            for N = h * w * s * s rays laid out as (pixel row, column, subsample).
        shape: (h, w, s * s).
    """

    def __init__(self, rig: RigSpec, supersample: int = 1):
        if supersample < 1:
            raise ValueError(f"supersample: expected >= 1, got {supersample}")
        w, h = rig.camera.resolution
        s = supersample
        offsets = (np.arange(s) + 0.5) / s - 0.5
        ou, ov = np.meshgrid(offsets, offsets)
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        uv = np.stack([u[:, :, None] + ou.reshape(1, 1, -1), v[:, :, None] + ov.reshape(1, 1, -1)], axis=-1)
        (self.origin, self.direction, self.incident, self.surface_normal,
         self.mirror_id) = trace_camera_rays(rig, uv.reshape(-1, 2))
        self.shape = (h, w, s * s)
        self.supersample = s

    @property
    def hit(self) -> np.ndarray:
        return self.mirror_id >= 0


@functools.lru_cache(maxsize=8)
def mirror_rays(rig: RigSpec, supersample: int = 1) -> MirrorRays:
    """Cached :class:`MirrorRays` (a rig spec is frozen and hashable)."""
    return MirrorRays(rig, supersample)


def scene_frame(rig: RigSpec) -> tuple[np.ndarray, np.ndarray]:
    """The rig's scene frame: (origin (3,), R (3, 3) scene -> world).

    Origin: midway between where the central rays of the two half-frames leave the mirrors. z: the
    bisector of those two reflected rays (into the working volume). x: opposite to the camera's x
    (the flipped views' right), made orthogonal to z. y = z cross x (down in the stereo-left view).
    """
    w, h = rig.camera.resolution
    cx, cy = rig.camera.principal_point_px
    uv = np.array([[cx / 2, cy], [(cx + w - 1) / 2, cy]])
    d = pixel_rays(uv, rig.camera.K, rig.camera.distortion)
    origins, dirs = [], []
    for index, mirror in enumerate(rig.mirrors):
        t, nrm = intersect_mirror(mirror, -1 if index == 0 else 1, np.zeros((1, 3)), d[index:index + 1])
        if not math.isfinite(t[0]):
            raise ValueError(f"rig {rig.name!r}: the centre of half-frame {index} misses mirror {index}")
        p = t[0] * d[index]
        origins.append(p)
        dirs.append(reflect(d[index:index + 1], np.broadcast_to(nrm, (1, 3)))[0])
    z = dirs[0] + dirs[1]
    z /= np.linalg.norm(z)
    x = np.array([-1.0, 0.0, 0.0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return (origins[0] + origins[1]) / 2, np.stack([x, y, z], axis=1)
