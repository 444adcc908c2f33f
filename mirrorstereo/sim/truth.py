"""Ground truth in a rectified view, from the simulator's per-pixel truth.

The calibration never sees the simulator's truth; only evaluation and training data generation do. To
compare, the true world points are carried into the calibrated left camera's frame with a rigid pose
(``left_camera_pose`` in ``mirrorstereo.calib.accuracy``, estimated from the calibration boards, whose true
corners the simulator knows), rotated into the rectified frame, and sampled with the same rectification maps
as the images (nearest neighbour, so object boundaries stay sharp): :func:`rectified_truth`. Measurements
that difference neighbouring points (a triangulated area) need each point on its own rectified ray instead:
:func:`traced_rectified_truth` ray-traces the scene along the calibrated model's rays.

This lives in ``sim`` (it needs only ``rig`` and the ray tracer) so that the training-pair generator
(:mod:`mirrorstereo.sim.rig_pairs`) and ``eval`` share the one formula.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.depth import disparity_pinhole
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.sim.raytrace import scene_frame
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


def traced_rectified_truth(rig: RigSpec, scene: SceneSpec, calib: RigCalibration,
                           pose: tuple[np.ndarray, np.ndarray], shape: tuple[int, int]) -> RectifiedTruth:
    """The scene ray-traced along the rectified left view's own pinhole rays (no mirrors).

    :func:`rectified_truth` resamples a rendered frame's points, so each rectified pixel gets the point of
    the nearest raw pixel, up to half a pixel off its own ray. A depth map from a matcher has every point on
    its own ray (``points_from_depth``); measurements that difference neighbouring points (triangulated
    area) need truth on the same rays: on development seeds 100-103 the triangulated area of the resampled
    truth moved by -7 to +14 % (median 6 %) against this one. The calibrated model's rays are placed in the
    world by ``pose``, so this is the truth *as the calibration sees the scene*.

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
    primitives = compile_scene(scene, *scene_frame(rig))
    hit, index = trace_scene(primitives, origins, directions)
    ids = np.array([p.object_id for p in primitives] + [-1])[index].reshape(shape)
    missed = ~np.isfinite(hit.reshape(shape))
    points = (((origins + directions * hit[:, None]) @ R.T + t) @ calib.left.R_rect.T).reshape(*shape, 3)
    points[missed] = np.nan
    ids[missed] = -1
    depth = points[..., 2]
    disparity = disparity_pinhole(depth, calib.focal_px, calib.baseline_mm) - calib.disparity_offset_px
    return RectifiedTruth(points.astype(np.float32), depth.astype(np.float32), disparity.astype(np.float32),
                          ids.astype(np.int16))
