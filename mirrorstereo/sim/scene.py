"""Scenes: typed specs of primitives (plane, sphere, box, cylinder, checkerboard), their ray
intersections, and seeded generators of random scenes and board poses.

Scene coordinates are the rig's *scene frame* (see :func:`scene_frame`): origin where the two views'
central rays leave the mirrors, +z into the working volume (distance from the mirrors, mm), +x to the
right and +y down as seen in the stereo-left view. Scenes are therefore portable between rigs.

Intersections work on ray origins ``o`` and unit directions ``d``, both (N, 3) world mm, and return the
ray parameter ``t`` (N,) (inf for a miss) so that the nearest primitive can be chosen per ray.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mirrorstereo.config import from_mapping
from mirrorstereo.io.yamlio import load_yaml
from mirrorstereo.sim.textures import TextureSpec

EPS_MM = 1e-6  # rays start on a mirror surface: ignore hits closer than this


def rotation_from_euler_deg(rotation_deg: tuple[float, float, float]) -> np.ndarray:
    """(3, 3) rotation R = Rx(a) Ry(b) Rz(c) from angles in degrees (object frame -> parent frame)."""
    a, b, c = (math.radians(v) for v in rotation_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


@dataclass(frozen=True)
class PrimitiveSpec:
    """One object of a scene, in the scene frame (mm, degrees).

    Attributes:
        kind: plane | sphere | box | cylinder | board.
        centre_mm: position of the object's origin (a board's origin is its first inner corner).
        rotation_deg: (rx, ry, rz) orientation, object -> scene frame, R = Rx Ry Rz.
        radius_mm: sphere and cylinder radius.
        size_mm: box edge lengths (x, y, z); a plane's extent (x, y, ignored) with inf for unbounded.
        height_mm: cylinder length along its local z axis.
        board_corners: (cols, rows) inner corners of a checkerboard.
        square_mm: checkerboard square size.
        texture: the surface's look (boards ignore it).
        background: True for walls and floors: object id 0 instead of an object id.
    """

    kind: Literal["plane", "sphere", "box", "cylinder", "board"]
    centre_mm: tuple[float, float, float]
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_mm: float = 0.0
    size_mm: tuple[float, float, float] = (math.inf, math.inf, 0.0)
    height_mm: float = 0.0
    board_corners: tuple[int, int] = (8, 6)
    square_mm: float = 20.0
    texture: TextureSpec = field(default_factory=TextureSpec)
    background: bool = False

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (*self.centre_mm, *self.rotation_deg)):
            raise ValueError(f"{self.kind}: centre_mm and rotation_deg must be finite")
        if self.kind in ("sphere", "cylinder") and not self.radius_mm > 0:
            raise ValueError(f"{self.kind}: radius_mm must be positive, got {self.radius_mm}")
        if self.kind == "cylinder" and not self.height_mm > 0:
            raise ValueError(f"cylinder: height_mm must be positive, got {self.height_mm}")
        if self.kind == "box" and not all(0 < s < math.inf for s in self.size_mm):
            raise ValueError(f"box: size_mm must be three positive finite lengths, got {self.size_mm}")
        if self.kind == "plane" and not all(s > 0 for s in self.size_mm[:2]):
            raise ValueError(f"plane: size_mm[0:2] must be positive (inf for unbounded), got {self.size_mm}")
        if self.kind == "board" and (min(self.board_corners) < 2 or not self.square_mm > 0):
            raise ValueError(f"board: expected at least 2x2 corners and a positive square, got "
                             f"{self.board_corners}, {self.square_mm}")


@dataclass(frozen=True)
class SceneSpec:
    """A scene: primitives plus lighting, as loaded from ``configs/scene/*.yaml``.

    Attributes:
        name: label.
        objects: the primitives; non-background ones get object ids 1, 2, ... in this order.
        light_direction: (x, y, z) direction *toward* the light, scene frame.
        ambient: share of light that reaches every surface, in [0, 1].
        background_colour: (r, g, b) in [0, 1] seen where a reflected ray escapes.
    """

    name: str
    objects: tuple[PrimitiveSpec, ...]
    light_direction: tuple[float, float, float] = (0.3, -0.6, -1.0)
    ambient: float = 0.35
    background_colour: tuple[float, float, float] = (0.08, 0.08, 0.1)

    def __post_init__(self) -> None:
        if not 0 <= self.ambient <= 1:
            raise ValueError(f"ambient: expected a value in [0, 1], got {self.ambient}")
        if not np.linalg.norm(self.light_direction) > 0:
            raise ValueError("light_direction: expected a non-zero vector")


def load_scene(path: str | os.PathLike) -> SceneSpec:
    """Load and validate a scene file (errors name the file and the field)."""
    return from_mapping(SceneSpec, load_yaml(path), str(path))


# --------------------------------------------------------------------------------------------------
# Compiled primitives: world-frame pose plus vectorised intersection.


def rows_times(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``v @ M`` for tall (N, 3) ``v`` and (3, 3) ``M``, as three fused multiply-adds.

    Much faster than a BLAS call for this shape and free of BLAS thread contention.
    """
    return v[:, 0:1] * M[0] + v[:, 1:2] * M[1] + v[:, 2:3] * M[2]


@dataclass(frozen=True, eq=False)
class Primitive:
    """A primitive placed in the world frame. ``R`` maps object -> world, ``centre`` in world mm."""

    spec: PrimitiveSpec
    R: np.ndarray
    centre: np.ndarray
    object_id: int

    def to_local(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return rows_times(o - self.centre, self.R), rows_times(d, self.R)

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit (N,), inf where the ray misses."""
        lo, ld = self.to_local(o, d)
        return _INTERSECT[self.spec.kind](self.spec, lo, ld)

    def surface(self, o: np.ndarray, d: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hit points in the object frame (N, 3) and world unit normals (N, 3) facing the ray."""
        lo, ld = self.to_local(o, d)
        local = lo + t[:, None] * ld
        normal_local = _NORMAL[self.spec.kind](self.spec, local)
        normal = rows_times(normal_local, self.R.T)
        facing = np.sum(normal * d, axis=1) > 0
        normal[facing] *= -1
        return local, normal


def _plane_t(spec: PrimitiveSpec, o: np.ndarray, d: np.ndarray, half: tuple[float, float] | None = None):
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[:, 2] / d[:, 2]
    t = np.where(np.isfinite(t) & (t > EPS_MM), t, np.inf)
    hx, hy = half if half is not None else (spec.size_mm[0] / 2, spec.size_mm[1] / 2)
    if math.isfinite(hx) or math.isfinite(hy):
        p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
        outside = (np.abs(p[:, 0]) > hx) | (np.abs(p[:, 1]) > hy)
        t = np.where(outside, np.inf, t)
    return t


def board_extent_mm(spec: PrimitiveSpec) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) of a board's white card in its own frame: squares plus a one-square margin."""
    cols, rows = spec.board_corners
    s = spec.square_mm
    return -2 * s, (cols + 1) * s, -2 * s, (rows + 1) * s


def _board_t(spec: PrimitiveSpec, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    x0, x1, y0, y1 = board_extent_mm(spec)
    shift = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    return _plane_t(spec, o - shift, d, ((x1 - x0) / 2, (y1 - y0) / 2))


def _sphere_t(spec: PrimitiveSpec, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    b = np.sum(o * d, axis=1)
    c = np.sum(o * o, axis=1) - spec.radius_mm**2
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0.0))
    t = -b - root
    t = np.where(t > EPS_MM, t, -b + root)
    return np.where((disc >= 0) & (t > EPS_MM), t, np.inf)


def _box_t(spec: PrimitiveSpec, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    half = np.asarray(spec.size_mm) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    t = np.where(t_near > EPS_MM, t_near, t_far)
    return np.where((t_far >= t_near) & (t > EPS_MM), t, np.inf)


def _cylinder_t(spec: PrimitiveSpec, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    r, half_h = spec.radius_mm, spec.height_mm / 2
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1]
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        best = np.full(len(o), np.inf)
        for t_side in ((-b - root) / a, (-b + root) / a):
            z = o[:, 2] + t_side * d[:, 2]
            ok = (disc >= 0) & (a > 1e-12) & (t_side > EPS_MM) & (np.abs(z) <= half_h)
            best = np.where(ok & (t_side < best), t_side, best)
        for cap in (-half_h, half_h):
            t_cap = (cap - o[:, 2]) / d[:, 2]
            p = o + np.nan_to_num(t_cap, posinf=0.0, neginf=0.0)[:, None] * d
            ok = np.isfinite(t_cap) & (t_cap > EPS_MM) & (p[:, 0] ** 2 + p[:, 1] ** 2 <= r * r)
            best = np.where(ok & (t_cap < best), t_cap, best)
    return best


_INTERSECT = {"plane": _plane_t, "board": _board_t, "sphere": _sphere_t, "box": _box_t,
              "cylinder": _cylinder_t}


def _plane_normal(spec, p):
    return np.broadcast_to(np.array([0.0, 0.0, 1.0]), p.shape).copy()


def _sphere_normal(spec, p):
    return p / spec.radius_mm


def _box_normal(spec, p):
    scaled = np.abs(p) / (np.asarray(spec.size_mm) / 2)
    axis = np.argmax(scaled, axis=1)
    n = np.zeros_like(p)
    n[np.arange(len(p)), axis] = np.sign(p[np.arange(len(p)), axis])
    return n


def _cylinder_normal(spec, p):
    on_cap = np.abs(np.abs(p[:, 2]) - spec.height_mm / 2) < 1e-6 * max(1.0, spec.height_mm)
    side = np.stack([p[:, 0], p[:, 1], np.zeros(len(p))], axis=1) / spec.radius_mm
    cap = np.stack([np.zeros(len(p)), np.zeros(len(p)), np.sign(p[:, 2])], axis=1)
    return np.where(on_cap[:, None], cap, side)


_NORMAL = {"plane": _plane_normal, "board": _plane_normal, "sphere": _sphere_normal, "box": _box_normal,
           "cylinder": _cylinder_normal}


def compile_scene(scene: SceneSpec, frame_origin: np.ndarray, frame_R: np.ndarray) -> list[Primitive]:
    """Place a scene's primitives in the world frame (scene frame -> world: X = origin + R X_s)."""
    out, next_id = [], 1
    for spec in scene.objects:
        object_id = 0 if spec.background else next_id
        next_id += 0 if spec.background else 1
        R = frame_R @ rotation_from_euler_deg(spec.rotation_deg)
        centre = frame_origin + frame_R @ np.asarray(spec.centre_mm, dtype=np.float64)
        out.append(Primitive(spec, R, centre, object_id))
    return out


def board_corners_local(spec: PrimitiveSpec) -> np.ndarray:
    """(cols * rows, 3) inner-corner positions in the board frame, mm, in OpenCV's order (x fastest)."""
    cols, rows = spec.board_corners
    grid = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), axis=-1).reshape(-1, 2)
    return np.concatenate([grid * spec.square_mm, np.zeros((len(grid), 1))], axis=1)
