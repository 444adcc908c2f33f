"""The Disparity value type and the fixed-point converters."""

import numpy as np
import pytest

from mirrorstereo.check import InputError, ShapeError
from mirrorstereo.match import Disparity, from_fixed_point, to_fixed_point


def test_disparity_validation():
    Disparity(np.zeros((2, 3), np.float32), np.ones((2, 3), bool))
    with pytest.raises(InputError, match="float32"):
        Disparity(np.zeros((2, 3)), np.ones((2, 3), bool))
    with pytest.raises(ShapeError, match="valid"):
        Disparity(np.zeros((2, 3), np.float32), np.ones((3, 2), bool))
    with pytest.raises(InputError, match="finite"):
        Disparity(np.full((2, 3), np.nan, np.float32), np.zeros((2, 3), bool))
    with pytest.raises(InputError, match="bool"):
        Disparity(np.zeros((2, 3), np.float32), np.ones((2, 3), np.uint8))


def test_fixed_point_round_trip_and_no_value_marker():
    disparity_px = np.array([[0.0, 1.0625, 17.5, 30.9375]], np.float32)  # multiples of 1/16
    raw = to_fixed_point(disparity_px)
    assert raw.dtype == np.int16
    back, has_value = from_fixed_point(raw, min_disparity_px=0)
    np.testing.assert_array_equal(back, disparity_px)
    assert has_value.all()
    # OpenCV's "no value" is (minDisparity - 1) * 16.
    back, has_value = from_fixed_point(np.array([[16 * 4, 16 * 5 - 1, 16 * 5]], np.int16), min_disparity_px=5)
    np.testing.assert_array_equal(has_value, [[False, False, True]])
    assert np.isnan(back[0, 0]) and back[0, 2] == 5.0
