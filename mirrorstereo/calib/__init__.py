"""Calibration of the two mirror views from checkerboard frames (OpenCV), into a RigCalibration."""

from mirrorstereo.calib.calibrate import (
    CalibrationOptions,
    CalibrationReport,
    calibrate_frames,
    detect_board,
    split_views,
)

__all__ = ["CalibrationOptions", "CalibrationReport", "calibrate_frames", "detect_board", "split_views"]
