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
def _boards(name: str, train: int, held_out: int):
    from mirrorstereo.sim.board import BoardSpec, render_boards

    rig = shipped_rig(name)
    return render_boards(rig, BoardSpec(), train, seed=1), render_boards(rig, BoardSpec(), held_out, seed=1001)


@functools.lru_cache(maxsize=None)
def calibrated(name: str, train: int = 20, held_out: int = 6, fit_rig: bool = False):
    """(rig, calibration, report, training and held-out (frame, world corners) lists), once per session.

    Training and held-out boards come from different seeds, so the checks never see a training pose.
    ``fit_rig``: also fit the physical rig (``calib.traced``), from a design off the rig by the tolerances
    (:func:`~mirrorstereo.calib.simulated.as_designed`, seed 1), as the demo's calibration does.
    """
    from mirrorstereo.calib import CalibrationOptions, calibrate_frames
    from mirrorstereo.calib.simulated import as_designed
    from mirrorstereo.sim.board import BoardSpec

    rig = shipped_rig(name)
    board = BoardSpec()
    frames, held = _boards(name, train, held_out)
    options = CalibrationOptions(board_corners=board.corners, square_mm=board.square_mm, model=MODEL[name])
    calib, report = calibrate_frames([f.image for f, _ in frames], options, rig_name=name,
                                     fit_rig=as_designed(rig, seed=1) if fit_rig else None)
    return rig, calib, report, frames, held


@pytest.fixture(params=RIGS)
def rig_name(request):
    return request.param


@functools.lru_cache(maxsize=None)
def calibrated_chain(name: str, fit_rig: bool = False):
    """(rig, calib, left pose, rectification maps, RemapRectifier) of a calibrated shipped rig, once.

    The pose (X_left = R X_world + t) comes from the training boards' true corners and serves only to
    carry the simulator's truth into the left camera frame.
    """
    from mirrorstereo.calib.accuracy import left_camera_pose
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.runtime.remap import RemapRectifier
    from mirrorstereo.sim.board import BoardSpec

    rig, calib, _, train, _ = calibrated(name, fit_rig=fit_rig)
    board = BoardSpec()
    pose = left_camera_pose(calib, [f.image for f, _ in train], [c for _, c in train], board.corners,
                            board.square_mm)
    maps = rectification_maps(calib)
    return rig, calib, pose, maps, RemapRectifier(*maps, frame_size=calib.frame_size)
