"""The Middlebury benchmark helpers, and a fast real-data check that sgm is no worse than plain SGBM."""

import numpy as np
import pytest

from mirrorstereo.eval.middlebury import (benchmark_matchers, default_configs, downsample_disparity,
                                          format_table, load_motorcycle)


def test_downsample_disparity_averages_known_blocks_and_halves_values():
    gt = np.array([[4.0, 6.0, 8.0, 8.0, 1.0], [4.0, 6.0, np.inf, 8.0, 1.0]])
    np.testing.assert_array_equal(downsample_disparity(gt, 2), [[2.5, np.inf]])  # odd column dropped
    np.testing.assert_array_equal(downsample_disparity(gt, 1), gt.astype(np.float32))


@pytest.fixture(scope="module")
def motorcycle():
    pytest.importorskip("skimage")  # the images ship with scikit-image, no download
    return load_motorcycle(factor=2)


def test_motorcycle_conventions(motorcycle):
    assert motorcycle.left_bgr.shape == (250, 370, 3) and motorcycle.left_bgr.dtype == np.uint8
    gt = motorcycle.gt_disparity_px
    known = np.isfinite(gt)
    assert np.isinf(gt[~known]).all() and 0.8 < known.mean() < 0.9
    assert 3.0 < gt[known].min() and gt[known].max() < 31.0
    # Left x matches right x - d: sampling the right view there reproduces the left view.
    rows, columns = np.nonzero(known)
    match_x = np.rint(columns - gt[known]).astype(int)
    inside = match_x >= 0
    left = motorcycle.left_bgr[rows[inside], columns[inside]].astype(float)
    right = motorcycle.right_bgr[rows[inside], match_x[inside]].astype(float)
    assert np.abs(left - right).mean() < 15  # vs ~45 with the opposite sign


def test_sgm_is_no_worse_than_plain_sgbm(motorcycle):
    # sgm and the reference take < 0.1 s each at this size; graph cut (5 s) is left to the benchmark.
    sgm_config = [c for c in default_configs() if c.name == "sgm"]
    sgm_row, reference = benchmark_matchers(sgm_config, motorcycle, progress=False)
    assert reference.name == "sgbm-reference"
    assert sgm_row.bad2_percent <= reference.bad2_percent
    assert sgm_row.bad2_all_percent <= reference.bad2_all_percent
    assert sgm_row.density_percent >= reference.density_percent
    assert "| sgm |" in format_table([sgm_row, reference])
