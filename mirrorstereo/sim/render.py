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

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.sim.raytrace import mirror_rays, scene_frame
from mirrorstereo.sim.scene import Primitive, SceneSpec, board_extent_mm, compile_scene
from mirrorstereo.sim.textures import albedo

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
        if self.noise_sigma < 0 or self.blur_sigma_px < 0 or not 0 <= self.vignetting < 1 or self.gain <= 0:
            raise ValueError("noise_sigma, blur_sigma_px must be >= 0, vignetting in [0, 1), gain > 0")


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


def trace_scene(primitives: list[Primitive], o: np.ndarray, d: np.ndarray):
    """Nearest hit over all primitives. o, d: (N, 3). Returns t (N,), index (N,) (-1: escaped)."""
    best_t = np.full(len(o), np.inf)
    index = np.full(len(o), -1, dtype=np.int64)
    for i, prim in enumerate(primitives):
        t = prim.intersect(o, d)
        closer = t < best_t
        best_t = np.where(closer, t, best_t)
        index[closer] = i
    return best_t, index


def _board_albedo(prim: Primitive, local: np.ndarray) -> np.ndarray:
    spec = prim.spec
    cols, rows = spec.board_corners
    s = spec.square_mm
    ix = np.floor(local[:, 0] / s)
    iy = np.floor(local[:, 1] / s)
    in_squares = (ix >= -1) & (ix <= cols - 1) & (iy >= -1) & (iy <= rows - 1)
    # Square (-1, -1), next to corner 0, is black: it fixes the board's origin (no 180-degree ambiguity).
    black = in_squares & ((ix + iy) % 2 == 0)
    level = np.where(black, 0.05, 0.92)
    return np.repeat(level[:, None], 3, axis=1)


def shade(scene: SceneSpec, primitives: list[Primitive], o: np.ndarray, d: np.ndarray, t: np.ndarray,
          index: np.ndarray, light_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lambertian colour (N, 3) RGB in [0, 1] and world hit points (N, 3) (NaN where escaped)."""
    colour = np.tile(np.asarray(scene.background_colour, dtype=np.float64), (len(o), 1))
    points = np.full((len(o), 3), np.nan)
    for i, prim in enumerate(primitives):
        sel = np.flatnonzero(index == i)
        if sel.size == 0:
            continue
        local, normal = prim.surface(o[sel], d[sel], t[sel])
        points[sel] = o[sel] + t[sel, None] * d[sel]
        base = _board_albedo(prim, local) if prim.spec.kind == "board" else albedo(prim.spec.texture, local)
        lambert = np.clip(normal @ light_world, 0.0, None)
        colour[sel] = base * (scene.ambient + (1.0 - scene.ambient) * lambert)[:, None]
    return colour, points


def _trace_parallel(scene: SceneSpec, primitives: list[Primitive], o: np.ndarray, d: np.ndarray,
                    light: np.ndarray, threads: int):
    """Trace and shade rays in ``threads`` contiguous chunks (numpy releases the GIL in its loops)."""

    def work(chunk: slice):
        t, index = trace_scene(primitives, o[chunk], d[chunk])
        colour, points = shade(scene, primitives, o[chunk], d[chunk], t, index, light)
        return colour, points, index

    bounds = np.linspace(0, len(o), threads + 1).astype(int)
    chunks = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
    if threads == 1:
        parts = [work(chunks[0])]
    else:
        with ThreadPoolExecutor(threads) as pool:
            parts = list(pool.map(work, chunks))
    return tuple(np.concatenate(p) for p in zip(*parts))


def render(rig: RigSpec, scene: SceneSpec, options: RenderOptions = RenderOptions()) -> Frame:
    """Ray-trace ``scene`` (in the rig's scene frame) through ``rig`` into a :class:`Frame`."""
    frame_origin, frame_R = scene_frame(rig)
    primitives = compile_scene(scene, frame_origin, frame_R)
    light = frame_R @ np.asarray(scene.light_direction, dtype=np.float64)
    light /= np.linalg.norm(light)
    w, h = rig.camera.resolution

    rays = mirror_rays(rig, options.supersample)
    hit = rays.hit
    colour_hit, points_hit, index = _trace_parallel(scene, primitives, rays.origin[hit], rays.direction[hit],
                                                    light, options.threads)
    colour = np.zeros((len(hit), 3))  # the camera sees black around the mirrors
    colour[hit] = colour_hit
    colour = colour.reshape(h, w, -1, 3).mean(axis=2)

    if options.supersample == 1:
        centre_hit, centre_points, centre_index, centre_mirror = hit, points_hit, index, rays.mirror_id
    else:  # ground truth comes from each pixel's centre ray, traced separately
        centre = mirror_rays(rig, 1)
        centre_hit = centre.hit
        _, centre_points, centre_index = _trace_parallel(scene, primitives, centre.origin[centre_hit],
                                                         centre.direction[centre_hit], light, options.threads)
        centre_mirror = centre.mirror_id

    points = np.full((h * w, 3), np.nan)
    points[centre_hit] = centre_points
    ids = np.array([p.object_id for p in primitives] + [NO_OBJECT], dtype=np.int16)
    object_id = np.full(h * w, NO_OBJECT, dtype=np.int16)
    object_id[centre_hit] = ids[centre_index]  # index -1 picks the trailing NO_OBJECT

    image = _camera_effects(colour, options, rig)
    return Frame(image=image, points_mm=points.reshape(h, w, 3), object_id=object_id.reshape(h, w),
                 mirror_id=centre_mirror.reshape(h, w).astype(np.int8))


def _camera_effects(colour_rgb: np.ndarray, options: RenderOptions, rig: RigSpec) -> np.ndarray:
    """Gain, vignetting, blur and sensor noise; RGB float [0, 1] -> (H, W, 3) uint8 BGR."""
    image = colour_rgb[:, :, ::-1] * options.gain * 255.0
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
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


__all__ = ["BACKGROUND", "NO_OBJECT", "Frame", "RenderOptions", "board_extent_mm", "render", "trace_scene"]
