"""How good a calibration is, measured on held-out board frames.

* :func:`heldout_reprojection`: per-view RMS reprojection error of boards the calibration never saw
  (each board posed by solvePnP with the calibrated intrinsics).
* :func:`rectified_row_error`: vertical offset between the two views' rectified corners (px).
* :func:`left_camera_pose` and :func:`depth_error_by_field`: with the simulator's true corner positions,
  the depth error of triangulated board corners (points on rendered planes) binned from the centre of the
  rectified view to its periphery: where the pinhole-plus-distortion model of a convex mirror view fails;
  :func:`depth_error_by_distance`: the same by depth, signed (how it drifts beyond the boards' depths).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mirrorstereo.calib.calibrate import (
    CalibrationError,
    board_object_points,
    detect_board,
    reprojection_rms,
    split_views,
    view_pose,
)
from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration


def detect_pairs(calib: RigCalibration, frames: list[np.ndarray], pattern: tuple[int, int]):
    """Board corners in (left, right) view pixels for every frame where both views see the board.

    Returns a list of (frame index, left (N, 1, 2) float32, right (N, 1, 2) float32).
    """
    out = []
    for index, frame in enumerate(frames):
        views = split_views(frame, calib.split_px)
        found = [detect_board(views[view.mirror], pattern) for view in (calib.left, calib.right)]
        if all(c is not None for c in found):
            out.append((index, found[0], found[1]))
    return out


def heldout_reprojection(calib: RigCalibration, frames: list[np.ndarray], corners: tuple[int, int],
                         square_mm: float) -> tuple[float, float]:
    """(left, right) RMS reprojection error on held-out frames, px."""
    pairs = detect_pairs(calib, frames, corners)
    if not pairs:
        raise CalibrationError("no held-out frame shows the board in both views")
    objp = board_object_points(corners, square_mm)
    return (reprojection_rms(calib.left, objp, [p[1] for p in pairs]),
            reprojection_rms(calib.right, objp, [p[2] for p in pairs]))


def rectify_points(view: ViewCalibration, points: np.ndarray) -> np.ndarray:
    """View pixels (N, 2) -> rectified pixels (N, 2) of the same view (undistort, rotate, project)."""
    return cv2.undistortPoints(points.reshape(-1, 1, 2).astype(np.float64), view.K, view.dist,
                               R=view.R_rect, P=view.P_rect).reshape(-1, 2)


def rectified_row_error(calib: RigCalibration, frames: list[np.ndarray], corners: tuple[int, int]) -> np.ndarray:
    """|y_left - y_right| of every detected corner after rectification, px (flat array)."""
    errors = [np.abs(rectify_points(calib.left, l)[:, 1] - rectify_points(calib.right, r)[:, 1])
              for _, l, r in detect_pairs(calib, frames, corners)]
    return np.concatenate(errors) if errors else np.zeros(0)


def left_camera_pose(calib: RigCalibration, frames: list[np.ndarray], world_corners: list[np.ndarray],
                     corners: tuple[int, int], square_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with X_left = R X_world + t, from boards whose true world corners are known (simulation).

    Each board is posed in the left view by solvePnP; one rigid fit maps all true corners onto them.
    """
    pairs = detect_pairs(calib, frames, corners)
    return view_pose(calib.left, [left for _, left, _ in pairs], [world_corners[index] for index, _, _ in pairs],
                     board_object_points(corners, square_mm))


@dataclass(frozen=True)
class FieldError:
    """Depth error of triangulated corners in bands of rectified radius (centre -> periphery).

    Attributes:
        band_edges: (k + 1,) band limits as a fraction of the rectified half-diagonal.
        median_rel_error_pct: (k,) median |Z_est - Z_true| / Z_true per band, percent.
        counts: (k,) corners per band.
    """

    band_edges: np.ndarray
    median_rel_error_pct: np.ndarray
    counts: np.ndarray


def _triangulated_depths(calib: RigCalibration, pose: tuple[np.ndarray, np.ndarray], frames: list[np.ndarray],
                         world_corners: list[np.ndarray], corners: tuple[int, int], model: str = "pinhole"):
    """(z_est, z_true, rectified left px (N, 2)) of every board corner both views detect, mm: triangulated
    from both rectified views (``pinhole``: through ``Q``; ``traced``: the rig fit's rays), and the
    simulator's truth in the rectified left frame."""
    from mirrorstereo.recon.traced import traced_points_at

    R_wl, t_wl = pose
    estimated, true, pixels = [], [], []
    for index, left, right in detect_pairs(calib, frames, corners):
        pl, pr = rectify_points(calib.left, left), rectify_points(calib.right, right)
        disparity = pl[:, 0] - pr[:, 0]
        if model == "traced":
            estimated.append(traced_points_at(calib, pl, disparity + calib.disparity_offset_px)[:, 2])
        else:
            homogeneous = np.concatenate([pl, disparity[:, None], np.ones((len(pl), 1))], axis=1) @ calib.Q.T
            estimated.append(homogeneous[:, 2] / homogeneous[:, 3])
        true.append(((world_corners[index] @ R_wl.T + t_wl) @ calib.left.R_rect.T)[:, 2])
        pixels.append(pl)
    if not estimated:
        raise CalibrationError("no held-out frame shows the board in both views")
    return np.concatenate(estimated), np.concatenate(true), np.concatenate(pixels)


def depth_error_by_field(calib: RigCalibration, pose: tuple[np.ndarray, np.ndarray], frames: list[np.ndarray],
                         world_corners: list[np.ndarray], corners: tuple[int, int],
                         bands: int = 3) -> FieldError:
    """Triangulate held-out board corners from both rectified views and compare depth with the truth."""
    z_est, z_true, pl = _triangulated_depths(calib, pose, frames, world_corners, corners)
    w, h = calib.rectified_size
    err = np.abs(z_est - z_true) / z_true
    rad = np.hypot(pl[:, 0] - w / 2, pl[:, 1] - h / 2) / (0.5 * np.hypot(w, h))
    edges = np.quantile(rad, np.linspace(0, 1, bands + 1))
    band = np.clip(np.searchsorted(edges, rad, side="right") - 1, 0, bands - 1)
    medians = np.array([100 * np.median(err[band == b]) if np.any(band == b) else np.nan for b in range(bands)])
    counts = np.array([int(np.sum(band == b)) for b in range(bands)])
    return FieldError(edges, medians, counts)


def depth_error_by_distance(calib: RigCalibration, pose: tuple[np.ndarray, np.ndarray], frames: list[np.ndarray],
                            world_corners: list[np.ndarray], corners: tuple[int, int],
                            bands: int = 3, model: str = "pinhole") -> list[tuple[float, float, float, float, float]]:
    """Signed depth error of triangulated held-out corners in equal-count bands of true depth.

    The pinhole-plus-distortion model of a convex mirror view holds best at the depths its boards were
    at; held-out boards beyond them (``render_boards(depth_range_mm=...)``) show how it drifts. ``model``
    ``traced`` triangulates the rig fit's rays instead (``calib.traced``).

    Returns:
        Per band, near to far: (min depth mm, max depth mm, median, 10th and 90th percentile of
        Z_est / Z_true - 1 in percent).
    """
    z_est, z_true, _ = _triangulated_depths(calib, pose, frames, world_corners, corners, model)
    error = 100 * (z_est / z_true - 1)
    out = []
    for part in np.array_split(np.argsort(z_true), bands):
        e = error[part]
        out.append((float(z_true[part].min()), float(z_true[part].max()), float(np.median(e)),
                    float(np.percentile(e, 10)), float(np.percentile(e, 90))))
    return out


def evaluate_rig(rig, model: str = "standard", train: int = 20, held_out: int = 8, seed: int = 1,
                 fix_intrinsics: bool = False, held_out_depth_mm: tuple[float, float] | None = None,
                 fit_rig: bool = False) -> dict:
    """Calibrate a rig from rendered boards and measure the result on held-out boards (simulation only).

    ``held_out_depth_mm``: (near, far) distances of the held-out boards from the mirrors' edge, mm; None:
    the rig's working range, where the training boards are. ``fit_rig``: also fit the physical rig (from
    :func:`~mirrorstereo.calib.simulated.as_designed`) and measure the traced depth the same way.

    Returns a flat dict of figures: training and held-out RMS per view (px), median and max rectified
    row error (px), calibrated and paraxial baselines (mm), median relative depth error of board
    corners in three bands from the centre of the rectified view to its periphery (percent), and the
    signed depth error in three bands of depth (:func:`depth_error_by_distance`).
    """
    from mirrorstereo.calib.calibrate import CalibrationOptions, calibrate_frames
    from mirrorstereo.rig.virtual import baseline_mm
    from mirrorstereo.sim.board import BoardSpec, render_boards

    board = BoardSpec()
    frames = render_boards(rig, board, train, seed=seed)
    held = render_boards(rig, board, held_out, seed=seed + 1000, depth_range_mm=held_out_depth_mm)
    options = CalibrationOptions(board_corners=board.corners, square_mm=board.square_mm, model=model,
                                 fix_intrinsics=fix_intrinsics)
    design = None
    if fit_rig:
        from mirrorstereo.calib.simulated import as_designed

        design = as_designed(rig, seed)
    calib, report = calibrate_frames([f.image for f, _ in frames], options, rig_name=rig.name, fit_rig=design)
    held_images = [f.image for f, _ in held]
    heldout = heldout_reprojection(calib, held_images, board.corners, board.square_mm)
    rows = rectified_row_error(calib, held_images, board.corners)
    pose = left_camera_pose(calib, [f.image for f, _ in frames], [c for _, c in frames], board.corners,
                            board.square_mm)
    field = depth_error_by_field(calib, pose, held_images, [c for _, c in held], board.corners)
    by_depth = depth_error_by_distance(calib, pose, held_images, [c for _, c in held], board.corners)
    traced = {}
    if fit_rig:
        traced = {"rig_fit_mrad": report.rig_fit_mrad,
                  "traced_signed_depth_error_pct_by_distance": depth_error_by_distance(
                      calib, pose, held_images, [c for _, c in held], board.corners, model="traced")}
    return {
        "rig": rig.name, "model": model, "frames_used": len(report.used), "train_rms_px": report.rms_px,
        "heldout_rms_px": heldout, "row_error_median_px": float(np.median(rows)),
        "row_error_max_px": float(np.max(rows)), "baseline_mm": calib.baseline_mm,
        "paraxial_baseline_mm": baseline_mm(rig),
        "depth_error_pct_centre_mid_periphery": tuple(float(v) for v in field.median_rel_error_pct),
        "signed_depth_error_pct_by_distance": by_depth,
        "rectified_size": calib.rectified_size, "disparity_offset_px": calib.disparity_offset_px,
        **traced,
    }
