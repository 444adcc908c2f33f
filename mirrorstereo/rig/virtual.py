"""Virtual cameras: what each mirror view is equivalent to.

A planar mirror's view is exactly the real camera reflected in the mirror plane. Reflection reverses
handedness, so each view is flipped about the whole frame's centre (u' = W - 1 - u) to become a proper
camera; with that flip the view keeps the camera's focal lengths and distortion, and its principal point
moves to (W - 1 - cx, cy).

A convex mirror has no single viewpoint; its paraxial virtual image of the camera centre (the mirror
equation 1/s_o - 1/s_i = 1/F for a virtual image, F = R/2) lies on the line from the camera centre
through the centre of curvature, behind the surface. That point approximates the view's centre.

Example:
    >>> from mirrorstereo.rig.spec import load_rig
    >>> cams = virtual_cameras(load_rig("configs/rig/planar.yaml"))
    >>> round(float(np.linalg.norm(cams[0].centre_mm - cams[1].centre_mm)), 1)
    85.3
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirrorstereo.rig.optics import reflection_matrix
from mirrorstereo.rig.spec import CameraSpec, MirrorSpec, RigSpec

FLIP = np.diag([-1.0, 1.0, 1.0])


@dataclass(frozen=True, eq=False)
class VirtualCamera:
    """A mirror view as a camera (after the flip).

    Attributes:
        centre_mm: (3,) centre of projection in the world frame, mm.
        R: (3, 3) proper rotation world -> view camera frame (X_view = R (X_world - centre)).
        K: (3, 3) intrinsics of the flipped view, px.
        distortion: (k1, k2, k3), the lens's radial distortion (a flip keeps radial terms).
        exact: True for a planar mirror (an exact pinhole), False for the paraxial convex estimate.
    """

    centre_mm: np.ndarray
    R: np.ndarray
    K: np.ndarray
    distortion: tuple[float, float, float]
    exact: bool

    @property
    def T(self) -> np.ndarray:
        """(3,) translation of X_view = R X_world + T, mm."""
        return -self.R @ self.centre_mm


def flipped_intrinsics(camera: CameraSpec) -> np.ndarray:
    """(3, 3) K of a view flipped about the whole frame's centre: cx -> W - 1 - cx."""
    K = camera.K.copy()
    K[0, 2] = camera.resolution[0] - 1 - K[0, 2]
    return K


def reflect_point(point_mm: np.ndarray, mirror: MirrorSpec) -> np.ndarray:
    """Mirror image of a point in the tangent plane at the vertex."""
    n = np.asarray(mirror.normal)
    return point_mm - 2.0 * np.dot(point_mm - np.asarray(mirror.vertex_mm), n) * n


def paraxial_virtual_centre(mirror: MirrorSpec, point_mm: np.ndarray | None = None) -> np.ndarray:
    """Paraxial virtual image of ``point_mm`` (default: the camera centre) in a convex mirror, mm.

    The image lies on the line from the point through the centre of curvature C, at image distance
    s_i = s_o F / (s_o + F) behind the surface, where s_o = |P - C| - R is the object distance.
    For a planar mirror this is the plain reflection.
    """
    point = np.zeros(3) if point_mm is None else np.asarray(point_mm, dtype=np.float64)
    if mirror.planar:
        return reflect_point(point, mirror)
    C = mirror.centre_mm
    R, F = mirror.radius_mm, mirror.focal_mm
    to_point = point - C
    distance = float(np.linalg.norm(to_point))
    s_o = distance - R
    s_i = s_o * F / (s_o + F)
    return C + (R - s_i) * to_point / distance


def virtual_camera(camera: CameraSpec, mirror: MirrorSpec) -> VirtualCamera:
    """The flipped view of ``mirror`` as a camera (exact for planar, paraxial for convex mirrors)."""
    R = FLIP @ reflection_matrix(mirror.normal)  # det(FLIP) det(M) = +1: a proper rotation
    return VirtualCamera(centre_mm=paraxial_virtual_centre(mirror), R=R, K=flipped_intrinsics(camera),
                         distortion=tuple(camera.distortion), exact=mirror.planar)


def virtual_cameras(rig: RigSpec) -> tuple[VirtualCamera, VirtualCamera]:
    """Both views, in mirror order (mirror 0 first)."""
    return virtual_camera(rig.camera, rig.mirrors[0]), virtual_camera(rig.camera, rig.mirrors[1])


def baseline_mm(rig: RigSpec) -> float:
    """δX: distance between the two virtual centres, mm."""
    a, b = virtual_cameras(rig)
    return float(np.linalg.norm(a.centre_mm - b.centre_mm))
