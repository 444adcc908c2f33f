"""Calibration board poses: inside both views, stratified over the depths asked for."""

import numpy as np
import pytest

from mirrorstereo.sim.board import BoardSpec, board_world_corners, random_board_poses
from mirrorstereo.sim.raytrace import scene_frame
from tests.conftest import shipped_rig


@pytest.mark.parametrize("depth_range_mm", [None, (300.0, 1000.0)])
def test_board_poses_span_the_depth_range(depth_range_mm):
    rig = shipped_rig("default")
    board = BoardSpec()
    poses = random_board_poses(rig, board, 10, seed=3, depth_range_mm=depth_range_mm)
    near, far = depth_range_mm or rig.working_range_mm
    # the board's centre: its origin (first corner) plus the rotated half extent; z is along the scene axis
    origin, frame_R = scene_frame(rig)
    depths = np.array([((board_world_corners(rig, p) - origin) @ frame_R).mean(axis=0)[2] for p in poses])
    # one board per stratum of (far - near) / 10: sorted, each lies in its own tenth of the range
    edges = near + (far - near) * np.arange(11) / 10
    assert np.all((np.sort(depths) >= edges[:-1] - 1e-6) & (np.sort(depths) <= edges[1:] + 1e-6)), depths
    assert random_board_poses(rig, board, 10, seed=3, depth_range_mm=depth_range_mm) == poses  # seeded
