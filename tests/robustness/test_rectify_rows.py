"""Property (hypothesis): for random valid rigs around configs/rig/default.yaml, rectification puts the two
views of every scene point on one row.

Each rig's views are its paraxial virtual cameras (closed form, no calibration per example); the pair is
rectified as the calibrate stage does it (:func:`choose_left`, then ``cv2.stereoRectify``), and the
project's own grid (:func:`rectified_to_raw`) must send each rectified pixel back to where the raw frame
shows the point."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mirrorstereo.calib.calibrate import choose_left
from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.rectify.grid import rectified_to_raw
from mirrorstereo.rig.optics import project_points
from mirrorstereo.rig.spec import MirrorSpec, load_rig
from mirrorstereo.rig.virtual import virtual_cameras

BASE = load_rig(CONFIG_ROOT / "rig" / "default.yaml")
finite = dict(allow_nan=False, allow_infinity=False)


def _rig(radius_mm: float, yaw_deg: float, pitch_deg: float):
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    mirrors = tuple(MirrorSpec(m.name, m.vertex_mm, (-side * math.cos(pitch) * math.sin(yaw), -math.sin(pitch),
                                                     -math.cos(pitch) * math.cos(yaw)), radius_mm, m.aperture_mm)
                    for side, m in zip((-1, 1), BASE.mirrors))
    return replace(BASE, mirrors=mirrors)


@settings(max_examples=25, deadline=None)
@given(radius=st.one_of(st.just(math.inf), st.floats(400.0, 5000.0, **finite)),
       yaw=st.floats(10.0, 18.0, **finite), pitch=st.floats(35.0, 45.0, **finite),
       seed=st.integers(0, 2**16))
def test_corresponding_points_share_a_rectified_row(radius, yaw, pitch, seed):
    rig = _rig(radius, yaw, pitch)
    cams = virtual_cameras(rig)
    R01 = cams[1].R @ cams[0].R.T  # X_1 = R01 X_0 + T01
    left, R, T = choose_left(R01, cams[1].T - R01 @ cams[0].T)
    lcam, rcam = cams[left], cams[1 - left]
    k1, k2, k3 = rig.camera.distortion
    dist = np.array([k1, k2, 0.0, 0.0, k3])
    w, h = rig.camera.resolution
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(lcam.K, dist, rcam.K, dist, (w, h), R, T.reshape(3, 1),
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)

    # points 400-900 mm in front of the left view, inside its central field, in front of the right one
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.3, 0.3, (32, 2))
    X_left = np.concatenate([xy, np.ones((32, 1))], axis=1) * rng.uniform(400.0, 900.0, (32, 1))
    X_right = X_left @ R.T + T
    X_right = X_right[X_right[:, 2] > 100.0]
    X_left = (X_right - T) @ R

    def rectified(P, R_rect, X):
        p = X @ (P[:, :3] @ R_rect).T
        return p[:, :2] / p[:, 2:]

    left_px, right_px = rectified(P1, R1, X_left), rectified(P2, R2, X_right)
    np.testing.assert_allclose(left_px[:, 1], right_px[:, 1], atol=1e-6)  # one row per point

    for cam_K, R_rect, P, X, px in ((lcam.K, R1, P1, X_left, left_px), (rcam.K, R2, P2, X_right, right_px)):
        raw = project_points(X, cam_K, rig.camera.distortion)
        raw[:, 0] = (w - 1) - raw[:, 0]  # the view is the raw frame flipped about its centre
        t = lambda a: torch.as_tensor(np.asarray(a, np.float64))
        source, _, in_front = rectified_to_raw(t(px), t(cam_K), t(dist), t(R_rect), t(P), frame_width=w)
        assert bool(in_front.all())
        # float64 throughout: 1e-6 px is rounding; a swapped axis or a missing flip is off by tens of px
        np.testing.assert_allclose(source.numpy(), raw, atol=1e-6)
