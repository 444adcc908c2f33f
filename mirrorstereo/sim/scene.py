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
#
# The kernels below take rays and points as *rows*: (3, N) arrays (or three (N,) arrays), one contiguous
# vector per component; column slices of the (N, 3) layout cost several times as much per operation.


def rows_times(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``v @ M`` for tall (N, 3) ``v`` and (3, 3) ``M``, as three fused multiply-adds.

    Much faster than a BLAS call for this shape and free of BLAS thread contention.
    """
    return v[:, 0:1] * M[0] + v[:, 1:2] * M[1] + v[:, 2:3] * M[2]


def rows_rotate(v, M: np.ndarray, columns: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
    """:func:`rows_times` for rows, ``(v.T @ M).T`` for (3, N) ``v``, summed in the same order; only the
    output rows ``columns`` (len(columns), N) are computed."""
    n = len(v[0])
    out = np.empty((len(columns), n))
    tmp = np.empty(n)
    for row, j in zip(out, columns):
        np.multiply(v[0], M[0, j], out=row)
        row += np.multiply(v[1], M[1, j], out=tmp)
        row += np.multiply(v[2], M[2, j], out=tmp)
    return out


@dataclass(frozen=True, eq=False)
class Primitive:
    """A primitive placed in the world frame. ``R`` maps object -> world, ``centre`` in world mm."""

    spec: PrimitiveSpec
    R: np.ndarray
    centre: np.ndarray
    object_id: int

    def to_local(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return rows_times(o - self.centre, self.R), rows_times(d, self.R)

    def to_local_rows(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`to_local` for rays as rows, (3, N) -> (3, N)."""
        return rows_rotate(o - self.centre[:, None], self.R), rows_rotate(d, self.R)

    def bounding_sphere(self) -> tuple[np.ndarray, float] | None:
        """(centre (3,) world mm, radius mm) of a ball holding the whole primitive; None if unbounded."""
        spec = self.spec
        local_centre = np.zeros(3)
        if spec.kind == "plane":
            if not all(math.isfinite(s) for s in spec.size_mm[:2]):
                return None
            radius = math.hypot(spec.size_mm[0] / 2, spec.size_mm[1] / 2)
        elif spec.kind == "board":
            x0, x1, y0, y1 = board_extent_mm(spec)
            local_centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
            radius = math.hypot((x1 - x0) / 2, (y1 - y0) / 2)
        elif spec.kind == "sphere":
            radius = spec.radius_mm
        elif spec.kind == "box":
            radius = float(np.linalg.norm(spec.size_mm)) / 2
        else:
            radius = math.hypot(spec.radius_mm, spec.height_mm / 2)
        return self.centre + self.R @ local_centre, radius

    def intersect(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit (N,), inf where the ray misses."""
        return self.intersect_rows(o.T, d.T)[0]

    def intersect_local(self, lo: np.ndarray, ld: np.ndarray) -> np.ndarray:
        """:meth:`intersect` for rays already in the object frame, as rows (3, N)."""
        return _INTERSECT[self.spec.kind](self.spec, lo, ld)

    def intersect_rows(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`intersect` for world rays given as rows, o, d (3, N).

        Returns:
            t: (N,) ray parameter of the first hit, inf where the ray misses.
            descent: (N,) z component of the rays' object-frame directions (on a plane or board, its
                sign tells which side a ray comes from).
        """
        if self.spec.kind == "plane" and not any(math.isfinite(s) for s in self.spec.size_mm[:2]):
            # an unbounded plane needs only the rays' local z (the height above it and the rate of descent)
            lo_z = self.points_to_local(o, (2,))[0]
            ld_z = rows_rotate(d, self.R, (2,))[0]
            return _plane_t(self.spec, (None, None, lo_z), (None, None, ld_z)), ld_z
        lo, ld = self.to_local_rows(o, d)
        return self.intersect_local(lo, ld), ld[2]

    def points_to_local(self, p: np.ndarray, columns: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
        """Object-frame coordinates ``columns`` (len(columns), N) of world points given as rows, p (3, N)."""
        return rows_rotate([p[0] - self.centre[0], p[1] - self.centre[1], p[2] - self.centre[2]], self.R,
                           columns)

    def normal_local(self, local: np.ndarray) -> np.ndarray:
        """Outward unit normals (3, N) in the object frame at surface points ``local`` (3, N), object frame."""
        return _NORMAL[self.spec.kind](self.spec, local)

    def surface(self, o: np.ndarray, d: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hit points in the object frame (N, 3) and world unit normals (N, 3) facing the ray."""
        lo, ld = self.to_local(o, d)
        local = lo + t[:, None] * ld
        normal = rows_times(np.asarray(self.normal_local(local.T)).T, self.R.T)
        facing = np.sum(normal * d, axis=1) > 0
        normal[facing] *= -1
        return local, normal


def _plane_t(spec: PrimitiveSpec, o, d, half: tuple[float, float] | None = None):
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / d[2]
    t = np.where((t > EPS_MM) & (t < np.inf), t, np.inf)
    hx, hy = half if half is not None else (spec.size_mm[0] / 2, spec.size_mm[1] / 2)
    if math.isfinite(hx) or math.isfinite(hy):
        t_or_0 = np.where(t < np.inf, t, 0.0)
        outside = (np.abs(o[0] + t_or_0 * d[0]) > hx) | (np.abs(o[1] + t_or_0 * d[1]) > hy)
        t = np.where(outside, np.inf, t)
    return t


def board_extent_mm(spec: PrimitiveSpec) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) of a board's white card in its own frame: squares plus a one-square margin."""
    cols, rows = spec.board_corners
    s = spec.square_mm
    return -2 * s, (cols + 1) * s, -2 * s, (rows + 1) * s


def _board_t(spec: PrimitiveSpec, o, d) -> np.ndarray:
    x0, x1, y0, y1 = board_extent_mm(spec)
    shifted = (o[0] - (x0 + x1) / 2, o[1] - (y0 + y1) / 2, o[2])
    return _plane_t(spec, shifted, d, ((x1 - x0) / 2, (y1 - y0) / 2))


def _sphere_t(spec: PrimitiveSpec, o, d) -> np.ndarray:
    b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2]
    c = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - spec.radius_mm**2
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0.0))
    t = -b - root
    t = np.where(t > EPS_MM, t, -b + root)
    return np.where((disc >= 0) & (t > EPS_MM), t, np.inf)


def _box_t(spec: PrimitiveSpec, o, d) -> np.ndarray:
    t_near = t_far = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, half in enumerate(np.asarray(spec.size_mm) / 2):
            inv = 1.0 / d[axis]
            t1 = (-half - o[axis]) * inv
            t2 = (half - o[axis]) * inv
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            # fmax / fmin skip NaN slabs (a ray in a slab's boundary plane) as nanmax / nanmin would
            t_near = lo if t_near is None else np.fmax(t_near, lo)
            t_far = hi if t_far is None else np.fmin(t_far, hi)
    t = np.where(t_near > EPS_MM, t_near, t_far)
    return np.where((t_far >= t_near) & (t > EPS_MM), t, np.inf)


def _cylinder_t(spec: PrimitiveSpec, o, d) -> np.ndarray:
    r, half_h = spec.radius_mm, spec.height_mm / 2
    a = d[0] ** 2 + d[1] ** 2
    b = o[0] * d[0] + o[1] * d[1]
    c = o[0] ** 2 + o[1] ** 2 - r * r
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        best = np.full(len(a), np.inf)
        for t_side in ((-b - root) / a, (-b + root) / a):
            z = o[2] + t_side * d[2]
            ok = (disc >= 0) & (a > 1e-12) & (t_side > EPS_MM) & (np.abs(z) <= half_h)
            best = np.where(ok & (t_side < best), t_side, best)
        for cap in (-half_h, half_h):
            t_cap = (cap - o[2]) / d[2]
            t_or_0 = np.nan_to_num(t_cap, posinf=0.0, neginf=0.0)
            x, y = o[0] + t_or_0 * d[0], o[1] + t_or_0 * d[1]
            ok = np.isfinite(t_cap) & (t_cap > EPS_MM) & (x ** 2 + y ** 2 <= r * r)
            best = np.where(ok & (t_cap < best), t_cap, best)
    return best


_INTERSECT = {"plane": _plane_t, "board": _board_t, "sphere": _sphere_t, "box": _box_t,
              "cylinder": _cylinder_t}


def _plane_normal(spec, p):
    return np.broadcast_to(np.array([[0.0], [0.0], [1.0]]), np.shape(p))


def _sphere_normal(spec, p):
    return p / spec.radius_mm


def _box_normal(spec, p):
    scaled = np.abs(p) / (np.asarray(spec.size_mm)[:, None] / 2)
    axis = np.argmax(scaled, axis=0)
    columns = np.arange(p.shape[1])
    n = np.zeros_like(p)
    n[axis, columns] = np.sign(p[axis, columns])
    return n


def _cylinder_normal(spec, p):
    on_cap = np.abs(np.abs(p[2]) - spec.height_mm / 2) < 1e-6 * max(1.0, spec.height_mm)
    zero = np.zeros(p.shape[1])
    side = np.stack([p[0] / spec.radius_mm, p[1] / spec.radius_mm, zero])
    cap = np.stack([zero, zero, np.sign(p[2])])
    return np.where(on_cap, cap, side)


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
