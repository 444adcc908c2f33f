"""The ray tracer of the physical rig: camera ray -> mirror cap (law of reflection) -> nearest surface.

The first half of every path (camera to mirror) depends only on the rig, so :class:`MirrorRays` traces it
once per rig and supersampling factor and every frame reuses it, together with bounding cones of the rays
of small tiles of pixels (:class:`RayGroups`) that let a frame intersect each bounded primitive with only
the rays that may reach it. Everything is vectorised over rays (float64 numpy).
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from mirrorstereo.rig.optics import pixel_rays, reflect
from mirrorstereo.rig.spec import MirrorSpec, RigSpec


def near_sphere_hit(o: np.ndarray, d: np.ndarray, centre: np.ndarray, radius_mm: float) -> np.ndarray:
    """Ray parameter of the near (convex, outer) hit of unit rays (o, d) (..., 3) with a sphere; inf for a miss."""
    oc = o - centre
    b = np.sum(oc * d, axis=-1)
    disc = b * b - (np.sum(oc * oc, axis=-1) - radius_mm**2)
    return np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0.0)), np.inf)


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
        t = near_sphere_hit(o, d, centre, mirror.radius_mm)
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

    @functools.cached_property
    def miss_index(self) -> np.ndarray:
        """(K,) intp: the rays that miss both mirrors."""
        return np.flatnonzero(~self.hit)

    @functools.cached_property
    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """:attr:`origin` and :attr:`direction` as rows, two (3, N) float64 arrays (NaN where no mirror is hit).

        Rows keep each component contiguous, which the scene stage's vector arithmetic needs to be fast.
        """
        return np.ascontiguousarray(self.origin.T), np.ascontiguousarray(self.direction.T)

    @functools.cached_property
    def groups(self) -> RayGroups:
        """Bounding cones of the rays of each tile of :data:`TILE_PX` x :data:`TILE_PX` pixels (row-major)."""
        h, w, per_pixel = self.shape
        # pixel (v, u) of each tile slot; tiles cut by the frame's edge repeat their last row or column
        v = np.minimum(np.arange(-(-h // TILE_PX) * TILE_PX), h - 1).reshape(-1, 1, TILE_PX, 1)
        u = np.minimum(np.arange(-(-w // TILE_PX) * TILE_PX), w - 1).reshape(1, -1, 1, TILE_PX)
        pixel = (v * w + u).reshape(-1, TILE_PX * TILE_PX)
        rays = (pixel[:, :, None] * per_pixel + np.arange(per_pixel)).reshape(len(pixel), -1)
        return ray_groups(*self.rows, rays)

    def chunks(self, count: int) -> list[tuple[slice, slice]]:
        """Split the rays into ``count`` contiguous parts along rows of tiles (fewer if there are fewer rows).

        Returns, per part, (its groups in :attr:`groups`, its rays) as slices.
        """
        h, w, per_pixel = self.shape
        tiles_down, tiles_across = -(-h // TILE_PX), -(-w // TILE_PX)
        bounds = np.linspace(0, tiles_down, min(count, tiles_down) + 1).astype(int)
        return [(slice(a * tiles_across, b * tiles_across),
                 slice(min(a * TILE_PX, h) * w * per_pixel, min(b * TILE_PX, h) * w * per_pixel))
                for a, b in zip(bounds[:-1], bounds[1:])]


TILE_PX = 4  # pixels per side of the tiles whose rays share a bounding cone: small tiles, narrow cones


@dataclass(frozen=True)
class RayGroups:
    """Conservative bounds of groups of rays, for culling a whole group with one test.

    Every finite ray of group g starts within ``origin_radius[g]`` of ``origin[:, g]`` and points within
    the half-angle of the unit ``axis[:, g]``. A group without a finite ray has NaN bounds and is never
    culled (its rays miss everything anyway).

    Attributes:
        rays: (G, k) intp, the rays of each group (a ray may be listed twice: tracing it twice is harmless).
        origin: (3, G) float64 mm, as rows. origin_radius: (G,) mm. axis: (3, G) unit, as rows.
        cos_half_angle, sin_half_angle: (G,) of the cone's half-angle (cos -1 for a cone wider than a
            half-space, which is never culled).
        first_ray: :meth:`rays_near` returns ray indices less this (the first ray of a chunk).
    """

    rays: np.ndarray
    origin: np.ndarray
    origin_radius: np.ndarray
    axis: np.ndarray
    cos_half_angle: np.ndarray
    sin_half_angle: np.ndarray
    first_ray: int = 0

    def select(self, groups: slice, rays: slice) -> RayGroups:
        """The groups ``groups``, as a view, for a chunk of rays starting at ``rays.start``."""
        return RayGroups(self.rays[groups], self.origin[:, groups], self.origin_radius[groups],
                         self.axis[:, groups], self.cos_half_angle[groups], self.sin_half_angle[groups],
                         rays.start)

    def rays_near(self, centre: np.ndarray, radius: float) -> np.ndarray:
        """(k,) intp: the rays of every group that may pass within ``radius`` of ``centre``.

        A ray from p (|p - origin| <= r0) along u (angle(u, axis) <= theta) that meets the ball (centre,
        radius) has a parallel twin from ``origin`` that meets the ball grown by r0, so its direction lies
        within alpha = asin((radius + r0) / dist) of the direction v to the centre: angle(axis, v) <=
        theta + alpha, tested as cos(angle) >= cos(theta + alpha). The margins (1 um on the radius, 1e-9
        on the cosine) absorb round-off; they only let a few more rays through to the exact test.
        """
        v = [centre[k] - self.origin[k] for k in range(3)]
        dist = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        sin_alpha = (radius + 1e-3 + self.origin_radius) / dist
        with np.errstate(invalid="ignore"):
            cos_alpha = np.sqrt(1.0 - sin_alpha * sin_alpha)  # NaN inside the grown ball: kept below
        cos_limit = self.cos_half_angle * cos_alpha - self.sin_half_angle * sin_alpha - 1e-9
        along = self.axis[0] * v[0] + self.axis[1] * v[1] + self.axis[2] * v[2]
        far = (sin_alpha < 1.0) & (along < cos_limit * dist)  # NaN compares False: kept
        far &= self.cos_half_angle > 0.0  # a cone wider than a half-space is never culled
        rays = self.rays[~far].ravel()
        return rays - self.first_ray if self.first_ray else rays


def ray_groups(origin: np.ndarray, direction: np.ndarray, rays: np.ndarray) -> RayGroups:
    """Bounding cones (:class:`RayGroups`) of the groups of rays ``rays`` (G, k), indices into the rays given
    as rows: origin, direction (3, N), unit directions (NaN rays are ignored)."""
    o = origin.T[rays]  # (G, k, 3)
    d = direction.T[rays]
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN groups: NaN bounds, never culled
        centre = np.nanmean(o, axis=1)
        radius = np.sqrt(np.nanmax(np.sum((o - centre[:, None]) ** 2, axis=2), axis=1))
        axis = np.nansum(d, axis=1)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        cos = np.sum(d * axis[:, None], axis=2)
        sin = np.linalg.norm(np.cross(d, axis[:, None]), axis=2)
        half_angle = np.nanmax(np.arctan2(sin, cos), axis=1) + 1e-9  # atan2: accurate for small angles
    wide = ~(half_angle < np.pi / 2)  # NaN too
    cos_half = np.where(wide, -1.0, np.cos(half_angle))
    sin_half = np.where(wide, 0.0, np.sin(half_angle))
    return RayGroups(rays, np.ascontiguousarray(centre.T), radius, np.ascontiguousarray(axis.T), cos_half,
                     sin_half)


def consecutive_groups(count: int, size: int = 16) -> np.ndarray:
    """(G, size) intp: runs of ``size`` consecutive rays out of ``count`` (the last repeats its last ray)."""
    return np.minimum(np.arange(-(-count // size) * size), max(count - 1, 0)).reshape(-1, size)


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
