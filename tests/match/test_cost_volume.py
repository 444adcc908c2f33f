"""Cost volumes, the right-reference re-indexing and the parabola fit."""

import numpy as np

from mirrorstereo.match.cost import (right_reference_volume, subpixel_offset, window_cost_volume,
                                     winner_take_all)


def test_no_match_left_of_the_disparity_costs_inf(scene):
    disparities = np.arange(0, 9)
    volume = window_cost_volume(scene.left_bgr, scene.right_bgr, disparities, "sad", 5)
    for i, d in enumerate(disparities):
        assert np.all(np.isinf(volume[i][:, :d])) and np.all(np.isfinite(volume[i][:, d:]))


def test_right_reference_volume_equals_matching_the_mirrored_pair(scene):
    # Matching the mirrored views (right as reference) must give the re-indexed left volume, up to the
    # columns whose windows touch the image border (reflected differently in the two computations).
    disparities = np.arange(0, 9)
    volume = window_cost_volume(scene.left_bgr, scene.right_bgr, disparities, "ssd", 5)
    direct = window_cost_volume(scene.right_bgr[:, ::-1], scene.left_bgr[:, ::-1], disparities, "ssd", 5)
    direct = direct[:, :, ::-1]
    reindexed = right_reference_volume(volume, disparities)
    width = volume.shape[2]
    for i, d in enumerate(disparities):
        inner = slice(2, width - d - 2)
        np.testing.assert_allclose(reindexed[i][:, inner], direct[i][:, inner], rtol=1e-5)
        assert np.all(np.isinf(reindexed[i][:, width - d:]))


def test_parabola_recovers_the_vertex_of_a_sampled_parabola():
    true_minimum = np.array([[2.3, 4.5, 1.0, 3.0]])  # in slices
    slices = np.arange(7, dtype=np.float64)[:, None, None]
    volume = 5.0 + 2.0 * (slices - true_minimum) ** 2
    disparity, cost = winner_take_all(volume.astype(np.float32), np.arange(7) * 2, subpixel=True)
    # Exact up to float32 rounding: a parabola through three samples of a parabola is that parabola.
    np.testing.assert_allclose(disparity, 2 * true_minimum, atol=1e-4)  # slice spacing 2 px


def test_parabola_is_zero_at_range_ends_and_flat_costs():
    volume = np.array([[[1.0, 3.0]], [[2.0, 3.0]], [[4.0, 3.0]]], np.float32)  # (3, 1, 2)
    index = np.array([[0, 1]])  # at the range end; on a flat cost
    np.testing.assert_array_equal(subpixel_offset(volume, index), [[0.0, 0.0]])


def test_winner_take_all_marks_pixels_without_any_candidate():
    volume = np.full((3, 1, 2), np.inf, np.float32)
    volume[:, 0, 1] = [3.0, 1.0, 2.0]
    disparity, cost = winner_take_all(volume, np.arange(3), subpixel=False)
    assert np.isnan(disparity[0, 0]) and disparity[0, 1] == 1.0 and cost[0, 1] == 1.0
