"""Scanline background fill and the WLS fill."""

import numpy as np
import pytest

from mirrorstereo.check import ValueRangeError
from mirrorstereo.match import Disparity, MatcherConfig, fill_scanline_background, fill_wls, match


def _disparity(values, valid):
    return Disparity(np.asarray(values, np.float32), np.asarray(valid, bool))


def test_scanline_fill_on_hand_made_rows():
    filled = fill_scanline_background(_disparity(
        [[5, 0, 0, 2, 0, 0], [0, 0, 7, 0, 3, 0], [1, 1, 1, 1, 1, 1]],
        [[1, 0, 0, 1, 0, 0], [0, 0, 1, 0, 1, 0], [0, 0, 0, 0, 0, 0]]))
    np.testing.assert_array_equal(filled.disparity_px[:2], [[5, 2, 2, 2, 2, 2], [7, 7, 7, 3, 3, 3]])
    np.testing.assert_array_equal(filled.valid, [[True] * 6, [True] * 6, [False] * 6])
    np.testing.assert_array_equal(filled.disparity_px[2], [1] * 6)  # nothing to fill from: unchanged
    assert filled.cost is None


def test_scanline_fill_gives_the_background_in_the_occluded_band(scene):
    result = match(scene.left_bgr, scene.right_bgr, MatcherConfig("sad", 16, window_size_px=5))
    filled = fill_scanline_background(result)
    band_error = np.abs(filled.disparity_px - scene.d_back)[scene.band]
    # Occluded background takes its left neighbour's 4 px, not the rectangle's 12 px. 95 %: a band pixel
    # that slipped through the check keeps its own (wrong) value.
    assert np.mean(band_error <= 0.5) >= 0.95
    measured = result.valid
    np.testing.assert_array_equal(filled.disparity_px[measured], result.disparity_px[measured])


def test_wls_fill_keeps_measured_pixels_and_fills_the_band_with_background(scene):
    result = match(scene.left_bgr, scene.right_bgr, MatcherConfig("graphcut", 16, window_size_px=3))
    filled = fill_wls(result, scene.left_bgr)
    assert filled.valid.all()
    np.testing.assert_array_equal(filled.disparity_px[result.valid], result.disparity_px[result.valid])
    # The smoother averages the background seed with its surroundings; within 1 px of the background on
    # 90 % of the band (the rest bleeds from the rectangle's edge, 8 px away).
    assert np.mean(np.abs(filled.disparity_px - scene.d_back)[scene.band] <= 1.0) >= 0.9
    everywhere = fill_wls(result, scene.left_bgr, keep_measured=False)
    assert not np.array_equal(everywhere.disparity_px, filled.disparity_px)


def test_wls_fill_errors(scene):
    result = _disparity(np.zeros((4, 5)), np.ones((4, 5)))
    with pytest.raises(ValueRangeError):
        fill_wls(result, np.zeros((4, 5, 3), np.uint8), smoothness=0.0)
    with pytest.raises(Exception, match="left_bgr"):
        fill_wls(result, np.zeros((5, 4, 3), np.uint8))


def test_row_candidates_nearer_neighbour_and_interpolation():
    from mirrorstereo.match.refine_input import row_candidates

    d = np.array([[0, 3.0, 0, 0, 0, 11.0, 0], [0, 0, 0, 0, 0, 0, 0], [2.0, 0, 0, 0, 0, 0, 0]], np.float32)
    nearer, interpolated = row_candidates(d, d > 0)
    assert nearer[0].tolist() == [3, 3, 11, 11, 11, 11, 11]  # a hole takes the larger of its neighbours
    np.testing.assert_allclose(interpolated[0], [3, 3, 5, 7, 9, 11, 11])  # linear across the hole
    assert nearer[1].tolist() == [0] * 7 and interpolated[2].tolist() == [2] * 7  # no / one-sided neighbours
    assert nearer[0, 1] == interpolated[0, 1] == 3  # a measured pixel keeps its own value


def test_surface_candidate_is_the_background_plane_or_quadratic():
    from mirrorstereo.match.refine_input import SURFACE_PLANE_INLIERS, surface_candidate

    v, u = np.mgrid[0:120, 0:160].astype(np.float32)
    plane = 20 + 0.05 * u - 0.03 * v
    d = plane.copy()
    d[30:80, 40:90] += 15  # a nearer object covering a quarter of the view
    valid = np.ones(d.shape, bool)
    valid[:, 130:] = False  # the periphery's holes
    valid[50:60, 20:40] = False
    surface = surface_candidate(d, valid)
    np.testing.assert_allclose(surface, plane, atol=0.05)  # the wall, not the object, holes included
    # a curved background: a plane explains too little of it, the quadratic takes over
    bowl = (20 + 3e-3 * (u - 80) ** 2 + 2e-3 * (v - 60) ** 2).astype(np.float32)
    from mirrorstereo.segment.background import fit_background_surface

    assert fit_background_surface(bowl, valid, order=1).inlier_fraction < SURFACE_PLANE_INLIERS
    np.testing.assert_allclose(surface_candidate(bowl, valid), bowl, atol=0.1)
    assert surface_candidate(d, np.zeros(d.shape, bool)) is None  # nothing measured: no surface
