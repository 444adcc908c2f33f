"""The sampling grid against OpenCV's own maps and projections, and the pixel-centre convention."""

import math

import cv2
import numpy as np
import pytest
import torch
from kornia.geometry.transform import remap
from tests.rectify.example_rig import DIST_LEFT, make_calibration

from mirrorstereo.check import InputError, ShapeError
from mirrorstereo.rectify import (
    pixel_grid,
    rectification_grid,
    rectification_valid,
    rectified_to_raw,
    rectify_grid,
    sample_view,
    view_tensors,
)
from mirrorstereo.rig.calibration import ViewCalibration

# OpenCV evaluates the same forward model in double and stores float32 maps: 0.05 px is the brief's bound,
# measured agreement is ~2e-5 px (float32 rounding of coordinates up to ~400 px)
OPENCV_TOL_PX = 0.05


def opencv_maps(view, size):
    """cv2.initUndistortRectifyMap in flipped-view pixels."""
    return cv2.initUndistortRectifyMap(view.K, view.dist, view.R_rect, view.P_rect[:, :3], size, cv2.CV_32FC1)


@pytest.mark.parametrize("side", ["left", "right"])
def test_grid_matches_opencv_maps(calib, side):
    view = getattr(calib, side)
    width = calib.frame_size[0]
    grid = rectification_grid(view, calib.frame_size, calib.rectified_size)[0].numpy()
    valid = rectification_valid(view, calib.frame_size, calib.rectified_size)[0, 0].numpy()
    map_x, map_y = opencv_maps(view, calib.rectified_size)
    assert grid.shape == (calib.rectified_size[1], calib.rectified_size[0], 2)
    assert 0.5 < valid.mean() < 0.99  # the comparison covers a real, partly invalid view
    # the raw frame is the view flipped about the whole frame's centre
    error = np.hypot(grid[..., 0] - (width - 1 - map_x), grid[..., 1] - map_y)[valid]
    assert error.max() < OPENCV_TOL_PX
    unflipped = rectification_grid(view, calib.frame_size, calib.rectified_size, flip=False)[0].numpy()
    assert np.abs(unflipped[..., 0] - map_x)[valid].max() < OPENCV_TOL_PX


@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_every_distortion_model_matches_opencv(n):
    # extra terms small, as a calibration gives them; tilt (14) in radians
    extra = [0.0008, -0.0011, 0.0004, 0.02, -0.01, 0.004, 0.002, -0.001, 0.0015, -0.0005, 0.01, -0.008]
    dist = np.array([-0.25, 0.08, *extra[: n - 2]])[:n]
    calib = make_calibration(frame_size=(200, 150), rectified_size=(90, 70), dist_left=dist)
    view = calib.left
    grid = rectification_grid(view, calib.frame_size, calib.rectified_size, flip=False)[0].numpy()
    valid = rectification_valid(view, calib.frame_size, calib.rectified_size, flip=False)[0, 0].numpy()
    map_x, map_y = opencv_maps(view, calib.rectified_size)
    assert np.hypot(grid[..., 0] - map_x, grid[..., 1] - map_y)[valid].max() < OPENCV_TOL_PX


def test_projected_points_land_on_one_row_and_map_back(calib):
    # 3D points in the working volume (left camera frame, mm), imaged through both views by OpenCV
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-150, 150, 200), rng.uniform(-100, 100, 200),
                              rng.uniform(300, 800, 200)])
    width, height = calib.frame_size
    # the rectified position is a closed form (pinhole after R_rect): no undistortion needed
    left_cam, right_cam = points, points @ calib.R.T + calib.T
    rect = {}
    raw = {}
    for side, cam in (("left", left_cam), ("right", right_cam)):
        view = getattr(calib, side)
        h = (cam @ view.R_rect.T) @ view.P_rect[:, :3].T
        rect[side] = h[:, :2] / h[:, 2:]
        rvec, tvec = (np.zeros(3), np.zeros(3)) if side == "left" else (cv2.Rodrigues(calib.R)[0], calib.T)
        projected = cv2.projectPoints(points, rvec, tvec, view.K, view.dist)[0][:, 0]
        raw[side] = np.column_stack([width - 1 - projected[:, 0], projected[:, 1]])
    # rectification puts each point on the same row in both views (a property of the calibration)
    np.testing.assert_allclose(rect["left"][:, 1], rect["right"][:, 1], atol=1e-6)
    for side in ("left", "right"):
        K, dist, R_rect, P_rect = view_tensors(getattr(calib, side))
        source, _, in_front = rectified_to_raw(torch.from_numpy(rect[side]), K, dist, R_rect, P_rect, width)
        assert bool(in_front.all())
        inside = (raw[side][:, 0] > 0) & (raw[side][:, 0] < width - 1) & (raw[side][:, 1] > 0) & \
                 (raw[side][:, 1] < height - 1)
        assert inside.sum() > 50
        # same forward model as cv2.projectPoints, evaluated in double
        np.testing.assert_allclose(source.numpy()[inside], raw[side][inside], atol=1e-6)


def test_identity_grid_returns_the_image_exactly():
    # W != H pins the (u, v) order. grid_sample normalises and un-normalises each coordinate, which moves it
    # by about one ulp: "exactly" is to that rounding (~1e-7 in float32); a half-pixel convention slip
    # (kornia's remap at its default align_corners) errs by ~0.1 on this random image
    for dtype, tol in ((torch.float32, 1e-6), (torch.float64, 1e-12)):
        frame = torch.rand(2, 3, 7, 11, dtype=dtype)
        grid = pixel_grid((11, 7), dtype)
        assert (sample_view(frame, grid) - frame).abs().max() < tol
        slipped = remap(frame, grid[..., 0], grid[..., 1])  # align_corners=None -> False
        assert (slipped - frame).abs().max() > 0.05


def test_sampling_is_bilinear_between_pixel_centres_and_zero_outside():
    frame = torch.arange(1.0, 13.0).reshape(1, 1, 3, 4)  # value 4 v + u + 1
    grid = torch.tensor([[[[1.5, 1.0], [2.0, 0.25], [-0.5, 0.0], [3.0, 2.0], [4.5, 1.0]]]])
    out = sample_view(frame, grid)[0, 0, 0]
    # half way between pixels averages them; half a pixel outside blends with the zero border
    torch.testing.assert_close(out, torch.tensor([6.5, 4.0, 0.5, 12.0, 0.0]))


def test_zero_distortion_identity_rectification_is_the_flip():
    K = np.array([[50.0, 0, 20.5], [0, 52, 11.0], [0, 0, 1]])
    view = ViewCalibration(0, K, np.zeros(5), np.eye(3), np.hstack([K, np.zeros((3, 1))]))
    grid = rectification_grid(view, (33, 25), (33, 25))[0]
    expected = pixel_grid((33, 25))[0]
    torch.testing.assert_close(grid[..., 0], 32 - expected[..., 0])
    torch.testing.assert_close(grid[..., 1], expected[..., 1])


def test_valid_mask_follows_radius_depth_and_frame(calib):
    view = calib.left
    radius = 0.45
    limited = ViewCalibration(view.mirror, view.K, view.dist, view.R_rect, view.P_rect, valid_radius=radius)
    grid = rectification_grid(limited, calib.frame_size, calib.rectified_size)[0].numpy()
    valid = rectification_valid(limited, calib.frame_size, calib.rectified_size)[0, 0].numpy()
    # independent evaluation of the undistorted radius of every rectified pixel's ray
    w, h = calib.rectified_size
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(view.P_rect[:, :3]).T
    cam = rays @ view.R_rect
    r = np.hypot(cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]).reshape(h, w)
    W, H = calib.frame_size
    inside = (grid[..., 0] >= 0) & (grid[..., 0] <= W - 1) & (grid[..., 1] >= 0) & (grid[..., 1] <= H - 1)
    np.testing.assert_array_equal(valid, inside & (r < radius) & (cam[:, 2].reshape(h, w) > 0))
    assert 0.1 < valid.mean() < rectification_valid(view, calib.frame_size, calib.rectified_size).float().mean()


def test_rays_behind_the_camera_are_flagged_and_stay_finite():
    K = torch.tensor([[50.0, 0, 20], [0, 50, 15], [0, 0, 1]], dtype=torch.float64)
    dist = torch.tensor(DIST_LEFT, requires_grad=True)
    # rectified frame turned 80 degrees: its rays span about 58..102 degrees off the camera axis
    turn = torch.tensor(cv2.Rodrigues(np.array([0.0, math.radians(80), 0.0]))[0])
    points = pixel_grid((40, 30))
    source, _, in_front = rectified_to_raw(points, K, dist, turn, K, 40)
    depth = (torch.cat([points, torch.ones_like(points[..., :1])], -1) @ torch.linalg.inv(K).T @ turn)[..., 2]
    assert torch.equal(in_front, depth > 0) and 0 < in_front.float().mean() < 1
    source.sum().backward()
    assert torch.isfinite(source).all() and torch.isfinite(dist.grad).all()
    # 60+ degrees off-axis the k1..k3 polynomial has folded back: some rays land in the frame as ghosts,
    # which only the valid radius removes
    _, ghosts = rectify_grid(K, dist, turn, K, (40, 30), (40, 30))
    _, valid = rectify_grid(K, dist, turn, K, (40, 30), (40, 30), valid_radius=1.0)
    assert ghosts.any() and not valid.any()


def test_bad_inputs_raise_typed_errors(calib):
    K, dist, R_rect, P_rect = view_tensors(calib.left)
    with pytest.raises(InputError, match="dist: expected shape"):
        rectify_grid(K, dist[:6], R_rect, P_rect, calib.frame_size, calib.rectified_size)
    with pytest.raises(ShapeError, match="K: expected shape"):
        rectify_grid(K[:2], dist, R_rect, P_rect, calib.frame_size, calib.rectified_size)
    with pytest.raises(ShapeError, match="points"):
        rectified_to_raw(torch.zeros(4, 3, dtype=torch.float64), K, dist, R_rect, P_rect)
    with pytest.raises(ShapeError, match="frame"):
        sample_view(torch.zeros(3, 4, 5), pixel_grid((5, 4)))
