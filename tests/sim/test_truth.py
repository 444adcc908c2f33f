"""The truth of the rectified left view traced along the rig's own rays (sim.truth.rig_rectified_truth)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from mirrorstereo.sim.random_scene import random_object_scene
from mirrorstereo.sim.render import render
from mirrorstereo.sim.truth import rectified_truth, rig_rectified_truth, traced_rectified_truth
from tests.conftest import calibrated_chain

SEED = 2  # four objects in front of the wall


@functools.lru_cache(maxsize=None)
def _scene():
    rig, calib, pose, _, rectifier = calibrated_chain("default")
    scene = random_object_scene(SEED, rig, count=4, allow_occlusion=True)
    return rig, calib, pose, rectifier, scene, render(rig, scene)


def test_on_whole_raw_pixels_the_rig_truth_is_the_rendered_frames():
    # maps rounded to raw pixel centres: each rectified pixel's ray is then the one the renderer traced for
    # that raw pixel's truth, so the two truths agree exactly (a wrong flip, mirror or pose would not)
    rig, calib, pose, rectifier, scene, frame = _scene()
    rounded = tuple(np.rint(m).astype(np.float32) for m in rectifier.left)
    traced = rig_rectified_truth(rig, scene, calib, pose, rounded)
    resampled = rectified_truth(frame.points_mm, frame.object_id, calib, rounded, pose)
    np.testing.assert_array_equal(traced.object_id, resampled.object_id)
    assert (traced.object_id > 0).sum() > 5000  # the objects are there
    np.testing.assert_allclose(traced.points_mm, resampled.points_mm, atol=1e-3, equal_nan=True)
    np.testing.assert_allclose(traced.disparity_px, resampled.disparity_px, atol=1e-4, equal_nan=True)


def test_the_rig_truth_draws_the_objects_where_the_view_shows_them():
    # On the real (sub-pixel) maps, against the frame's own ids at the nearest raw pixel (half a pixel of
    # jitter at most): the rig's rays disagree at 244 pixels, the calibrated pinhole's at 342 (it draws the
    # objects up to about a pixel off the convex view's own rays)
    rig, calib, pose, rectifier, scene, frame = _scene()
    rig_truth = rig_rectified_truth(rig, scene, calib, pose, rectifier.left)
    pinhole = traced_rectified_truth(rig, scene, calib, pose, rig_truth.depth_mm.shape)
    nearest = rectified_truth(frame.points_mm, frame.object_id, calib, rectifier.left, pose)
    seen = nearest.object_id >= 0
    off_rig = int(np.sum((rig_truth.object_id != nearest.object_id) & seen))
    off_pinhole = int(np.sum((pinhole.object_id != nearest.object_id) & seen))
    assert off_rig < 0.8 * off_pinhole, (off_rig, off_pinhole)
    # outside the frame there is no ray
    outside = (rectifier.left[0] < 0) | (rectifier.left[1] < 0)
    assert outside.any() and np.all(rig_truth.object_id[outside] == -1)
    assert np.all(np.isnan(rig_truth.depth_mm[outside]))


def test_rig_truth_refuses_maps_of_two_shapes():
    rig, calib, pose, rectifier, scene, _ = _scene()
    with pytest.raises(ValueError, match="left_maps"):
        rig_rectified_truth(rig, scene, calib, pose, (rectifier.left[0], rectifier.left[1][:-1]))
