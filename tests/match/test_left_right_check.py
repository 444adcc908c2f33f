"""left_right_check on hand-made rows."""

import numpy as np
import pytest

from mirrorstereo.check import ShapeError, ValueRangeError
from mirrorstereo.match import left_right_check


def test_consistent_pair_passes_and_occlusion_fails():
    # One row: background at 1 px, a foreground pixel pair at 3 px in the left view at x = 5, 6.
    left = np.array([[1, 1, 1, 1, 1, 3, 3, 1]], np.float32)
    right = np.full((1, 8), 1, np.float32)
    right[0, 2:4] = 3  # the foreground seen from the right camera at x_r = x - 3
    valid = left_right_check(left, right, tol_px=0.5)
    # x=0: its match falls outside the image; x=3, 4 point at right pixels 2, 3, which show the
    # foreground (3 px): they are the background occluded in the right view.
    np.testing.assert_array_equal(valid, [[False, True, True, False, False, True, True, True]])


def test_tolerance_and_rounding():
    # x - 2.4 rounds to x - 2: x = 0, 1 fall off the image, x = 2 meets right[0] (off by 0.6 px),
    # x = 3 meets right[1] (off by 0.4 px).
    left = np.array([[2.4, 2.4, 2.4, 2.4]], np.float32)
    right = np.array([[3.0, 2.0, 1.0, 0.0]], np.float32)
    np.testing.assert_array_equal(left_right_check(left, right, 0.5), [[False, False, False, True]])
    np.testing.assert_array_equal(left_right_check(left, right, 1.5), [[False, False, True, True]])


def test_missing_estimates_fail():
    left = np.array([[np.nan, 0.0, 0.0]], np.float32)
    right = np.array([[0.0, np.nan, 0.0]], np.float32)
    np.testing.assert_array_equal(left_right_check(left, right, 1.0), [[False, False, True]])


def test_errors():
    with pytest.raises(ShapeError):
        left_right_check(np.zeros((2, 3)), np.zeros((3, 2)), 1.0)
    with pytest.raises(ValueRangeError):
        left_right_check(np.zeros((2, 3)), np.zeros((2, 3)), float("nan"))
