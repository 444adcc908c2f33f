"""RigCalibration.rescaled: half-resolution rectified views that sample the raw frame where the full ones do."""

from __future__ import annotations

import numpy as np
import pytest

from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.rectify import rectification_maps
from mirrorstereo.recon.cloud import depth_from_disparity
from mirrorstereo.rig.calibration import load_calibration

EXAMPLE = CONFIG_ROOT.parent / "examples" / "default" / "rig-calib.yaml"


@pytest.fixture(scope="module")
def calib():
    return load_calibration(EXAMPLE)


def test_half_maps_sample_the_centres_of_the_full_maps_blocks(calib):
    half = calib.rescaled(0.5)
    assert half.rectified_size == tuple(round(n / 2) for n in calib.rectified_size)
    full_maps, half_maps = rectification_maps(calib), rectification_maps(half)
    for (fx, fy), (hx, hy) in zip(full_maps, half_maps):
        h, w = hx.shape
        # half pixel (x, y) is full position (2x + 0.5, 2y + 0.5): the centre of the 2 x 2 block
        block_x = fx[:2 * h, :2 * w].reshape(h, 2, w, 2).mean(axis=(1, 3))
        block_y = fy[:2 * h, :2 * w].reshape(h, 2, w, 2).mean(axis=(1, 3))
        # invalid pixels hold a source far outside the frame: compare where the whole block is valid
        block_valid = (fx[:2 * h, :2 * w] >= 0).reshape(h, 2, w, 2).all(axis=(1, 3))
        inside = (hx >= 0) & block_valid
        assert inside.mean() > 0.5
        # the map is smooth: a block mean differs from its centre value only by curvature, far below 0.05 px
        assert np.max(np.abs(hx - block_x)[inside]) < 0.05 and np.max(np.abs(hy - block_y)[inside]) < 0.05


def test_depth_of_a_scaled_disparity_is_unchanged(calib):
    half = calib.rescaled(0.5)
    matched_full = np.array([[0.0, 10.0, 37.5]], np.float32)
    # a true disparity d + offset at full resolution is half as many half-resolution pixels
    matched_half = ((matched_full + calib.disparity_offset_px) * 0.5 - half.disparity_offset_px).astype(np.float32)
    valid = np.ones(matched_full.shape, bool)
    np.testing.assert_allclose(depth_from_disparity(matched_half, valid, half),
                               depth_from_disparity(matched_full, valid, calib), rtol=1e-6)


def test_bad_scale_is_refused(calib):
    for scale in (0.0, -1.0, float("nan"), 10.0):
        with pytest.raises(ValueError, match="scale"):
            calib.rescaled(scale)


def test_the_rig_fit_traces_the_same_depth_at_half_resolution(calib):
    # the shipped calibration carries a rig fit (calibrate --fit-rig --design-seed 1, as the demo's): its
    # traced rays go through each view's own P_rect, so the half-resolution views trace the same points
    assert calib.traced is not None and calib.traced.rms_mrad < 0.3
    half = calib.rescaled(0.5)
    w, h = calib.rectified_size
    matched_full = np.full((h, w), 40.0, np.float32)  # a constant disparity: a smooth depth map
    matched_half = np.full((h // 2, w // 2), (40.0 + calib.disparity_offset_px) * 0.5 - half.disparity_offset_px,
                           np.float32)
    full = depth_from_disparity(matched_full, np.ones((h, w), bool), calib, "traced")
    half_depth = depth_from_disparity(matched_half, np.ones(matched_half.shape, bool), half, "traced")
    # half pixel (x, y) is full position (2x + 0.5, 2y + 0.5), the centre of a 2 x 2 block
    block = full[:h // 2 * 2, :w // 2 * 2].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
    both = np.isfinite(block) & np.isfinite(half_depth)
    assert both.mean() > 0.5
    np.testing.assert_allclose(half_depth[both], block[both], rtol=1e-3)
