"""Render a scene through the rig into a :class:`Frame` with per-pixel ground truth.

Example:
    >>> from mirrorstereo.rig.spec import load_rig
    >>> from mirrorstereo.sim.scene import PrimitiveSpec, SceneSpec
    >>> rig = load_rig("configs/rig/planar.yaml")
    >>> scene = SceneSpec("ball", (PrimitiveSpec("sphere", (0.0, 0.0, 500.0), radius_mm=60.0),))
    >>> frame = render(rig, scene)
    >>> frame.image.shape, frame.image.dtype, int(frame.object_id.max())
    ((480, 640, 3), dtype('uint8'), 1)
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.sim.raytrace import (MirrorRays, RayGroups, consecutive_groups, mirror_rays, ray_groups,
                                       scene_frame)
from mirrorstereo.sim.scene import Primitive, SceneSpec, board_extent_mm, compile_scene, rows_rotate
from mirrorstereo.sim.textures import albedo_rows

NO_OBJECT = -1  # object_id where the ray escapes or misses the mirrors
BACKGROUND = 0  # object_id of background surfaces (walls, floors)


@dataclass(frozen=True)
class RenderOptions:
    """Camera effects and sampling.

    Attributes:
        supersample: s: s x s rays per pixel, averaged (anti-aliasing).
        noise_sigma: standard deviation of additive Gaussian sensor noise, in 8-bit grey levels.
        blur_sigma_px: Gaussian blur of the optics, px (0: none).
        vignetting: relative brightness loss at the frame's corners, in [0, 1).
        gain: exposure multiplier.
        seed: seeds the sensor noise.
        threads: worker threads for tracing (results do not depend on it).
    """

    supersample: int = 1
    noise_sigma: float = 0.0
    blur_sigma_px: float = 0.0
    vignetting: float = 0.0
    gain: float = 1.0
    seed: int = 0
    threads: int = 2

    def __post_init__(self) -> None:
        if self.threads < 1:
            raise ValueError(f"threads: expected >= 1, got {self.threads}")
        if not 1 <= self.supersample <= 8:
            raise ValueError(f"supersample: expected 1..8, got {self.supersample}")
        # written so that NaN fails each test (every comparison with NaN is false)
        for name in ("noise_sigma", "blur_sigma_px"):
            if not 0 <= getattr(self, name) < math.inf:
                raise ValueError(f"{name}: expected a finite value >= 0, got {getattr(self, name)}")
        if not 0 <= self.vignetting < 1:
            raise ValueError(f"vignetting: expected a value in [0, 1), got {self.vignetting}")
        if not 0 < self.gain < math.inf:
            raise ValueError(f"gain: expected a finite value > 0, got {self.gain}")


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered camera frame with ground truth.

    Attributes:
        image: (H, W, 3) uint8 BGR.
        points_mm: (H, W, 3) float64 world point seen by each pixel's centre ray, mm; NaN where the ray
            escapes or misses the mirrors.
        object_id: (H, W) int16: -1 nothing, 0 background surface, 1.. objects in scene order.
        mirror_id: (H, W) int8: -1 no mirror, 0 the -x mirror, 1 the +x mirror.
    """

    image: np.ndarray
    points_mm: np.ndarray
    object_id: np.ndarray
    mirror_id: np.ndarray


def _nearest_hits(primitives: list[Primitive], o: np.ndarray, d: np.ndarray, groups: RayGroups):
    """Nearest hit of rays given as rows, o, d (3, N), over all primitives.

    Each bounded primitive is intersected only with the rays of the groups whose cones may reach its
    bounding sphere (a conservative cull: the result is that of intersecting every ray).

    Returns:
        t: (N,) float64, inf where the ray escapes. index: (N,) int16 primitive index, -1 where it escapes.
        tried: per primitive, (the rays it was intersected with ((k,) intp, or None for all of them), the
            object-frame z of their directions (k,)).
    """
    n = o.shape[1]
    best_t = np.full(n, np.inf)
    index = np.full(n, -1, dtype=np.int16)
    tried = []
    for i, prim in enumerate(primitives):
        bound = prim.bounding_sphere()
        if bound is None:
            rays = None
            t, descent = prim.intersect_rows(o, d)
            closer = t < best_t
            np.copyto(best_t, t, where=closer)
            index[closer] = i
        else:
            rays = groups.rays_near(*bound)
            t, descent = prim.intersect_rows(o.take(rays, axis=1), d.take(rays, axis=1))
            closer = t < best_t[rays]
            won = rays[closer]
            best_t[won] = t[closer]
            index[won] = i
        tried.append((rays, descent))
    return best_t, index, tried


def trace_scene(primitives: list[Primitive], o: np.ndarray, d: np.ndarray):
    """Nearest hit over all primitives. o, d: (N, 3). Returns t (N,), index (N,) (-1: escaped)."""
    o_rows, d_rows = np.ascontiguousarray(o.T), np.ascontiguousarray(d.T)
    groups = ray_groups(o_rows, d_rows, consecutive_groups(len(o)))
    t, index, _ = _nearest_hits(primitives, o_rows, d_rows, groups)
    return t, index.astype(np.int64)


def _board_albedo(prim: Primitive, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(3, N) float32 RGB rows of a board at its points x, y (N,) mm, board frame."""
    spec = prim.spec
    cols, rows = spec.board_corners
    s = spec.square_mm
    ix = np.floor(x / s)
    iy = np.floor(y / s)
    in_squares = (ix >= -1) & (ix <= cols - 1) & (iy >= -1) & (iy <= rows - 1)
    # Square (-1, -1), next to corner 0, is black: it fixes the board's origin (no 180-degree ambiguity).
    black = in_squares & ((ix + iy) % 2 == 0)
    level = np.where(black, np.float32(0.05), np.float32(0.92))
    return np.broadcast_to(level, (3, len(level)))


def _shade_hits(scene: SceneSpec, primitives: list[Primitive], o: np.ndarray, d: np.ndarray, t: np.ndarray,
                index: np.ndarray, tried: list, light_world: np.ndarray, part: slice,
                colour_out: np.ndarray | None, points_out: np.ndarray, object_id_out: np.ndarray) -> None:
    """Write the nearest hits (t, index) of rays o, d (3, N) into rows ``part`` of frame-wide outputs.

    colour_out: (R, 3) float32 Lambertian BGR in [0, 1], the background colour where the ray escapes
    (None: skip shading); points_out: (R, 3) float64 world hit points, NaN where the ray escapes;
    object_id_out: (R,) int16.
    """
    with np.errstate(invalid="ignore"):
        points = o + np.where(t < np.inf, t, np.nan) * d  # (3, N); NaN where the ray escapes
    points_out[part] = points.T
    ids = np.array([p.object_id for p in primitives] + [NO_OBJECT], dtype=np.int16)
    object_id_out[part] = ids[index]  # index -1 picks the trailing NO_OBJECT
    if colour_out is None:
        return
    colour_out = colour_out[part]
    colour_out[index < 0] = np.asarray(scene.background_colour[::-1], dtype=np.float32)
    for i, (prim, (rays, descent)) in enumerate(zip(primitives, tried)):
        won = np.flatnonzero(index == i) if rays is None else np.flatnonzero(index[rays] == i)
        if won.size == 0:
            continue
        ray = won if rays is None else rays[won]
        planar = prim.spec.kind in ("plane", "board")
        # hit points in the object frame; a plane's lie on its z = 0 exactly
        local = prim.points_to_local(points.take(ray, axis=1), (0, 1) if planar else (0, 1, 2))
        light = light_world @ prim.R  # the light direction in the object frame
        diffuse = 1.0 - scene.ambient
        # the side facing the ray is lit: the outward normal flips where it points along the ray
        if planar:  # normal (0, 0, 1): two brightnesses, by the side the ray comes from
            front, back = (np.float32(scene.ambient + diffuse * max(lit, 0.0)) for lit in (light[2], -light[2]))
            brightness = np.where(descent[won] > 0, back, front)
        else:
            ld = rows_rotate(d.take(ray, axis=1), prim.R)
            normal = prim.normal_local(local)
            towards = normal[0] * ld[0] + normal[1] * ld[1] + normal[2] * ld[2]
            lit = normal[0] * light[0] + normal[1] * light[1] + normal[2] * light[2]
            lambert = np.maximum(np.where(towards > 0, -lit, lit), 0.0)
            brightness = (scene.ambient + diffuse * lambert).astype(np.float32)
        if prim.spec.kind == "board":
            base = _board_albedo(prim, local[0], local[1])
        else:
            # on a plane z is 0 exactly: its round-off would speckle a checker's floor(z / s)
            base = albedo_rows(prim.spec.texture, local[0], local[1], 0.0 if planar else local[2])
        shaded = base * brightness
        for channel in range(3):
            colour_out[ray, 2 - channel] = shaded[channel]  # BGR


def _trace_parallel(scene: SceneSpec, primitives: list[Primitive], rays: MirrorRays, light: np.ndarray,
                    threads: int, shaded: bool):
    """Trace and shade every ray of ``rays`` in contiguous chunks of whole rows of tiles, on ``threads``
    threads (numpy releases the GIL in its loops; chunks write disjoint rows of the outputs).

    Returns, over all rays: colour (N, 3) float32 BGR (None unless ``shaded``; black where no mirror is
    hit, the background colour where the ray escapes), points (N, 3) float64 world mm (NaN where nothing
    is hit), object_id (N,) int16.
    """
    n = len(rays.mirror_id)
    o, d = rays.rows  # NaN where no mirror is hit: such rays hit nothing
    groups = rays.groups  # built here, not by the first worker thread to ask
    colour = np.empty((n, 3), dtype=np.float32) if shaded else None
    points = np.empty((n, 3))
    object_id = np.empty(n, dtype=np.int16)

    def work(chunk: tuple[slice, slice]):
        chunk_groups, part = chunk
        o_part, d_part = o[:, part], d[:, part]
        t, index, tried = _nearest_hits(primitives, o_part, d_part, groups.select(chunk_groups, part))
        _shade_hits(scene, primitives, o_part, d_part, t, index, tried, light, part, colour, points, object_id)

    # Chunks of at most 64k rays keep each chunk's temporaries in reused heap memory (and largely in cache):
    # whole frames at once spend a tenth of their time faulting in fresh pages. An even count, whatever
    # the thread count, shares the work evenly between two threads and makes the same arithmetic either way.
    chunks = rays.chunks(2 * -(-n // (2 * 65536)))
    if threads == 1:
        for chunk in chunks:
            work(chunk)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(work, chunks))
    if shaded:
        colour[rays.miss_index] = 0.0  # the camera sees black around the mirrors
    return colour, points, object_id


def render(rig: RigSpec, scene: SceneSpec, options: RenderOptions = RenderOptions()) -> Frame:
    """Ray-trace ``scene`` (in the rig's scene frame) through ``rig`` into a :class:`Frame`."""
    frame_origin, frame_R = scene_frame(rig)
    primitives = compile_scene(scene, frame_origin, frame_R)
    light = frame_R @ np.asarray(scene.light_direction, dtype=np.float64)
    light /= np.linalg.norm(light)
    w, h = rig.camera.resolution

    rays = mirror_rays(rig, options.supersample)
    colour, points, object_id = _trace_parallel(scene, primitives, rays, light, options.threads, shaded=True)
    colour = colour.reshape(h, w, 3) if options.supersample == 1 else \
        colour.reshape(h, w, -1, 3).mean(axis=2)
    centre = rays
    if options.supersample > 1:  # ground truth comes from each pixel's centre ray, traced separately
        centre = mirror_rays(rig, 1)
        _, points, object_id = _trace_parallel(scene, primitives, centre, light, options.threads, shaded=False)

    image = _camera_effects(colour, options, rig)
    return Frame(image=image, points_mm=points.reshape(h, w, 3), object_id=object_id.reshape(h, w),
                 mirror_id=centre.mirror_id.reshape(h, w).astype(np.int8))


def _camera_effects(colour_bgr: np.ndarray, options: RenderOptions, rig: RigSpec) -> np.ndarray:
    """Gain, vignetting, blur and sensor noise; (H, W, 3) BGR float [0, 1] -> (H, W, 3) uint8 BGR."""
    image = colour_bgr * np.float32(options.gain * 255.0)
    if options.vignetting > 0:
        h, w = image.shape[:2]
        cx, cy = rig.camera.principal_point_px
        v, u = np.mgrid[0:h, 0:w]
        r2 = ((u - cx) ** 2 + (v - cy) ** 2) / (cx**2 + cy**2)
        image = image * (1.0 - options.vignetting * r2)[:, :, None]
    if options.blur_sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), options.blur_sigma_px)
    if options.noise_sigma > 0:
        image = image + np.random.default_rng(options.seed).normal(0.0, options.noise_sigma, image.shape)
    np.round(image, out=image)
    return np.clip(image, 0, 255, out=image).astype(np.uint8)


__all__ = ["BACKGROUND", "NO_OBJECT", "Frame", "RenderOptions", "board_extent_mm", "render", "trace_scene"]
