"""Rectification of real (rendered) rig frames with a calibration made by the calibrate stage."""

import cv2
import numpy as np
import pytest
import torch

from mirrorstereo.calib.calibrate import detect_board
from mirrorstereo.rectify import Rectifier, rectification_grid, rectification_maps, rectification_valid
from mirrorstereo.runtime.remap import RemapRectifier
from mirrorstereo.sim.board import BoardSpec
from tests.conftest import calibrated

BOARD = BoardSpec()


def test_grid_matches_opencv_for_a_calibrated_convex_rig():
    _, calib, _, _, _ = calibrated("default")
    for view in calib.views():
        grid = rectification_grid(view, calib.frame_size, calib.rectified_size, flip=False)[0].numpy()
        valid = rectification_valid(view, calib.frame_size, calib.rectified_size, flip=False,
                                    raw_columns=calib.raw_columns(view))[0, 0].numpy()
        map_x, map_y = cv2.initUndistortRectifyMap(view.K, view.dist, view.R_rect, view.P_rect,
                                                   calib.rectified_size, cv2.CV_32FC1)
        diff = np.hypot(grid[..., 0] - map_x, grid[..., 1] - map_y)[valid]
        assert valid.mean() > 0.5 and diff.max() < 0.05  # the bound, px


@pytest.mark.parametrize("name", ["default", "planar"])
def test_boards_in_rectified_views_share_rows(name):
    _, calib, _, _, held = calibrated(name)
    remap = RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)
    rows = []
    for frame, _ in held:
        left, right = remap(frame.image)
        found = [detect_board(view, BOARD.corners) for view in (left, right)]
        if all(c is not None for c in found):
            rows.append(np.abs(found[0][:, 0, 1] - found[1][:, 0, 1]))
    # a held-out board near the left edge of the left view has no room in the right window and is not
    # found there; the check needs a few whole boards
    assert len(rows) >= 3
    assert np.median(np.concatenate(rows)) <= 0.3  # the bound, px


def test_torch_and_remap_paths_agree_on_a_rendered_frame():
    _, calib, _, _, held = calibrated("default")
    frame = held[0][0].image
    remap = RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)
    left_cv, right_cv = remap(frame.astype(np.float32) / 255.0)
    tensor = torch.from_numpy(frame.astype(np.float32) / 255.0).permute(2, 0, 1)[None]
    with torch.no_grad():
        left_t, right_t = Rectifier(calib)(tensor)
    for ours, theirs in ((left_cv, left_t), (right_cv, right_t)):
        theirs = theirs[0].permute(1, 2, 0).numpy()
        assert np.abs(ours - theirs)[2:-2, 2:-2].max() < 1e-3  # intensity in [0, 1]
