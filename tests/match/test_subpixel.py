"""SGBM's sub-pixel estimates on a slanted surface, and the two ways to cancel their pull toward whole
pixels: the half-pixel pass (``SgmConfig.half_pixel_pass``) and the pixel-locking correction
(:func:`~mirrorstereo.match.correct_pixel_locking`)."""

import cv2
import numpy as np
import pytest

from mirrorstereo.match import Disparity, MatcherConfig, SgmConfig, correct_pixel_locking, match

UP = 16  # the texture is rendered 16x finer than the views, so 1/16 px shifts are exact


def slanted_pair(seed: int = 0, height: int = 96, width: int = 128, d0_px: float = 8.0, rise_px: float = 4.0):
    """A textured plane whose disparity grows row by row from ``d0_px`` by ``rise_px`` over the height (every
    sub-pixel fraction occurs), each view a box-filtered sampling of one fine texture: (left, right, gt).
    """
    rng = np.random.default_rng(seed)
    margin = 16
    coarse = rng.integers(0, 256, (height, (width + 2 * margin) * 2, 3)).astype(np.float32)
    fine = cv2.resize(cv2.GaussianBlur(coarse, (0, 0), 0.8), ((width + 2 * margin) * UP, height),
                      interpolation=cv2.INTER_CUBIC)
    gt = np.round((d0_px + rise_px * np.arange(height) / height) * UP) / UP
    start = margin * UP + np.zeros(height, int)
    # left x shows the texture at x, right x' at x' + d: left x matches right x - d
    columns = np.arange(width * UP)
    left = fine[np.arange(height)[:, None], start[:, None] + columns].reshape(height, width, UP, 3).mean(2)
    shift = np.rint(gt * UP).astype(int)
    right = fine[np.arange(height)[:, None], (start + shift)[:, None] + columns].reshape(height, width, UP, 3).mean(2)
    to_uint8 = lambda a: np.clip(np.rint(a), 0, 255).astype(np.uint8)  # noqa: E731
    return to_uint8(left), to_uint8(right), np.repeat(gt[:, None], width, 1).astype(np.float32)


@pytest.mark.parametrize("seed", [0, 1])
def test_half_pixel_pass_cancels_the_pull_toward_whole_pixels(seed):
    left, right, gt = slanted_pair(seed)
    errors = {}
    for half in (False, True):
        result = match(left, right, MatcherConfig("sgm", 31, sgm=SgmConfig(half_pixel_pass=half)))
        inner = result.valid.copy()
        inner[:, :40] = False  # the first columns have no match at the largest disparities
        inner[:4], inner[-4:], inner[:, -4:] = False, False, False
        assert inner.mean() > 0.5
        errors[half] = np.abs(result.disparity_px - gt)[inner]
    # one pass: mean error 0.12 px on seed 0, in stripes along the rows where the fraction is near 1/2;
    # with the half-pixel pass 0.05 px
    assert errors[False].mean() > 0.08
    assert errors[True].mean() < 0.6 * errors[False].mean(), (errors[False].mean(), errors[True].mean())
    # no pixel is made worse than the pull itself could explain
    assert np.percentile(errors[True], 99) < np.percentile(errors[False], 99)


def test_half_pixel_pass_keeps_nearly_the_same_valid_pixels():
    # the left-right check then compares the averaged value: a pixel at the check's tolerance may flip
    left, right, _ = slanted_pair(2)
    one = match(left, right, MatcherConfig("sgm", 31))
    two = match(left, right, MatcherConfig("sgm", 31, sgm=SgmConfig(half_pixel_pass=True)))
    assert np.mean(one.valid != two.valid) < 0.01
    assert two.disparity_px.dtype == np.float32 and np.all(np.isfinite(two.disparity_px))


@pytest.mark.parametrize("seed", [0, 1])
def test_pixel_locking_correction_pushes_the_fractions_back(seed):
    # the same slanted planes, one pass: equalising the fractions' histogram does what the half-pixel pass
    # does, without a second match (mean error 0.12 -> 0.05 px on seeds 0-2, both SGBM modes)
    left, right, gt = slanted_pair(seed)
    result = match(left, right, MatcherConfig("sgm", 31))
    fixed = correct_pixel_locking(result)
    np.testing.assert_array_equal(fixed.valid, result.valid)
    inner = result.valid.copy()
    inner[:, :40] = False
    inner[:4], inner[-4:], inner[:, -4:] = False, False, False
    before, after = (np.abs(d.disparity_px - gt)[inner] for d in (result, fixed))
    assert after.mean() < 0.6 * before.mean(), (before.mean(), after.mean())
    assert np.percentile(after, 99) < np.percentile(before, 99)
    # every value stays within half a pixel and no two swap places
    moved = fixed.disparity_px[result.valid] - result.disparity_px[result.valid]
    assert np.abs(moved).max() < 0.5
    order = np.argsort(result.disparity_px[result.valid], kind="stable")
    assert np.all(np.diff(fixed.disparity_px[result.valid][order]) >= 0)


def test_pixel_locking_correction_leaves_what_it_cannot_judge():
    rng = np.random.default_rng(3)
    valid = rng.random((60, 80)) < 0.9
    # one surface facing the camera: every true fraction the same, nothing to equalise
    facing = Disparity(np.full((60, 80), 12.3125, np.float32), valid)
    assert correct_pixel_locking(facing) is facing
    # whole pixels only (no sub-pixel step), and too few valid pixels
    whole = Disparity(rng.integers(5, 20, (60, 80)).astype(np.float32), valid)
    assert correct_pixel_locking(whole) is whole
    corner = np.zeros((60, 80), bool)
    corner[:10, :10] = True
    few = Disparity(rng.uniform(5, 20, (60, 80)).astype(np.float32), corner)
    assert correct_pixel_locking(few) is few
    # invalid pixels keep their guess
    spread = Disparity(rng.uniform(5, 20, (60, 80)).astype(np.float32), valid)
    fixed = correct_pixel_locking(spread)
    np.testing.assert_array_equal(fixed.disparity_px[~valid], spread.disparity_px[~valid])
    with pytest.raises(ValueError, match="bins"):
        correct_pixel_locking(spread, bins=1)
