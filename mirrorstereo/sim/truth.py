"""Ground truth in a rectified view, from the simulator's per-pixel truth.

The calibration never sees the simulator's truth; only evaluation and training data generation do. To
compare, the true world points are carried into the calibrated left camera's frame with a rigid pose
(``left_camera_pose`` in ``mirrorstereo.calib.accuracy``, estimated from the calibration boards, whose true
corners the simulator knows), rotated into the rectified frame, and sampled with the same rectification maps
as the images (nearest neighbour, so object boundaries stay sharp): :func:`rectified_truth`. Measurements
that difference neighbouring points (a triangulated area) need each point on its own ray instead:
:func:`rig_rectified_truth` ray-traces the scene along the ray the rig itself has for each rectified pixel (what
the pixel shows), :func:`traced_rectified_truth` along the calibrated model's pinhole rays (the scene as the
calibration sees it).

This lives in ``sim`` (it needs only ``rig`` and the ray tracer) so that the training-pair generator
(:mod:`mirrorstereo.sim.rig_pairs`) and ``eval`` share the one formula.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.depth import disparity_pinhole
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.sim.raytrace import scene_frame, trace_camera_rays
from mirrorstereo.sim.render import trace_scene
from mirrorstereo.sim.scene import SceneSpec, compile_scene


@dataclass(frozen=True, eq=False)
class RectifiedTruth:
    """Truth of one frame in a rectified view, (h, w) = the rectified size.

    Attributes:
        points_mm: (h, w, 3) float32 points in the rectified left camera frame, mm; NaN where none.
        depth_mm: (h, w) float32 Z of ``points_mm``.
        disparity_px: (h, w) float32 the disparity a perfect matcher measures on the rectified pair:
            f B / Z - ``calib.disparity_offset_px``, with the calibrated f and B; NaN where none.
        object_id: (h, w) int16 as in :class:`~mirrorstereo.sim.render.Frame` (-1 nothing, 0 background).
    """

    points_mm: np.ndarray
    depth_mm: np.ndarray
    disparity_px: np.ndarray
    object_id: np.ndarray


def rectified_truth(points_world_mm: np.ndarray, object_id: np.ndarray, calib: RigCalibration,
                    left_maps: tuple[np.ndarray, np.ndarray], pose: tuple[np.ndarray, np.ndarray]) -> RectifiedTruth:
    """Carry a frame's truth into the rectified left view.

    Given the *right* view's maps instead, it gives the truth seen by each rectified right pixel, still in
    the rectified left frame: the rectified right frame is that frame shifted by the baseline along x, so
    the depth and the disparity (right pixel x sees left pixel x + d) hold for the right view as they are.

    Args:
        points_world_mm: (H, W, 3) world points of the raw frame (``Frame.points_mm``), NaN where none.
        object_id: (H, W) int16 (``Frame.object_id``).
        calib: the calibration whose rectified left view is the target.
        left_maps: (map_x, map_y) (h, w) float32 raw-frame px of the left view (``rectification_maps``).
        pose: (R, t), X_left = R X_world + t (mm).
    """
    map_x, map_y = left_maps
    R, t = pose
    R_rect = calib.left.R_rect
    # nearest-neighbour sampling: never blend a foreground point with the wall behind it
    inside = (map_x >= 0) & (map_y >= 0)
    ui = np.clip(np.rint(map_x).astype(np.int64), 0, points_world_mm.shape[1] - 1)
    vi = np.clip(np.rint(map_y).astype(np.int64), 0, points_world_mm.shape[0] - 1)
    world = points_world_mm[vi, ui]
    ids = np.where(inside, object_id[vi, ui], -1).astype(np.int16)
    rect = (world @ R.T + t) @ R_rect.T
    rect[~inside] = np.nan
    depth = rect[..., 2]
    disparity = disparity_pinhole(depth, calib.focal_px, calib.baseline_mm) - calib.disparity_offset_px
    return RectifiedTruth(rect.astype(np.float32), depth.astype(np.float32), disparity.astype(np.float32), ids)


def _traced_truth(rig: RigSpec, scene: SceneSpec, calib: RigCalibration, pose: tuple[np.ndarray, np.ndarray],
                  origins: np.ndarray, directions: np.ndarray, shape: tuple[int, int]) -> RectifiedTruth:
    """The scene traced along one world ray per rectified pixel (origins, directions (h * w, 3), world mm;
    NaN directions: no ray), its points carried into the rectified left frame by ``pose``."""
    R, t = pose
    primitives = compile_scene(scene, *scene_frame(rig))
    has_ray = np.isfinite(directions).all(axis=1)
    hit = np.full(len(directions), np.inf)
    index = np.full(len(directions), -1, np.int64)
    hit[has_ray], index[has_ray] = trace_scene(primitives, np.ascontiguousarray(origins[has_ray]),
                                               np.ascontiguousarray(directions[has_ray]))
    ids = np.array([p.object_id for p in primitives] + [-1])[index].reshape(shape)
    missed = ~np.isfinite(hit.reshape(shape))
    world = origins + directions * np.where(np.isfinite(hit), hit, np.nan)[:, None]
    points = ((world @ R.T + t) @ calib.left.R_rect.T).reshape(*shape, 3)
    points[missed] = np.nan
    ids[missed] = -1
    depth = points[..., 2]
    disparity = disparity_pinhole(depth, calib.focal_px, calib.baseline_mm) - calib.disparity_offset_px
    return RectifiedTruth(points.astype(np.float32), depth.astype(np.float32), disparity.astype(np.float32),
                          ids.astype(np.int16))


def traced_rectified_truth(rig: RigSpec, scene: SceneSpec, calib: RigCalibration,
                           pose: tuple[np.ndarray, np.ndarray], shape: tuple[int, int]) -> RectifiedTruth:
    """The scene ray-traced along the rectified left view's own pinhole rays (no mirrors).

    :func:`rectified_truth` resamples a rendered frame's points, so each rectified pixel gets the point of
    the nearest raw pixel, up to half a pixel off its own ray. A depth map from a matcher has every point on
    its own ray (``points_from_depth``); measurements that difference neighbouring points (triangulated
    area) need truth on the same rays: on development seeds 100-103 the triangulated area of the resampled
    truth moved by -7 to +14 % (median 6 %) against this one. The calibrated model's rays are placed in the
    world by ``pose``, so this is the truth *as the calibration sees the scene*; a convex mirror's view has
    no single centre, and where the calibration's pinhole misplaces a pixel's ray the truth draws the scene
    off where the image shows it (:func:`rig_rectified_truth`).

    Args:
        rig: the physical rig (its scene frame places the scene).
        scene: the scene.
        calib: the calibration whose rectified left view is the target.
        pose: (R, t), X_left = R X_world + t (mm).
        shape: (h, w) of the rectified view.

    Returns:
        :class:`RectifiedTruth` of (h, w); ``object_id`` -1 where a ray hits nothing.
    """
    R, t = pose
    P = calib.left.P_rect
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    rays = np.stack([(u - P[0, 2]) / P[0, 0], (v - P[1, 2]) / P[1, 1], np.ones_like(u)], -1).reshape(-1, 3)
    directions = rays @ (R.T @ calib.left.R_rect.T).T  # rectified -> world directions
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    origins = np.broadcast_to(-R.T @ t, directions.shape).copy()
    return _traced_truth(rig, scene, calib, pose, origins, directions, shape)


def rig_pixel_rays(rig: RigSpec, left_maps: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The rig's own ray of each rectified left pixel: the camera's ray through the raw-frame position the
    rectification maps give the pixel, reflected off the mirror it hits.

    Args:
        rig: the physical rig (camera and mirrors).
        left_maps: (map_x, map_y) (h, w) float raw-frame px of the left view (``rectification_maps``); pixels
            whose position lies outside the frame have no ray.

    Returns:
        (origins, directions): (h * w, 3) float64 each, world mm: the ray's start on the mirror and its unit
        direction, row-major; NaN where there is no ray (outside the frame, or the camera ray misses both
        mirrors).

    Example:
        >>> from mirrorstereo.config import resolve_config
        >>> from mirrorstereo.rig.spec import load_rig
        >>> rig = load_rig(resolve_config("default", "rig"))
        >>> map_x = np.array([[100.0, 101.0], [-1.0, 100.5]], np.float32)        # -1: outside the frame
        >>> map_y = np.array([[240.0, 240.0], [-1.0, 241.0]], np.float32)
        >>> origins, directions = rig_pixel_rays(rig, (map_x, map_y))
        >>> origins.shape, bool(np.isnan(directions[2]).all())
        ((4, 3), True)
        >>> np.round(np.linalg.norm(directions[[0, 1, 3]], axis=1), 6).tolist()
        [1.0, 1.0, 1.0]
    """
    map_x, map_y = (np.asarray(m, np.float64) for m in left_maps)
    if map_x.shape != map_y.shape or map_x.ndim != 2:
        raise ValueError(f"left_maps: expected two (h, w) arrays, got {map_x.shape} and {map_y.shape}")
    width, height = rig.camera.resolution
    inside = ((map_x >= 0) & (map_x <= width - 1) & (map_y >= 0) & (map_y <= height - 1)).reshape(-1)
    origins = np.full((map_x.size, 3), np.nan)
    directions = np.full((map_x.size, 3), np.nan)
    uv = np.stack([map_x.reshape(-1)[inside], map_y.reshape(-1)[inside]], axis=-1)
    origins[inside], directions[inside], *_ = trace_camera_rays(rig, uv)
    return origins, directions


def rig_rectified_truth(rig: RigSpec, scene: SceneSpec, calib: RigCalibration, pose: tuple[np.ndarray, np.ndarray],
                        left_maps: tuple[np.ndarray, np.ndarray],
                        rays: tuple[np.ndarray, np.ndarray] | None = None) -> RectifiedTruth:
    """The scene ray-traced along the rig's own ray of each rectified left pixel (:func:`rig_pixel_rays`): what
    the pixel shows.

    The rendered view is the rig's, and so is the rectified image the matcher and the watershed see; the
    calibrated pinhole of :func:`traced_rectified_truth` approximates the rig's rays and draws each object up
    to about a pixel off where the view shows it (rendered scenes of ``objects-check``, seeds 200-299: its
    object tops 0.7 px below the pinhole truth's in the upper half of the view, 0.1 px above in the lower
    half). Against this truth the watershed's labels score a mean IoU of 0.985 instead of 0.974 there, and
    the object pixels' median depth error falls from 0.14 to 0.13 %. Each point is the rig's hit on the true
    surface, carried into the rectified left frame by ``pose``, so its area triangulates the surface itself.

    Args:
        rig: the physical rig (camera, mirrors, scene frame).
        scene: the scene.
        calib: the calibration whose rectified left view is the target (``left.R_rect``, f and B).
        pose: (R, t), X_left = R X_world + t (mm).
        left_maps: (map_x, map_y) (h, w) float raw-frame px of the left view (``rectification_maps``).
        rays: :func:`rig_pixel_rays` of ``rig`` and ``left_maps``, to trace several scenes along the same rays;
            None: computed here.

    Returns:
        :class:`RectifiedTruth` of (h, w); ``object_id`` -1 where there is no ray or it hits nothing.

    Example:
        >>> from mirrorstereo.config import resolve_config
        >>> from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
        >>> from mirrorstereo.rig.spec import load_rig
        >>> from mirrorstereo.sim.scene import PrimitiveSpec
        >>> rig = load_rig(resolve_config("default", "rig"))
        >>> wall = SceneSpec(name="wall", objects=(PrimitiveSpec("plane", (0.0, 0.0, 950.0), background=True),))
        >>> K = np.array([[500.0, 0, 1], [0, 500, 0.5], [0, 0, 1]])
        >>> view = ViewCalibration(1, K, np.zeros(5), np.eye(3), np.hstack([K, np.zeros((3, 1))]))
        >>> calib = RigCalibration((640, 480), (3, 2), view, view, np.eye(3), [-100.0, 0, 0], np.eye(4))
        >>> v, u = np.mgrid[0:2, 0:3].astype(np.float32)                 # six raw pixels of the left half
        >>> truth = rig_rectified_truth(rig, wall, calib, (np.eye(3), np.zeros(3)), (100 + u, 240 + v))
        >>> truth.object_id.tolist()                                      # the wall (a background: id 0)
        [[0, 0, 0], [0, 0, 0]]
        >>> origin, frame_R = scene_frame(rig)                           # its points 950 mm into the scene
        >>> np.round(((truth.points_mm.reshape(-1, 3) - origin) @ frame_R)[:, 2], 1).tolist()
        [950.0, 950.0, 950.0, 950.0, 950.0, 950.0]
    """
    origins, directions = rig_pixel_rays(rig, left_maps) if rays is None else rays
    return _traced_truth(rig, scene, calib, pose, origins, directions, np.shape(left_maps[0]))
