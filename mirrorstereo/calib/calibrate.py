"""Checkerboard calibration of the two mirror views and of the stereo pair they form.

Pipeline per frame: flip the raw frame about its centre (each mirror view is mirror-reversed), keep one
mirror's half for each view, find the board with sub-pixel corners, fix the corner order from the board's
black origin square. Then: per-view intrinsics and distortion (cv2.calibrateCamera), the pair's R, T with
those intrinsics fixed (cv2.stereoCalibrate, given the same distortion-model flags, or it silently drops
to five coefficients), the stereo-left view chosen from the calibrated baseline, and a rectification
whose window is chosen from where both views really have data.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from mirrorstereo.calib.rig_fit import RigFitOptions, fit_rig
from mirrorstereo.check import InputError, MirrorStereoError
from mirrorstereo.rig.calibration import RigCalibration, TracedRig, ViewCalibration
from mirrorstereo.rig.optics import kabsch
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.rig.virtual import virtual_cameras

MODEL_FLAGS = {
    "standard": 0,  # k1 k2 p1 p2 k3
    "radial": cv2.CALIB_ZERO_TANGENT_DIST,
    "rational": cv2.CALIB_RATIONAL_MODEL,  # + k4 k5 k6
    "thin_prism": cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL,  # + s1..s4
}


class CalibrationError(MirrorStereoError):
    """Calibration cannot proceed: too few usable frames, or the board is never found."""


@dataclass(frozen=True)
class CalibrationOptions:
    """Settings of :func:`calibrate_frames`.

    Attributes:
        board_corners: (cols, rows) inner corners; cols + rows should be odd (unambiguous origin).
        square_mm: square size, mm.
        model: distortion model of each view: standard | radial | rational | thin_prism.
        min_frames: fewest frames in which both views see the board.
        split_px: raw-frame column where the two mirrors meet (None: the frame's centre).
        rectified_scale: rectified focal length relative to the views' mean focal length.
        fix_intrinsics: keep the per-view intrinsics in the stereo step (True), or refine them jointly
            with R and T (False: both views' corners then constrain the shared geometry).
        max_depth_mm: the farthest depth matching must reach, mm; it sets the rectified right view's
            disparity offset (``RigCalibration.disparity_offset_px``) so that depth maps to disparity >= 0.
    """

    board_corners: tuple[int, int] = (9, 6)
    square_mm: float = 16.0
    model: Literal["standard", "radial", "rational", "thin_prism"] = "standard"
    min_frames: int = 6
    split_px: float | None = None
    rectified_scale: float = 1.0
    fix_intrinsics: bool = False
    max_depth_mm: float = 1500.0

    def __post_init__(self) -> None:
        if min(self.board_corners) < 3 or not self.square_mm > 0:
            raise ValueError(f"board: expected at least 3x3 corners and a positive square size, got "
                             f"{self.board_corners}, {self.square_mm}")
        if not self.max_depth_mm > 0:
            raise ValueError(f"max_depth_mm: expected a positive depth, got {self.max_depth_mm}")
        if self.min_frames < 3:
            raise ValueError(f"min_frames: expected at least 3, got {self.min_frames}")


@dataclass(frozen=True)
class CalibrationReport:
    """What calibration measured.

    Attributes:
        used: indices of the frames used.
        skipped: (index, reason) of the frames left out.
        rms_px: per-view RMS reprojection error (mirror 0, mirror 1), px.
        stereo_rms_px: RMS reprojection error of the stereo calibration, px.
        left_mirror: the mirror (0 or 1) whose view is the stereo-left camera.
        baseline_mm: |T|, mm.
        rig_fit_mrad: RMS ray angle of the rig fit, mrad (NaN without one).
    """

    used: tuple[int, ...]
    skipped: tuple[tuple[int, str], ...]
    rms_px: tuple[float, float]
    stereo_rms_px: float
    left_mirror: int
    baseline_mm: float
    rig_fit_mrad: float = float("nan")


def default_split(frame_width: int) -> float:
    """The raw column between the mirrors when none is given: the frame's centre."""
    return (frame_width - 1) / 2.0


def view_masks(frame_size: tuple[int, int], split_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) bool masks, in flipped view coordinates, of the pixels each mirror view owns.

    Mirror 0 owns raw columns u < split, which the flip u' = W - 1 - u moves to the right of its view.
    """
    w, h = frame_size
    raw_u = w - 1 - np.arange(w)  # raw column of each view column
    own0 = np.broadcast_to(raw_u < split_px, (h, w))
    return own0, ~own0


def split_views(frame: np.ndarray, split_px: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Flip a raw frame (H, W, 3) uint8 and black out the other mirror's half: (view 0, view 1)."""
    h, w = frame.shape[:2]
    flipped = frame[:, ::-1]
    views = []
    for own in view_masks((w, h), default_split(w) if split_px is None else split_px):
        view = np.zeros_like(flipped)
        view[own] = flipped[own]
        views.append(view)
    return views[0], views[1]


def _fix_corner_order(grey: np.ndarray, corners: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """Reverse the detected corners if they start at the board's far corner (180-degree ambiguity).

    The square diagonally outside corner 0 is black on our boards; outside the last corner it is white
    (cols + rows odd). Compare the two and keep the order whose first corner sits by the darker one.
    """
    cols, _ = pattern
    c = corners.reshape(-1, 2)

    def outside(first: int, along: int, across: int) -> float:
        p = c[first] - 0.5 * (c[along] - c[first]) - 0.5 * (c[across] - c[first])
        x, y = int(round(p[0])), int(round(p[1]))
        if not (0 <= y < grey.shape[0] and 0 <= x < grey.shape[1]):
            return math.nan
        return float(grey[max(0, y - 1):y + 2, max(0, x - 1):x + 2].mean())

    n = len(c)
    first = outside(0, 1, cols)
    last = outside(n - 1, n - 2, n - 1 - cols)
    if math.isfinite(first) and math.isfinite(last) and first > last:
        return corners[::-1].copy()
    return corners


def detect_board(view: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners (cols * rows, 1, 2) float32 of the board in a view, or None."""
    grey = cv2.cvtColor(view, cv2.COLOR_BGR2GRAY) if view.ndim == 3 else view
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    found, corners = cv2.findChessboardCornersSB(grey, pattern, flags=flags)
    if not found:
        return None
    return _fix_corner_order(grey, corners.astype(np.float32).reshape(-1, 1, 2), pattern)


def board_object_points(corners: tuple[int, int], square_mm: float) -> np.ndarray:
    """(cols * rows, 3) float32 board corners in the board frame, OpenCV order (x fastest), mm."""
    cols, rows = corners
    grid = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), axis=-1).reshape(-1, 2)
    return np.concatenate([grid * square_mm, np.zeros((len(grid), 1))], axis=1).astype(np.float32)


def fold_radius(dist: np.ndarray, limit: float = 3.0) -> float:
    """Normalised radius where the distortion's radial map stops increasing (its fold), or ``limit``."""
    r = np.linspace(1e-4, limit, 3000)
    pts = np.stack([r, np.zeros_like(r), np.ones_like(r)], axis=1)
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), dist)
    rd = uv.reshape(-1, 2)[:, 0]
    falling = np.flatnonzero(np.diff(rd) <= 0)
    return float(r[falling[0]]) if falling.size else float(limit)


def _undistorted_radius(points: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    xy = cv2.undistortPoints(points.reshape(-1, 1, 2).astype(np.float64), K, dist).reshape(-1, 2)
    return np.linalg.norm(xy, axis=1)


def _rectified_window(views, masks, R_rects, f: float, valid_radii) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Pick the rectified window from where each view really has data.

    Samples every view's own pixels, maps them into the rectified frame, keeps those inside the
    calibrated radius, and returns P_left, P_right (3, 4 without the baseline term) and (w, h): the
    left view's extent in x and the rows that both views cover.
    """
    boxes = []
    for (K, dist), own, R_rect, radius in zip(views, masks, R_rects, valid_radii):
        v, u = np.nonzero(own[::4, ::4])
        uv = np.stack([u * 4, v * 4], axis=1).astype(np.float64)
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, dist).reshape(-1, 2)
        keep = np.linalg.norm(xy, axis=1) < radius
        rect = cv2.undistortPoints(uv[keep].reshape(-1, 1, 2), K, dist, R=R_rect).reshape(-1, 2)
        boxes.append(np.percentile(rect, [1, 99], axis=0))
    (lx0, ly0), (lx1, ly1) = boxes[0]
    (_, ry0), (_, ry1) = boxes[1]
    y0, y1 = max(ly0, ry0), min(ly1, ry1)
    w = int(math.ceil((lx1 - lx0) * f / 8.0) * 8)  # multiples of 8 suit the matchers and the network
    h = int(math.ceil((y1 - y0) * f / 8.0) * 8)
    P = np.array([[f, 0.0, -lx0 * f, 0.0], [0.0, f, -y0 * f, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return P, (w, h)


def choose_left(R: np.ndarray, T: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """Decide which view is the stereo-left camera from the calibrated baseline.

    Args:
        R, T: extrinsics of view 1 relative to view 0 (X_1 = R X_0 + T), T in mm.

    Returns:
        (index of the left view, R, T) with R, T re-expressed as right relative to left.

    The left camera is the one that sees the other's centre at +x. View 1's centre in view 0's frame is
    -R^T T; if that lies at -x, view 1 is the left one and the extrinsics are inverted.

    Example:
        >>> choose_left(np.eye(3), np.array([-80.0, 0.0, 0.0]))[0]
        0
        >>> left, R, T = choose_left(np.eye(3), np.array([80.0, 0.0, 0.0]))
        >>> left, T.tolist()
        (1, [-80.0, 0.0, 0.0])
    """
    if (-R.T @ T)[0] > 0:
        return 0, R, T
    return 1, R.T, -R.T @ T


def calibrate_frames(frames: list[np.ndarray], options: CalibrationOptions = CalibrationOptions(),
                     names: list[str] | None = None, rig_name: str = "", *, fit_rig: RigSpec | None = None,
                     rig_fit: RigFitOptions = RigFitOptions()) -> tuple[RigCalibration, CalibrationReport]:
    """Calibrate both views and the stereo pair from raw checkerboard frames.

    Args:
        frames: raw camera frames, each (H, W, 3) uint8 BGR, all the same size.
        options: board and model settings.
        names: frame names for messages (default: their indices).
        rig_name: recorded in the calibration.
        fit_rig: the rig's design; given, the physical rig is also fitted to the same corners
            (:func:`~mirrorstereo.calib.rig_fit.fit_rig`) and kept as ``calib.traced`` (the ``traced`` depth
            model).
        rig_fit: settings of that fit.

    Raises:
        CalibrationError: fewer than ``options.min_frames`` frames where both views see the board.
        RigFitError: the rig fit did not converge.
        InputError: frames of different sizes.
    """
    if not frames:
        raise CalibrationError("no frames given")
    names = names or [f"frame {i}" for i in range(len(frames))]
    h, w = frames[0].shape[:2]
    split = default_split(w) if options.split_px is None else options.split_px
    pattern = tuple(options.board_corners)
    used, skipped, image_points = [], [], ([], [])
    for index, frame in enumerate(frames):
        if frame.shape[:2] != (h, w):
            raise InputError(f"{names[index]}: size {frame.shape[1]}x{frame.shape[0]} differs from the "
                             f"first frame's {w}x{h}")
        found = [detect_board(view, pattern) for view in split_views(frame, split)]
        missing = [str(i) for i, c in enumerate(found) if c is None]
        if missing:
            skipped.append((index, f"board not found in the view of mirror {' and '.join(missing)}"))
            continue
        used.append(index)
        image_points[0].append(found[0])
        image_points[1].append(found[1])
    if len(used) < options.min_frames:
        missed = ", ".join(names[i] for i, _ in skipped[:4]) + (", ..." if len(skipped) > 4 else "")
        raise CalibrationError(f"only {len(used)} of {len(frames)} frames show the {pattern[0]}x{pattern[1]} "
                               f"board in both views; need at least {options.min_frames} (not found in: {missed})")

    objp = board_object_points(options.board_corners, options.square_mm)
    object_points = [objp] * len(used)
    flags = MODEL_FLAGS[options.model]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)
    intrinsics, rms = [], []
    for pts in image_points:
        err, K, dist, _, _ = cv2.calibrateCamera(object_points, pts, (w, h), None, None, flags=flags,
                                                 criteria=criteria)
        intrinsics.append((K, dist.reshape(-1)))
        rms.append(float(err))
    (K0, d0), (K1, d1) = intrinsics
    stereo_rms, K0, d0, K1, d1, R, T, _, _ = cv2.stereoCalibrate(
        object_points, image_points[0], image_points[1], K0, d0, K1, d1, (w, h),
        flags=(cv2.CALIB_FIX_INTRINSIC if options.fix_intrinsics else cv2.CALIB_USE_INTRINSIC_GUESS) | flags,
        criteria=criteria)
    if not options.fix_intrinsics:  # the joint refinement moved the intrinsics: keep the refined ones
        intrinsics = [(K0, d0.reshape(-1)), (K1, d1.reshape(-1))]
    left_mirror, R, T = choose_left(R, T.reshape(3))
    order = (left_mirror, 1 - left_mirror)
    masks = view_masks((w, h), split)

    valid_radii = []
    for m in order:
        K, dist = intrinsics[m]
        seen = np.concatenate([p.reshape(-1, 2) for p in image_points[m]])
        covered = float(np.max(_undistorted_radius(seen, K, dist)))
        valid_radii.append(min(1.15 * covered, 0.98 * fold_radius(dist)))

    Kl, dl = intrinsics[order[0]]
    Kr, dr = intrinsics[order[1]]
    R1, R2, _, _, _, _, _ = cv2.stereoRectify(Kl, dl, Kr, dr, (w, h), R, T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY,
                                              alpha=0)
    f = options.rectified_scale * float(np.mean([Kl[0, 0], Kl[1, 1], Kr[0, 0], Kr[1, 1]]))
    P, rect_size = _rectified_window([(Kl, dl), (Kr, dr)], [masks[order[0]], masks[order[1]]], [R1, R2],
                                     f, valid_radii)
    baseline = float(np.linalg.norm(T))
    # Shift the right window so that matched disparities start near 0 at the farthest depth of interest:
    # the left window's first columns then find their match, and the search range shrinks.
    offset = float(max(0, math.floor(f * baseline / options.max_depth_mm)))
    P1 = P.copy()
    P2 = P.copy()
    P2[0, 2] += offset
    P2[0, 3] = -f * baseline  # the rectified right camera sits at +baseline along x
    cx, cy = P[0, 2], P[1, 2]
    # (u, v, d, 1) -> (u - cx, v - cy, f, (d + offset) / B): Z = f B / (d + offset)
    Q = np.array([[1.0, 0, 0, -cx], [0, 1.0, 0, -cy], [0, 0, 0, f], [0, 0, 1.0 / baseline, offset / baseline]])
    left = ViewCalibration(order[0], Kl, dl, R1, P1, rms[order[0]], valid_radii[0])
    right = ViewCalibration(order[1], Kr, dr, R2, P2, rms[order[1]], valid_radii[1])
    calib = RigCalibration(frame_size=(w, h), rectified_size=rect_size, left=left, right=right, R=R, T=T, Q=Q,
                           rig=rig_name, split_px=split)
    fit_mrad = float("nan")
    if fit_rig is not None:
        traced = traced_rig(calib, fit_rig, image_points, objp, rig_fit)
        calib = dataclasses.replace(calib, traced=traced)
        fit_mrad = traced.rms_mrad
    report = CalibrationReport(used=tuple(used), skipped=tuple(skipped), rms_px=(rms[0], rms[1]),
                               stereo_rms_px=float(stereo_rms), left_mirror=left_mirror, baseline_mm=baseline,
                               rig_fit_mrad=fit_mrad)
    return calib, report


def traced_rig(calib: RigCalibration, design: RigSpec, image_points: tuple[list[np.ndarray], list[np.ndarray]],
               object_points: np.ndarray, options: RigFitOptions = RigFitOptions()) -> TracedRig:
    """Fit the physical rig to the corners the views' calibration used, and place it in the left view's frame.

    Args:
        calib: the views' calibration of the same frames.
        design: the rig's design (the fit's start).
        image_points: per mirror (0, 1), each frame's (N, 1, 2) corners in that mirror's view (flipped) pixels.
        object_points: (N, 3) board corners, board frame, mm.

    The world -> left transform is one rigid fit of the fitted boards' corners (world) onto the same boards
    posed in the left view by its own intrinsics (solvePnP), so that traced points land in the frame every
    other stage works in.
    """
    w = calib.frame_size[0]
    pixels = np.stack([np.stack([p.reshape(-1, 2) for p in per_mirror]) for per_mirror in image_points])
    pixels[..., 0] = w - 1 - pixels[..., 0]  # view (flipped) -> raw columns
    # a second start: the boards as the left view's own calibration poses them, carried into the world by the
    # design's paraxial virtual camera of that mirror (it converges from some designs where triangulating with
    # the design's rays stalls, and the other way round)
    camera = virtual_cameras(design)[calib.left.mirror]
    posed = [left @ camera.R + camera.centre_mm for left in
             _posed_corners(calib.left, image_points[calib.left.mirror], object_points)]
    starts = (np.stack(posed),) if len(posed) == pixels.shape[1] else ()
    fit = fit_rig(design, pixels, object_points, corner_noise_mrad(calib), options, board_starts=starts)
    world = fit.world_corners(np.asarray(object_points, np.float64))
    R, t = view_pose(calib.left, image_points[calib.left.mirror], list(world), object_points)
    return TracedRig(fit.rig, R, t, fit.rms_mrad)


def corner_noise_mrad(calib: RigCalibration) -> float:
    """The corners' noise as a ray angle, mrad: the views' RMS reprojection error over their focal lengths."""
    return 1e3 * float(np.mean([view.rms_px / view.K[0, 0] for view in calib.views()]))


def _posed_corners(view: ViewCalibration, image_points: list[np.ndarray], object_points: np.ndarray
                   ) -> list[np.ndarray]:
    """Each board's (N, 3) corners in ``view``'s camera frame, mm, posed by solvePnP with its intrinsics (boards
    that cannot be posed are left out)."""
    out = []
    for corners in image_points:
        ok, rvec, tvec = cv2.solvePnP(object_points, corners, view.K, view.dist)
        if ok:
            R, _ = cv2.Rodrigues(rvec)
            out.append(object_points @ R.T + tvec.reshape(1, 3))
    return out


def view_pose(view: ViewCalibration, image_points: list[np.ndarray], world_corners: list[np.ndarray],
              object_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with X_view = R X_world + t, mm: each board posed in ``view`` by its own intrinsics (solvePnP on
    its (N, 1, 2) corners), then one rigid fit of the boards' (N, 3) world corners onto those poses.

    Raises:
        CalibrationError: no board could be posed.
    """
    source, target = [], []
    for corners, world in zip(image_points, world_corners):
        posed = _posed_corners(view, [corners], object_points)
        if posed:
            target += posed
            source.append(world)
    if not source:
        raise CalibrationError("no board could be posed in the view")
    return kabsch(np.concatenate(source), np.concatenate(target))


def reprojection_rms(view: ViewCalibration, object_points: np.ndarray, image_points: list[np.ndarray]) -> float:
    """Held-out check: RMS px of each board's corners after solvePnP with the calibrated intrinsics."""
    errors = []
    for pts in image_points:
        ok, rvec, tvec = cv2.solvePnP(object_points, pts, view.K, view.dist)
        if not ok:
            continue
        ok, rvec, tvec = cv2.solvePnP(object_points, pts, view.K, view.dist, rvec, tvec, True,
                                      cv2.SOLVEPNP_ITERATIVE)
        proj, _ = cv2.projectPoints(object_points, rvec, tvec, view.K, view.dist)
        errors.append(np.sum((proj.reshape(-1, 2) - pts.reshape(-1, 2)) ** 2, axis=1))
    if not errors:
        raise CalibrationError("no held-out board could be posed")
    return float(np.sqrt(np.mean(np.concatenate(errors))))
