import math

import numpy as np
import pytest

from mirrorstereo.rig import depth


def test_pinhole_round_trip_and_holes():
    d = np.array([[5.0, 50.0], [0.0, np.nan]])
    z = depth.depth_pinhole(d, focal_px=600.0, baseline_mm=80.0)
    np.testing.assert_allclose(z[0], [9600.0, 960.0])
    assert np.all(np.isnan(z[1]))
    np.testing.assert_allclose(depth.disparity_pinhole(z[0], 600.0, 80.0), d[0])


def test_mirror_formula_closed_form_and_round_trip():
    k, F, lam, B = 150.0, 500.0, 4.0, 85.0
    d_mm = np.linspace(0.05, 0.8, 30)
    z = depth.depth_mirror(d_mm, k, F, lam, B)
    # Z = k/(k+F) ((k+2F) + F B lam / (2 (k+2F) d)), written out once more by hand for one value
    expected = k / (k + F) * ((k + 2 * F) + F * B * lam / (2 * (k + 2 * F) * d_mm[3]))
    assert math.isclose(z[3], expected, rel_tol=1e-12)
    np.testing.assert_allclose(depth.disparity_mirror(z, k, F, lam, B), d_mm, rtol=1e-12)
    assert np.all(np.diff(z) < 0)  # more disparity, nearer


def test_mirror_formula_rejects_planar_mirrors():
    with pytest.raises(ValueError, match="finite positive mirror focal length"):
        depth.depth_mirror(np.array([0.1]), 150.0, math.inf, 4.0, 85.0)
