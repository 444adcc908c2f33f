"""Calibration acceptance on rendered boards (training and held-out poses from different seeds)."""

import cv2
import numpy as np
import pytest

from mirrorstereo.calib import CalibrationOptions, calibrate_frames
from mirrorstereo.calib.accuracy import (
    depth_error_by_distance,
    depth_error_by_field,
    detect_pairs,
    heldout_reprojection,
    left_camera_pose,
    rectified_row_error,
    rectify_points,
)
from mirrorstereo.calib.calibrate import CalibrationError, detect_board, split_views
from mirrorstereo.check import InputError
from mirrorstereo.rig.virtual import baseline_mm
from mirrorstereo.sim.board import BoardSpec
from tests.conftest import calibrated

BOARD = BoardSpec()


def images(pairs):
    return [frame.image for frame, _ in pairs]


@pytest.mark.parametrize("name, bound_px", [("default", 0.3), ("wide", 0.5), ("planar", 0.3)])
def test_heldout_reprojection_error(name, bound_px):
    _, calib, report, _, held = calibrated(name)
    # the pose sampler checks visibility with the paraxial views, so a board near the edge of a strongly
    # convex view may be cut off and skipped (named in the report); the acceptance is the held-out error
    assert len(report.used) >= 18 and all(reason for _, reason in report.skipped)
    left, right = heldout_reprojection(calib, images(held), BOARD.corners, BOARD.square_mm)
    assert left <= bound_px and right <= bound_px, (left, right)


def test_planar_baseline_matches_the_reflected_cameras():
    rig, calib, _, _, _ = calibrated("planar")
    truth = baseline_mm(rig)  # exact for planar mirrors: distance of the two reflected camera centres
    assert abs(calib.baseline_mm - truth) / truth < 0.01


@pytest.mark.parametrize("name", ["default", "wide", "planar"])
def test_left_view_is_chosen_from_the_baseline(name):
    _, calib, report, _, held = calibrated(name)
    # on these rigs the +x mirror's flipped view is the left camera (DESIGN.md), and the right camera sits
    # at +x in the left camera's frame
    assert calib.left.mirror == report.left_mirror == 1 and calib.right.mirror == 0
    assert (-calib.R.T @ calib.T)[0] > 0
    # with that choice every board corner has a positive disparity after rectification
    for _, left, right in detect_pairs(calib, images(held), BOARD.corners):
        matched = rectify_points(calib.left, left)[:, 0] - rectify_points(calib.right, right)[:, 0]
        assert np.all(matched + calib.disparity_offset_px > 0)
        assert np.all(matched > 0)  # boards lie nearer than max_depth_mm, so even the matched value is


@pytest.mark.parametrize("name, bound_px", [("default", 0.3), ("wide", 0.3), ("planar", 0.3)])
def test_rectified_corners_share_rows(name, bound_px):
    _, calib, _, _, held = calibrated(name)
    rows = rectified_row_error(calib, images(held), BOARD.corners)
    assert rows.size > 100 and np.median(rows) <= bound_px


def test_depth_error_of_board_planes_is_small_across_the_field():
    _, calib, _, train, held = calibrated("default")
    pose = left_camera_pose(calib, images(train), [c for _, c in train], BOARD.corners, BOARD.square_mm)
    field = depth_error_by_field(calib, pose, images(held), [c for _, c in held], BOARD.corners)
    # a large-radius convex mirror is nearly a single-viewpoint camera: sub-percent depth error everywhere
    assert np.all(field.median_rel_error_pct < 1.0), field
    # by depth: equal-count bands, near to far, each holding its corners' signed error within its spread
    bands = depth_error_by_distance(calib, pose, images(held), [c for _, c in held], BOARD.corners)
    assert len(bands) == 3 and all(a[1] <= b[0] for a, b in zip(bands, bands[1:]))
    for near, far, median, p10, p90 in bands:
        assert near < far and p10 <= median <= p90 and abs(median) < 1.0


def test_corner_order_is_fixed_by_the_black_origin_square():
    _, calib, _, _, held = calibrated("default")
    frame = held[0][0].image
    view = split_views(frame, calib.split_px)[calib.left.mirror]
    corners = detect_board(view, BOARD.corners)
    rotated = detect_board(np.ascontiguousarray(view[::-1, ::-1]), BOARD.corners)
    h, w = view.shape[:2]
    # rotating the image by 180 degrees moves every corner to (w-1-x, h-1-y) and keeps the board's origin
    # (sub-pixel refinement is not exactly rotation-equivariant: a tenth of a pixel)
    np.testing.assert_allclose(rotated.reshape(-1, 2), [w - 1, h - 1] - corners.reshape(-1, 2), atol=0.2)


def test_too_few_frames_and_missing_boards_are_clear_errors():
    _, _, _, train, _ = calibrated("planar")
    blank = np.zeros_like(train[0][0].image)
    with pytest.raises(CalibrationError, match=r"only 2 of 3 frames show the 9x6 board in both views"):
        calibrate_frames([train[0][0].image, train[1][0].image, blank])
    with pytest.raises(InputError, match="frame 1: size 320x240 differs"):
        calibrate_frames([train[0][0].image, cv2.resize(train[1][0].image, (320, 240))])


def test_skipped_frames_are_named():
    _, _, _, train, _ = calibrated("planar")
    frames = images(train[:8]) + [np.zeros_like(train[0][0].image)]
    _, report = calibrate_frames(frames, CalibrationOptions(min_frames=6))
    assert report.skipped == ((8, "board not found in the view of mirror 0 and 1"),)
