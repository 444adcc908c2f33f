"""A synthetic but realistic two-view mirror-rig calibration, built with OpenCV only (no simulator).

The two views are deliberately asymmetric so that a swapped axis or convention shows: W != H, cx != cy,
fx != fy by about 3 %, different distortion models per view (rational 8 on the left, thin-prism 12 on the
right), a 24 degree relative rotation and a 100 mm baseline (T along -x). alpha=0.3 keeps part of the
out-of-frame region, so 5-20 % of each rectified view is invalid and the mask matters.
Rectification comes from cv2.stereoRectify, exactly as the calib stage produces it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration

# K of each view at the 400 x 300 reference frame, in flipped full-frame pixels
K_LEFT = np.array([[360.0, 0.0, 187.0], [0.0, 372.0, 139.0], [0.0, 0.0, 1.0]])
K_RIGHT = np.array([[352.0, 0.0, 214.0], [0.0, 366.0, 158.0], [0.0, 0.0, 1.0]])
DIST_LEFT = np.array([-0.28, 0.09, 0.0012, -0.0009, -0.012, 0.03, -0.01, 0.004])  # rational
DIST_RIGHT = np.array([-0.24, 0.07, -0.0008, 0.0011, -0.008, 0.0, 0.0, 0.0,
                       0.002, -0.001, 0.0015, -0.0005])  # thin prism
ROTATION = np.array([0.02, -0.42, 0.015])  # left -> right, axis-angle rad (24 degrees)
T_MM = np.array([-100.0, 1.5, 2.5])  # X_right = R X_left + T: the right camera lies along +x


def make_calibration(frame_size: tuple[int, int] = (400, 300), rectified_size: tuple[int, int] = (360, 280),
                     dist_left: np.ndarray = DIST_LEFT, dist_right: np.ndarray = DIST_RIGHT,
                     valid_radius: float = math.inf) -> RigCalibration:
    """The example rig at ``frame_size`` (intrinsics scale with the width), rectified to ``rectified_size``."""
    scale = frame_size[0] / 400.0
    K_left, K_right = (np.diag([scale, scale, 1.0]) @ K for K in (K_LEFT, K_RIGHT))
    R = cv2.Rodrigues(ROTATION)[0]
    T = T_MM
    # OpenCV 5's stereoRectify wants T as a (3, 1) column
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K_left, dist_left, K_right, dist_right, tuple(frame_size), R,
                                                T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.3,
                                                newImageSize=tuple(rectified_size))
    # after the flip, the +x mirror's view is the stereo-left camera (see DESIGN.md)
    left = ViewCalibration(mirror=1, K=K_left, dist=dist_left, R_rect=R1, P_rect=P1, valid_radius=valid_radius)
    right = ViewCalibration(mirror=0, K=K_right, dist=dist_right, R_rect=R2, P_rect=P2, valid_radius=valid_radius)
    return RigCalibration(frame_size=frame_size, rectified_size=rectified_size, left=left, right=right,
                          R=R, T=T, Q=Q, rig="example")


def smooth_frame(frame_size: tuple[int, int], seed: int = 0) -> np.ndarray:
    """(H, W, 3) float32 BGR in [0, 1]: a band-limited texture (bilinear parity is then not dominated by edges)."""
    w, h = frame_size
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    out = np.zeros((h, w, 3))
    for c in range(3):
        for _ in range(6):
            fu, fv = rng.uniform(-0.15, 0.15, 2)
            out[..., c] += np.cos(fu * u + fv * v + rng.uniform(0, 2 * np.pi))
    return ((out - out.min()) / (out.max() - out.min())).astype(np.float32)
