"""Ground truth in a rectified view, from the simulator's per-pixel truth.

The calibration never sees the simulator's truth; only evaluation and training data generation do. To
compare, the true world points are carried into the calibrated left camera's frame with a rigid pose
(``left_camera_pose`` in ``mirrorstereo.calib.accuracy``, estimated from the calibration boards, whose true
corners the simulator knows), rotated into the rectified frame, and sampled with the same rectification maps
as the images (nearest neighbour, so object boundaries stay sharp).

This lives in ``sim`` (it needs only ``rig``) so that the training-pair generator
(:mod:`mirrorstereo.sim.rig_pairs`) and ``eval`` share the one formula.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.depth import disparity_pinhole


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
