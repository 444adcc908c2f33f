"""Shared fixtures: shipped rigs, and calibrations made once per test session from rendered boards."""

from __future__ import annotations

import functools

import pytest

from mirrorstereo.config import resolve_config
from mirrorstereo.rig.spec import load_rig

RIGS = ("default", "planar", "wide")


@functools.lru_cache(maxsize=None)
def shipped_rig(name: str):
    return load_rig(resolve_config(name, "rig"))


# The distortion model each rig calibrates best with (measured: see the foundation issue's note).
MODEL = {"default": "standard", "planar": "standard", "wide": "thin_prism"}


@functools.lru_cache(maxsize=None)
def calibrated(name: str, train: int = 20, held_out: int = 6):
    """(rig, calibration, report, training and held-out (frame, world corners) lists), once per session.

    Training and held-out boards come from different seeds, so the checks never see a training pose.
    """
    from mirrorstereo.calib import CalibrationOptions, calibrate_frames
    from mirrorstereo.sim.board import BoardSpec, render_boards

    rig = shipped_rig(name)
    board = BoardSpec()
    frames = render_boards(rig, board, train, seed=1)
    options = CalibrationOptions(board_corners=board.corners, square_mm=board.square_mm, model=MODEL[name])
    calib, report = calibrate_frames([f.image for f, _ in frames], options, rig_name=name)
    held = render_boards(rig, board, held_out, seed=1001)
    return rig, calib, report, frames, held


@pytest.fixture(params=RIGS)
def rig_name(request):
    return request.param


@functools.lru_cache(maxsize=None)
def calibrated_chain(name: str):
    """(rig, calib, left pose, rectification maps, RemapRectifier) of a calibrated shipped rig, once.

    The pose (X_left = R X_world + t) comes from the training boards' true corners and serves only to
    carry the simulator's truth into the left camera frame.
    """
    from mirrorstereo.calib.accuracy import left_camera_pose
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.runtime.remap import RemapRectifier
    from mirrorstereo.sim.board import BoardSpec

    rig, calib, _, train, _ = calibrated(name)
    board = BoardSpec()
    pose = left_camera_pose(calib, [f.image for f, _ in train], [c for _, c in train], board.corners,
                            board.square_mm)
    maps = rectification_maps(calib)
    return rig, calib, pose, maps, RemapRectifier(*maps, frame_size=calib.frame_size)
