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


@functools.lru_cache(maxsize=None)
def calibrated(name: str, train: int = 16, held_out: int = 6, model: str = "standard"):
    """(rig, calibration, report, held-out (frame, world corners) list), computed once per session.

    Training and held-out boards come from different seeds, so the checks never see a training pose.
    """
    from mirrorstereo.calib import CalibrationOptions, calibrate_frames
    from mirrorstereo.sim.board import BoardSpec, render_boards

    rig = shipped_rig(name)
    board = BoardSpec()
    frames = render_boards(rig, board, train, seed=1)
    options = CalibrationOptions(board_corners=board.corners, square_mm=board.square_mm, model=model)
    calib, report = calibrate_frames([f.image for f, _ in frames], options, rig_name=name)
    held = render_boards(rig, board, held_out, seed=1001)
    return rig, calib, report, held


@pytest.fixture(params=RIGS)
def rig_name(request):
    return request.param
