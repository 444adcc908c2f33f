"""The physical rig: one pinhole camera in front of two spherical mirrors joined at an edge.

World frame = the real camera's frame: origin at the centre of projection, +z along the optical axis,
+x to the right of the image, +y down (OpenCV's convention). Lengths in mm, angles in radians unless a
name says ``_deg``.

Each mirror is a spherical cap given by its vertex, its outward normal (pointing out of the reflecting
surface, toward the camera), its radius of curvature (``inf`` for a planar mirror) and its aperture (the
diameter of the cap's rim, measured across its axis). The two caps are joined at the plane ``x = 0``:
mirror 0 occupies ``x < 0`` (the left half of the raw frame), mirror 1 ``x > 0``. A convex mirror's focal
length is ``F = R / 2`` (virtual focus behind the surface).

Example:
    >>> rig = load_rig("configs/rig/default.yaml")
    >>> rig.camera.resolution
    (640, 480)
    >>> round(rig.mirrors[0].focal_mm)
    500
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mirrorstereo.config import from_mapping, resolve_config, to_mapping
from mirrorstereo.io.yamlio import load_yaml, save_yaml


@dataclass(frozen=True)
class CameraSpec:
    """The real camera.

    Attributes:
        resolution: (w, h) px.
        focal_mm: lens focal length λ, mm.
        pixel_size_mm: (sx, sy) size of one pixel on the sensor, mm (the scale factors of the pixel
            mapping: fx = focal_mm / sx, fy = focal_mm / sy).
        principal_point_px: (cx, cy) image centre, px (pixel centres at integer coordinates).
        distortion: (k1, k2, k3) radial distortion of the lens on normalised coordinates
            (OpenCV's convention: x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6)).
    """

    resolution: tuple[int, int]
    focal_mm: float
    pixel_size_mm: tuple[float, float]
    principal_point_px: tuple[float, float]
    distortion: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        w, h = self.resolution
        if w < 16 or h < 16:
            raise ValueError(f"camera.resolution: expected at least 16x16 px, got {w}x{h}")
        if w % 2:
            raise ValueError(f"camera.resolution: width must be even (one half per mirror), got {w}")
        _positive("camera.focal_mm", self.focal_mm)
        for i, s in enumerate(self.pixel_size_mm):
            _positive(f"camera.pixel_size_mm[{i}]", s)
        cx, cy = self.principal_point_px
        if not (0 <= cx <= w - 1 and 0 <= cy <= h - 1):
            raise ValueError(f"camera.principal_point_px: expected inside the {w}x{h} frame, got ({cx}, {cy})")
        for i, k in enumerate(self.distortion):
            if not math.isfinite(k) or abs(k) > 10:
                raise ValueError(f"camera.distortion[{i}]: expected a finite value below 10, got {k}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix, px."""
        fx = self.focal_mm / self.pixel_size_mm[0]
        fy = self.focal_mm / self.pixel_size_mm[1]
        cx, cy = self.principal_point_px
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def dist_opencv(self) -> np.ndarray:
        """(5,) float64 distortion in OpenCV's order (k1, k2, p1, p2, k3)."""
        k1, k2, k3 = self.distortion
        return np.array([k1, k2, 0.0, 0.0, k3])


@dataclass(frozen=True)
class MirrorSpec:
    """One spherical mirror cap (convex; ``radius_mm: inf`` for a planar mirror).

    Attributes:
        name: label used in messages and plots.
        vertex_mm: (3,) the cap's vertex (the point on its axis), world mm.
        normal: (3,) outward unit normal at the vertex, toward the camera (normalised on load).
        radius_mm: radius of curvature R, mm; ``inf`` for a plane.
        aperture_mm: diameter of the cap's rim, measured across its axis, mm.
    """

    name: str
    vertex_mm: tuple[float, float, float]
    normal: tuple[float, float, float]
    radius_mm: float
    aperture_mm: float

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, dtype=np.float64)
        length = float(np.linalg.norm(n))
        if not np.all(np.isfinite(n)) or length < 1e-9:
            raise ValueError(f"mirror {self.name!r}: normal: expected a non-zero finite vector, got {self.normal}")
        if abs(length - 1.0) > 1e-12:  # leave unit vectors untouched so save/load round-trips exactly
            object.__setattr__(self, "normal", tuple(float(v) for v in n / length))
        if not all(math.isfinite(v) for v in self.vertex_mm):
            raise ValueError(f"mirror {self.name!r}: vertex_mm: expected finite values, got {self.vertex_mm}")
        _positive(f"mirror {self.name!r}: radius_mm", self.radius_mm, allow_inf=True)
        _positive(f"mirror {self.name!r}: aperture_mm", self.aperture_mm)
        if math.isfinite(self.radius_mm) and self.aperture_mm >= 2 * self.radius_mm:
            raise ValueError(f"mirror {self.name!r}: aperture_mm {self.aperture_mm} exceeds the sphere's "
                             f"diameter {2 * self.radius_mm}")

    @property
    def planar(self) -> bool:
        return math.isinf(self.radius_mm)

    @property
    def focal_mm(self) -> float:
        """Mirror focal length F = R / 2, mm (inf for a plane)."""
        return self.radius_mm / 2.0

    @property
    def centre_mm(self) -> np.ndarray:
        """(3,) centre of curvature (behind the reflecting surface), mm; undefined for a plane."""
        if self.planar:
            raise ValueError(f"mirror {self.name!r} is planar: it has no centre of curvature")
        return np.asarray(self.vertex_mm) - self.radius_mm * np.asarray(self.normal)


@dataclass(frozen=True)
class RigSpec:
    """Camera plus two mirrors, as loaded from ``configs/rig/*.yaml``.

    Attributes:
        name: the rig's name.
        camera: the real camera.
        mirrors: (mirror on the -x side, mirror on the +x side).
        edge_distance_mm: k, the distance from the camera centre to the mirrors' common edge along the
            optical axis, mm (the mirror-rig depth formula uses it).
        working_range_mm: (near, far) distances from the edge where scenes are placed, mm.
    """

    name: str
    camera: CameraSpec
    mirrors: tuple[MirrorSpec, MirrorSpec]
    edge_distance_mm: float
    working_range_mm: tuple[float, float] = (300.0, 800.0)
    source: str = field(default="", compare=False, init=False, repr=False)

    def __post_init__(self) -> None:
        _positive("edge_distance_mm", self.edge_distance_mm)
        near, far = self.working_range_mm
        if not (0 < near < far and math.isfinite(far)):
            raise ValueError(f"working_range_mm: expected 0 < near < far, got ({near}, {far})")
        for i, mirror in enumerate(self.mirrors):
            side = -1 if i == 0 else 1
            if np.sign(mirror.vertex_mm[0]) != side:
                raise ValueError(f"mirrors[{i}].vertex_mm: mirror {i} must lie on the "
                                 f"{'-x' if side < 0 else '+x'} side, got x = {mirror.vertex_mm[0]}")
            if np.dot(mirror.normal, mirror.vertex_mm) >= 0:
                raise ValueError(f"mirrors[{i}].normal: must point toward the camera (n . vertex < 0)")

    @property
    def convex(self) -> bool:
        return not all(m.planar for m in self.mirrors)


def _positive(name: str, value: float, allow_inf: bool = False) -> None:
    if not (value > 0) or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{name}: expected a positive {'' if allow_inf else 'finite '}number, got {value}")


def load_rig(path: str | os.PathLike) -> RigSpec:
    """Load and validate a rig file.

    Raises:
        ConfigError: naming the file and the field, e.g. ``rig.yaml: mirrors[0].radius_mm: ...``.
    """
    spec = from_mapping(RigSpec, load_yaml(path), str(path))
    object.__setattr__(spec, "source", str(path))
    return spec


def save_rig(path: str | os.PathLike, spec: RigSpec) -> None:
    """Write ``spec`` as a rig file that :func:`load_rig` reads back to an equal spec."""
    data = to_mapping(spec)
    data.pop("source", None)
    save_yaml(path, data)


def rig_path(name_or_path: str | os.PathLike) -> Path:
    """Resolve a shipped rig name (``default``, ``planar``, ``wide``) or a path to a rig file."""
    return resolve_config(name_or_path, "rig")
