"""bad, epe and density against hand-computed values on tiny arrays."""

import math

import numpy as np
import pytest

from mirrorstereo.check import ShapeError, ValueRangeError
from mirrorstereo.eval.metrics import bad, density, epe

# 2 x 3: gt has no value at (0, 2) (inf) and (1, 2) (NaN); the estimate has a hole at (1, 0).
GT = np.array([[1.0, 2.0, np.inf], [4.0, 5.0, np.nan]])
ESTIMATE = np.array([[1.5, 5.0, 7.0], [0.0, 6.0, 1.0]], np.float32)  # errors 0.5, 3.0, -, -, 1.0, -
VALID = np.array([[True, True, True], [False, True, True]])


def test_bad_counts_holes_as_errors_by_default():
    # 4 pixels with gt; bad at 2 px: the 3.0 error and the hole -> 2 of 4.
    assert bad(ESTIMATE, GT, VALID, 2.0) == 50.0
    # At 0.5 px the 0.5 error is not bad (strictly greater counts): 3.0, 1.0 and the hole -> 3 of 4.
    assert bad(ESTIMATE, GT, VALID, 0.5) == 75.0


def test_bad_on_valid_pixels_only():
    # 3 valid pixels with gt (errors 0.5, 3.0, 1.0): 1 of 3 over 2 px, 2 of 3 over 0.9 px.
    assert bad(ESTIMATE, GT, VALID, 2.0, holes="skip") == pytest.approx(100 / 3)
    assert bad(ESTIMATE, GT, VALID, 0.9, holes="skip") == pytest.approx(200 / 3)


def test_epe_and_density():
    assert epe(ESTIMATE, GT, VALID) == pytest.approx((0.5 + 3.0 + 1.0) / 3)
    assert density(VALID, np.isfinite(GT)) == 75.0  # 3 of the 4 pixels with gt
    assert density(VALID) == pytest.approx(500 / 6)


def test_dense_estimate_with_mask_none():
    assert bad(ESTIMATE, GT, None, 2.0) == 50.0  # errors 0.5, 3.0, 4.0, 1.0
    assert epe(ESTIMATE, GT, None) == pytest.approx((0.5 + 3.0 + 4.0 + 1.0) / 4)


def test_non_finite_estimate_at_a_valid_pixel_is_an_error():
    estimate = ESTIMATE.copy()
    estimate[0, 0] = np.nan
    assert bad(estimate, GT, VALID, 2.0, holes="skip") == pytest.approx(200 / 3)
    assert math.isinf(epe(estimate, GT, VALID))


def test_nothing_to_evaluate_is_nan():
    no_gt = np.full((2, 3), np.nan)
    assert math.isnan(bad(ESTIMATE, no_gt, VALID, 1.0))
    assert math.isnan(epe(ESTIMATE, no_gt, VALID))
    assert math.isnan(density(VALID, np.zeros((2, 3), bool)))
    assert math.isnan(bad(ESTIMATE, GT, np.zeros((2, 3), bool), 1.0, holes="skip"))


def test_batched_and_torch_inputs():
    torch = pytest.importorskip("torch")
    batch = np.stack([ESTIMATE, ESTIMATE])[:, None]  # (B, 1, H, W)
    gt = np.stack([GT, GT])[:, None]
    valid = np.stack([VALID, VALID])[:, None]
    assert bad(batch, gt, valid, 2.0) == 50.0
    assert bad(torch.from_numpy(batch).requires_grad_(), torch.from_numpy(gt), torch.from_numpy(valid),
               2.0) == 50.0


def test_errors():
    with pytest.raises(ShapeError, match="gt"):
        bad(ESTIMATE, GT.T, VALID, 1.0)
    with pytest.raises(ShapeError, match="mask"):
        epe(ESTIMATE, GT, VALID.T)
    with pytest.raises(ValueRangeError, match="px"):
        bad(ESTIMATE, GT, VALID, 0.0)
    with pytest.raises(ValueRangeError, match="holes"):
        bad(ESTIMATE, GT, VALID, 1.0, holes="ignore")
    with pytest.raises(ShapeError, match="gt_mask"):
        density(VALID, VALID.T)
