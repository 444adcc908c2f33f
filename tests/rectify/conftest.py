"""Shared calibrations for the rectify tests (built in example_rig.py, OpenCV only)."""

import pytest
from tests.rectify.example_rig import make_calibration


@pytest.fixture(scope="session")
def calib():
    """The example rig: 400 x 300 frame, 360 x 280 rectified views."""
    return make_calibration()


@pytest.fixture(scope="session")
def small_calib():
    """The same rig at 44 x 33 (rectified 23 x 17), small enough for float64 gradcheck.

    Sizes chosen so that no source coordinate lies within 1e-3 px of an integer (a bilinear kink); see
    test_gradcheck_rectified_views_wrt_module_parameters.
    """
    return make_calibration(frame_size=(44, 33), rectified_size=(23, 17))
