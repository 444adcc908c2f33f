"""Fit the physical rig (camera and spherical mirrors) to calibration boards: the ``traced`` depth model.

A convex mirror's view has no single centre of projection: the virtual viewpoint moves over the mirror
with the field angle, so the pinhole-plus-distortion model of each view (:mod:`mirrorstereo.calib.calibrate`)
fits the boards' depths and drifts beyond them (``mirrorstereo calib-check --held-out-depth``: +0.4 % near,
-0.3 % far on the default rig). This module fits the rig itself instead, starting from its design (the rig
file): the camera's pinhole and radial distortion, each mirror's sphere (centre and radius) and every board's
pose, so that each corner lies on the ray its pixel reflects off its mirror.

Residual: the angle between the reflected ray and the direction from the ray's mirror point to the board
corner, rad (the component perpendicular to the ray over the distance). Unlike a re-projection error it
needs no forward projection through the sphere (which has no closed form), and unlike a board-plane
intersection it stays finite for any parameters.

The fit is local. On the default rig, from designs off by :data:`~mirrorstereo.calib.simulated.DESIGN_TOLERANCE`
(2 mm on each mirror's centre, 2 % on its radius, the camera as its own calibration knows it) five of five
converge, at twice and three times that three of five each (with the second start that
:func:`~mirrorstereo.calib.calibrate.traced_rig` adds). A fit that has not converged is refused (its residual
is well above the corners' own noise), never used.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from mirrorstereo.check import MirrorStereoError
from mirrorstereo.rig.optics import kabsch, pixel_rays, reflect
from mirrorstereo.rig.spec import CameraSpec, MirrorSpec, RigSpec
from mirrorstereo.sim.raytrace import near_sphere_hit

CAMERA_TERMS = 6  # fx, fy, cx, cy, k1, k2 (k3 stays at the design's: it and the mirrors' curvature trade off)
MIRROR_TERMS = 4  # sphere centre (3), radius
BOARD_TERMS = 6  # rotation vector, translation


class RigFitError(MirrorStereoError):
    """The rig fit did not converge to the boards: the design is too far from the rig."""


@dataclass(frozen=True)
class RigFitOptions:
    """Settings of :func:`fit_rig`.

    Attributes:
        refine_camera: also fit the camera's fx, fy, cx, cy, k1, k2 (a last stage). Off by default: the
            boards seen through the mirrors hardly tell the camera's focal length from the mirrors' curvature
            and distance (fits from three designs 0.5 % and 1 px off, default rig, 20 boards: fx 0.1-0.8 %
            off, radii +-26 mm, at the same residual), so the camera comes from its own calibration
            (boards seen directly, without the mirrors) in the rig file.
        max_evaluations: residual evaluations per stage. The boards leave a shallow valley (the mirrors'
            radii and distances trade off): after about 30 the residual changes by 0.1 % while the radii
            creep on by a few mm; 100 stop a stalled start three times sooner than 300 did.
        max_rms_ratio: a fit whose RMS ray angle exceeds this many times the corners' noise (``noise_mrad``
            of :func:`fit_rig`) is refused. Converged fits: 0.69 (default rig) and 0.71 (wide) times the
            views' own calibration residual; fits stuck in a wrong minimum from designs 2-3 times the
            tolerances off: 1.7 (0.45 mrad) and above.
    """

    refine_camera: bool = False
    max_evaluations: int = 100
    max_rms_ratio: float = 1.25


@dataclass(frozen=True, eq=False)
class RigFit:
    """What :func:`fit_rig` found.

    Attributes:
        rig: the design with the fitted camera and mirrors.
        board_R: (B, 3, 3) board -> world rotations; board_t: (B, 3) board origins, world mm.
        rms_mrad: RMS angle between corners and their rays, mrad.
    """

    rig: RigSpec
    board_R: np.ndarray
    board_t: np.ndarray
    rms_mrad: float

    def world_corners(self, object_points: np.ndarray) -> np.ndarray:
        """(B, N, 3) the boards' corners in the world, mm, from their (N, 3) board-frame positions."""
        return object_points @ np.transpose(self.board_R, (0, 2, 1)) + self.board_t[:, None]


def _camera_vector(camera: CameraSpec) -> np.ndarray:
    K = camera.K
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], camera.distortion[0], camera.distortion[1]])


def _mirror_vector(mirror: MirrorSpec) -> np.ndarray:
    return np.concatenate([mirror.centre_mm, [mirror.radius_mm]])


def _reflected_rays(camera: np.ndarray, k3: float, mirror: np.ndarray, uv: np.ndarray):
    """Rays of raw pixels ``uv`` (..., 2) reflected off the sphere ``mirror`` (centre, radius): (origin,
    direction), each (..., 3), world mm; NaN where the camera ray misses the sphere. Unlike the simulator's
    :func:`~mirrorstereo.sim.raytrace.intersect_mirror` it does not clip to the cap: a fit in progress may
    move a corner's hit past the rim, and its residual must stay smooth."""
    fx, fy, cx, cy, k1, k2 = camera
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    d = pixel_rays(uv, K, (k1, k2, k3))
    centre, radius = mirror[:3], mirror[3]
    t = near_sphere_hit(np.zeros_like(d), d, centre, radius)
    point = np.where(np.isfinite(t), t, np.nan)[..., None] * d
    return point, reflect(d, (point - centre) / radius)


def _angles(params: np.ndarray, k3: float, pixels: np.ndarray, object_points: np.ndarray) -> np.ndarray:
    """(2 B N 3,) residual vector, rad: pixels (2, B, N, 2) raw px of mirror 0 and 1; object_points (N, 3)."""
    camera = params[:CAMERA_TERMS]
    mirrors = params[CAMERA_TERMS:CAMERA_TERMS + 2 * MIRROR_TERMS].reshape(2, MIRROR_TERMS)
    boards = params[CAMERA_TERMS + 2 * MIRROR_TERMS:].reshape(-1, BOARD_TERMS)
    R = Rotation.from_rotvec(boards[:, :3]).as_matrix()
    corners = object_points @ np.transpose(R, (0, 2, 1)) + boards[:, None, 3:]  # (B, N, 3) world
    out = []
    for index in range(2):
        origin, direction = _reflected_rays(camera, k3, mirrors[index], pixels[index])
        v = corners - origin
        along = np.sum(v * direction, axis=-1, keepdims=True)
        out.append(((v - along * direction) / np.linalg.norm(v, axis=-1, keepdims=True)).ravel())
    return np.nan_to_num(np.concatenate(out), nan=1.0)  # a ray that misses its sphere: a large residual


def _sparsity(boards: int, corners: int) -> lil_matrix:
    """Which parameters each residual depends on (the camera, its mirror, its board)."""
    first_board = CAMERA_TERMS + 2 * MIRROR_TERMS
    A = lil_matrix((2 * boards * corners * 3, first_board + BOARD_TERMS * boards), dtype=np.int8)
    for index in range(2):
        for b in range(boards):
            rows = slice((index * boards + b) * corners * 3, (index * boards + b + 1) * corners * 3)
            A[rows, :CAMERA_TERMS] = 1
            A[rows, CAMERA_TERMS + MIRROR_TERMS * index:CAMERA_TERMS + MIRROR_TERMS * (index + 1)] = 1
            A[rows, first_board + BOARD_TERMS * b:first_board + BOARD_TERMS * (b + 1)] = 1
    return A


def _triangulated_boards(camera: np.ndarray, k3: float, mirrors: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(B, N, 3) world corners of the boards under the design: each corner triangulated from its two rays."""
    from mirrorstereo.recon.traced import triangulate_rays

    rays = [_reflected_rays(camera, k3, mirrors[i], pixels[i].reshape(-1, 2)) for i in range(2)]
    return triangulate_rays(*rays[0], *rays[1]).reshape(pixels.shape[1], -1, 3)


def _board_poses(corners: np.ndarray, object_points: np.ndarray) -> np.ndarray:
    """(B, 6) board poses (rotation vector, translation) from (B, N, 3) world corners: one rigid fit per board."""
    poses = []
    for board in corners:
        R, t = kabsch(object_points, board)
        poses.append(np.concatenate([Rotation.from_matrix(R).as_rotvec(), t]))
    return np.array(poses)


def fit_rig(design: RigSpec, pixels: np.ndarray, object_points: np.ndarray, noise_mrad: float,
            options: RigFitOptions = RigFitOptions(), board_starts: tuple[np.ndarray, ...] = ()) -> RigFit:
    """Fit the camera, both mirrors and the boards' poses to board corners seen through both mirrors.

    Args:
        design: the rig as designed (the starting point; its apertures, edge distance and names are kept).
        pixels: (2, B, N, 2) raw camera pixels of the N corners of B boards through mirror 0 and mirror 1.
        object_points: (N, 3) the corners in the board's frame, mm (z = 0).
        noise_mrad: the corners' noise as a ray angle, mrad: the views' own calibration residual, RMS px
            over focal length px (:func:`~mirrorstereo.calib.calibrate.corner_noise_mrad`); a converged
            fit stays below it, so ``options.max_rms_ratio`` times it bounds what is accepted.
        options: see :class:`RigFitOptions`.
        board_starts: more starting points, each (B, N, 3) world corners of the boards, mm (e.g. the views'
            own calibration of the boards carried into the world by the design's virtual camera:
            :func:`~mirrorstereo.calib.calibrate.traced_rig`). The first start triangulates the corners with
            the design's rays; the others are tried in turn while no start has converged (from designs 2-3
            times the tolerances off, each converges where the other stalls in about half the cases).

    Returns:
        :class:`RigFit`.

    Raises:
        RigFitError: the fit's RMS ray angle exceeds ``options.max_rms_ratio * noise_mrad``, or the fit left
            an unphysical rig (a mirror on the wrong side, an aperture wider than its sphere), or the design
            has a planar mirror.
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    object_points = np.asarray(object_points, dtype=np.float64)
    if pixels.ndim != 4 or pixels.shape[0] != 2 or pixels.shape[-1] != 2 or pixels.shape[2] != len(object_points):
        raise ValueError(f"pixels: expected (2, B, {len(object_points)}, 2), got {pixels.shape}")
    if any(m.planar for m in design.mirrors):
        raise RigFitError(f"rig {design.name!r}: the rig fit models spherical mirrors; a planar mirror's view is "
                          f"central and the pinhole model is exact for it")
    k3 = design.camera.distortion[2]
    camera = _camera_vector(design.camera)
    mirrors = np.stack([_mirror_vector(m) for m in design.mirrors])
    count = pixels.shape[1]
    A = _sparsity(count, pixels.shape[2])
    first_board = CAMERA_TERMS + 2 * MIRROR_TERMS

    def solve(params: np.ndarray, free: slice) -> np.ndarray:
        def residual(x):
            full = params.copy()
            full[free] = x
            return _angles(full, k3, pixels, object_points)

        sol = least_squares(residual, params[free], jac_sparsity=A[:, free], x_scale="jac", method="trf",
                            max_nfev=options.max_evaluations)
        out = params.copy()
        out[free] = sol.x
        return out

    def stages(boards: np.ndarray) -> tuple[np.ndarray, float]:
        # each from the last: the boards under the design; the mirrors and the boards; everything (the
        # camera and the mirrors together from the design slide into a wrong minimum more often)
        params = np.concatenate([camera, mirrors.ravel(), boards.ravel()])
        params = solve(params, slice(first_board, None))
        params = solve(params, slice(CAMERA_TERMS, None))
        if options.refine_camera:
            params = solve(params, slice(0, None))
        return params, float(np.sqrt(np.mean(_angles(params, k3, pixels, object_points) ** 2))) * 1e3

    limit = options.max_rms_ratio * noise_mrad
    starts = [_triangulated_boards(camera, k3, mirrors, pixels)] + [np.asarray(s, np.float64) for s in board_starts]
    best = (None, math.inf)
    for corners in starts:
        params, rms = stages(_board_poses(corners, object_points))
        best = min(best, (params, rms), key=lambda pair: pair[1])
        if rms <= limit:
            break
    params, rms = best
    if not rms <= limit:
        raise RigFitError(f"rig fit of {design.name!r} did not converge: RMS ray angle {rms:.2f} mrad, above "
                          f"{options.max_rms_ratio} x the corners' {noise_mrad:.2f} mrad, from {len(starts)} "
                          f"start(s) (is the rig file's design within a few mm of the rig?)")
    fitted = _fitted_rig(design, params, k3)
    poses = params[first_board:].reshape(-1, BOARD_TERMS)
    return RigFit(fitted, Rotation.from_rotvec(poses[:, :3]).as_matrix(), poses[:, 3:].copy(), rms)


def _fitted_rig(design: RigSpec, params: np.ndarray, k3: float) -> RigSpec:
    fx, fy, cx, cy, k1, k2 = params[:CAMERA_TERMS]
    sx = design.camera.focal_mm / fx
    sy = design.camera.focal_mm / fy
    try:
        camera = dataclasses.replace(design.camera, pixel_size_mm=(float(sx), float(sy)),
                                     principal_point_px=(float(cx), float(cy)),
                                     distortion=(float(k1), float(k2), float(k3)))
        mirrors = []
        for mirror, vector in zip(design.mirrors, params[CAMERA_TERMS:CAMERA_TERMS + 2 * MIRROR_TERMS].reshape(2, -1)):
            centre, radius = vector[:3], float(vector[3])
            # keep the design's axis: the cap is the same sphere, its vertex where the axis meets it
            vertex = centre + radius * np.asarray(mirror.normal)
            mirrors.append(dataclasses.replace(mirror, vertex_mm=tuple(float(v) for v in vertex), radius_mm=radius))
        return dataclasses.replace(design, camera=camera, mirrors=tuple(mirrors))
    except ValueError as err:
        raise RigFitError(f"rig fit of {design.name!r} did not converge to a physical rig ({err}): is the rig "
                          f"file's design within a few mm of the rig?") from None
