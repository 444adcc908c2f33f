"""reconstruct_frame: input checks, frames without texture, and a rendered frame end to end."""

import warnings

import numpy as np
import pytest

from mirrorstereo.check import ConfigError, InputError, ShapeError
from mirrorstereo.match import MatcherConfig
from mirrorstereo.recon import MeasureConfig, Reconstruction, max_disparity_px, reconstruct_frame
from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
from mirrorstereo.segment import NO_DATA
from tests.conftest import calibrated, calibrated_chain

H, W = 60, 90
STAGES = {"rectify", "match", "segment", "depth", "measure"}
FLIP = {"flip"}  # the objects' upside-down check, with SGM in its one-pass modes


def _calibration() -> RigCalibration:
    P = np.array([[300.0, 0, 44.5, 0], [0, 300.0, 29.0, 0], [0, 0, 1, 0]])
    P_right = P.copy()
    P_right[0, 3] = -300.0 * 70
    view = lambda mirror, proj: ViewCalibration(mirror, np.eye(3), np.zeros(5), np.eye(3), proj)  # noqa: E731
    return RigCalibration((W, H), (W, H), view(1, P), view(0, P_right), np.eye(3), np.array([-70.0, 0, 0]),
                          np.eye(4))


def _identity(frame):
    """A stand-in rectifier: the frame is already a rectified view (both views the same)."""
    return frame, frame


MATCHER = MatcherConfig("sgm", max_disparity_px=16)


def test_all_black_frame_gives_an_empty_cloud_and_a_warning():
    with pytest.warns(RuntimeWarning, match="no valid disparity"):
        result = reconstruct_frame(np.zeros((H, W, 3), np.uint8), _calibration(), MATCHER, _identity)
    assert isinstance(result, Reconstruction)
    assert len(result.cloud) == 0 and result.cloud.points_mm.shape == (0, 3) and result.objects == ()
    assert np.all(result.labels == NO_DATA) and np.all(np.isnan(result.depth_mm))
    assert result.warnings and set(result.timings_s) == STAGES | FLIP


def test_textureless_frame_does_not_crash_or_invent_objects():
    grey = np.full((H, W, 3), 128, np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a warning is fine here, a crash is not
        result = reconstruct_frame(grey, _calibration(), MATCHER, _identity)
    assert result.objects == () and result.labels.shape == (H, W)
    assert len(result.cloud) == int(np.isfinite(result.depth_mm).sum())


@pytest.mark.parametrize("frame, error, message", [
    (np.zeros((H, W + 2, 3), np.uint8), ShapeError, r"expected shape \(60, 90, 3\)"),
    (np.zeros((H, W), np.uint8), ShapeError, "calibration's frame size"),
    (np.zeros((H, W, 3), np.float64), InputError, "uint8"),
    ([[0]], InputError, "numpy array"),
])
def test_bad_frames_raise_typed_errors(frame, error, message):
    with pytest.raises(error, match=message):
        reconstruct_frame(frame, _calibration(), MATCHER, _identity)


def test_a_bad_background_frame_is_named():
    frame = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(ShapeError, match="background_frame_bgr"):
        reconstruct_frame(frame, _calibration(), MATCHER, _identity, background_frame_bgr=frame[:, 1:])


def test_mirror_model_needs_the_rig():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    with pytest.raises(ConfigError, match="needs the rig"):
        reconstruct_frame(frame, _calibration(), MATCHER, _identity, depth_model="mirror")


def test_rendered_frame_end_to_end():
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render

    rig, calib, _, _, _ = calibrated("default")
    scene = random_object_scene(4, rig, kinds=("sphere", "box"))
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=1.0))
    matcher = MatcherConfig("sgm", max_disparity_px=max_disparity_px(calib, near_mm=400.0))
    result = reconstruct_frame(frame.image, calib, matcher, rig=rig)  # builds its own rectifier
    w, h = calib.rectified_size
    assert result.left_bgr.shape == result.right_bgr.shape == (h, w, 3)
    assert result.labels.shape == result.depth_mm.shape == result.disparity.shape == (h, w)
    assert result.warnings == () and set(result.timings_s) == STAGES | FLIP
    assert [m.label for m in result.objects] == [1, 2] and result.labels.max() == 2
    # the cloud is the depth map's finite pixels, coloured from the left view, with their labels
    u, v = result.cloud.pixel.T
    np.testing.assert_array_equal(result.cloud.points_mm[:, 2], result.depth_mm[v, u])
    np.testing.assert_array_equal(result.cloud.colors_bgr, result.left_bgr[v, u])
    np.testing.assert_array_equal(result.cloud.label, result.labels[v, u])
    assert len(result.cloud) == int(np.isfinite(result.depth_mm).sum())
    # objects sit in front of the wall: nearer than the background behind them
    for m in result.objects:
        behind = result.background_depth_mm[result.labels == m.label]
        assert m.centroid_mm[2] < np.median(behind) and m.volume_mm3 > 0 and m.area_mm2 > 0


def test_refined_objects_are_measured_on_the_measured_pixels():
    # a refinement that fills every hole with the background's disparity (what the network often does at an
    # object's rim) densifies the depth map and the cloud but must not move the objects' measurements
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render

    rig, calib, _, _, rectifier = calibrated_chain("default")
    scene = random_object_scene(4, rig, kinds=("sphere", "box"))
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=1.0))
    matcher = MatcherConfig("sgm", max_disparity_px=max_disparity_px(calib, near_mm=400.0))

    def to_background(left, right, measured, filled):
        wall = np.percentile(measured.disparity_px[measured.valid], 5)
        return np.where(measured.valid, measured.disparity_px, wall).astype(np.float32)

    classical = reconstruct_frame(frame.image, calib, matcher, rectifier, rig)
    refined = reconstruct_frame(frame.image, calib, matcher, rectifier, rig, refine=to_background)
    assert refined.refined and len(refined.cloud) > len(classical.cloud)
    np.testing.assert_array_equal(refined.labels, classical.labels)
    assert len(refined.objects) == len(classical.objects) == 2
    for a, b in zip(refined.objects, classical.objects):
        assert a.distance_mm == b.distance_mm and a.area_mm2 == b.area_mm2 and a.volume_mm3 == b.volume_mm3
    # the refined map itself did take the wall's value inside the objects
    holes = (refined.labels > 0) & ~classical.disparity.valid & refined.disparity.valid
    assert holes.any() and np.nanmedian(refined.depth_mm[holes]) > np.nanmedian(classical.depth_mm[refined.labels > 0])


def test_a_one_pass_matchers_objects_get_the_left_right_check():
    # the bundles' edge SGM has no second pass; its objects are segmented and measured on the pixels a
    # right-reference pass confirms (object_check_px), while the dense depth keeps the one pass's output
    from dataclasses import replace

    from mirrorstereo.match import SgmConfig
    from mirrorstereo.segment import match_objects
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.truth import traced_rectified_truth

    rig, calib, pose, _, rectifier = calibrated_chain("default")
    scene = random_object_scene(4, rig, kinds=("sphere", "box"))
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=1.0))
    one_pass = MatcherConfig("sgm", max_disparity_px=max_disparity_px(calib, near_mm=400.0),
                             lr_tolerance_px=float("inf"), sgm=SgmConfig(mode="sgbm_3way", disp12_max_diff=1))
    # (the upside-down check off throughout: test_the_objects_get_the_upside_down_check is that one's)
    checked = reconstruct_frame(frame.image, calib, one_pass, rectifier, rig, object_flip_px=None)
    plain = reconstruct_frame(frame.image, calib, one_pass, rectifier, rig, object_check_px=None,
                              measure=MeasureConfig(pixel_locking=False), object_flip_px=None)
    two_pass = reconstruct_frame(frame.image, calib, replace(one_pass, lr_tolerance_px=1.0), rectifier, rig,
                                 object_flip_px=None)
    assert set(checked.timings_s) == STAGES | {"check"} and set(plain.timings_s) == STAGES
    np.testing.assert_array_equal(checked.depth_mm, plain.depth_mm)
    assert plain.object_depth_mm is plain.depth_mm
    kept, before = np.isfinite(checked.object_depth_mm), np.isfinite(plain.depth_mm)
    assert not (kept & ~before).any() and kept.sum() < before.sum()
    # the same pixels and objects as the two-pass matcher's
    assert np.mean(kept == np.isfinite(two_pass.depth_mm)) >= 0.99
    assert match_objects(checked.labels, two_pass.labels).mean_iou >= 0.98
    # what the check takes away is mostly matched to the wrong surface: more than 10 % off the true depth
    # (the pinhole model alone is a few % off at the views' periphery; observed 56 % against 2.1 %)
    truth = traced_rectified_truth(rig, scene, calib, pose, checked.depth_mm.shape).depth_mm
    error = np.abs(checked.depth_mm / truth - 1)
    dropped = before & ~kept & np.isfinite(truth)
    assert np.mean(error[dropped] > 0.1) > 10 * np.mean(error[kept & np.isfinite(truth)] > 0.1)


def test_the_objects_get_the_upside_down_check():
    # SGBM's paths all come from above; the objects' disparity is the matcher's checked upside down and then
    # left to right (match.check_upside_down, check_left_right), the dense depth the matcher's own
    from dataclasses import replace

    from mirrorstereo.match import SgmConfig, check_left_right, check_upside_down, match
    from mirrorstereo.match.texture import textured
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render

    rig, calib, pose, _, rectifier = calibrated_chain("default")
    frame = render(rig, random_object_scene(4, rig, kinds=("sphere", "box")), RenderOptions(supersample=2))
    one_pass = MatcherConfig("sgm", max_disparity_px=max_disparity_px(calib, near_mm=400.0),
                             lr_tolerance_px=float("inf"), sgm=SgmConfig(mode="sgbm_3way", disp12_max_diff=1))
    flipped = reconstruct_frame(frame.image, calib, one_pass, rectifier, rig)
    plain = reconstruct_frame(frame.image, calib, one_pass, rectifier, rig, object_flip_px=None)
    assert set(flipped.timings_s) == STAGES | {"flip", "check"} and set(plain.timings_s) == STAGES | {"check"}
    np.testing.assert_array_equal(flipped.depth_mm, plain.depth_mm)
    left, right = flipped.left_bgr, flipped.right_bgr
    measured = match(left, right, one_pass)
    expected = check_left_right(left, right, check_upside_down(left, right, measured, one_pass), one_pass)
    np.testing.assert_array_equal(flipped.segmented.disparity_px, expected.disparity_px)
    np.testing.assert_array_equal(flipped.segmented.valid, expected.valid & textured(left, one_pass.window_size_px))
    assert flipped.segmented.valid.sum() < plain.segmented.valid.sum()
    # hh climbs back up: no check there
    hh = reconstruct_frame(frame.image, calib, replace(one_pass, sgm=SgmConfig(mode="hh", disp12_max_diff=1)),
                           rectifier, rig)
    assert "flip" not in hh.timings_s


def test_the_objects_depth_is_pixel_locking_corrected():
    # the objects' disparity gets match.correct_pixel_locking before their depth (MeasureConfig.pixel_locking):
    # the same pixels, each moved by less than half a pixel of disparity; the dense depth is left alone
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render

    rig, calib, pose, _, rectifier = calibrated_chain("default")
    frame = render(rig, random_object_scene(6, rig, kinds=("sphere", "box")), RenderOptions(supersample=2))
    matcher = MatcherConfig("sgm", max_disparity_px=max_disparity_px(calib, near_mm=400.0))
    on = reconstruct_frame(frame.image, calib, matcher, rectifier, rig, object_flip_px=None)
    off = reconstruct_frame(frame.image, calib, matcher, rectifier, rig, measure=MeasureConfig(pixel_locking=False),
                            object_flip_px=None)
    assert off.object_depth_mm is off.depth_mm
    np.testing.assert_array_equal(on.depth_mm, off.depth_mm)
    np.testing.assert_array_equal(np.isfinite(on.object_depth_mm), np.isfinite(off.object_depth_mm))
    with np.errstate(invalid="ignore"):  # disparity = f B / Z (the pinhole model these depths come from)
        moved_px = (calib.focal_px * calib.baseline_mm * (1 / on.object_depth_mm - 1 / off.object_depth_mm))
    moved_px = np.abs(moved_px[np.isfinite(moved_px)])
    assert moved_px.max() < 0.5 and moved_px.mean() > 0.01, (moved_px.max(), moved_px.mean())
    with pytest.raises(ValueError, match="pixel_locking"):
        MeasureConfig(pixel_locking="yes")
