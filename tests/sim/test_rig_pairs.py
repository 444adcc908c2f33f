"""mirrorstereo.sim.rig_pairs: determinism, the truth against the rendered views, occlusions, photometry.

The chain (rig, calibration, left pose, rectifier) is the session's calibrated default rig
(``tests.conftest.calibrated_chain``, shared with the recon and segment tests).
"""

from __future__ import annotations

import functools
import hashlib

import cv2
import numpy as np
import pytest

from mirrorstereo.check import ValueRangeError
from mirrorstereo.sim.rig_pairs import OCCLUSION_TOLERANCE_PX, RigPair, make_rig_pair, rig_pair_scene, rig_pairs
from tests.conftest import calibrated_chain

SEED = 2  # four objects in front of the wall


def _chain():
    rig, calib, pose, _, rectifier = calibrated_chain("default")
    return rig, calib, rectifier, pose


@functools.lru_cache(maxsize=None)
def _pair(seed: int, photometric: bool = False) -> RigPair:
    return make_rig_pair(seed, *_chain(), photometric=photometric)


def _digest(pair: RigPair) -> str:
    h = hashlib.sha256()
    for array in (pair.left_bgr, pair.right_bgr, pair.disparity_px, pair.occluded, pair.object_id, pair.depth_mm):
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


def _right_at(pair: RigPair, shift_px: np.ndarray) -> np.ndarray:
    """The right view sampled (bilinear) at x - shift on each left pixel's row, (h, w, 3) float32."""
    height, width = pair.shape
    map_x = (np.arange(width, dtype=np.float32)[None, :] - np.nan_to_num(shift_px)).astype(np.float32)
    map_y = np.repeat(np.arange(height, dtype=np.float32)[:, None], width, axis=1)
    return cv2.remap(pair.right_bgr.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def test_same_seed_same_bytes_and_the_batch_helper_agrees():
    first = make_rig_pair(11, *_chain())
    again, other = rig_pairs([11, 12], *_chain())
    assert _digest(again) == _digest(first)
    assert _digest(other) != _digest(first)
    assert not np.array_equal(other.left_bgr, first.left_bgr)


def test_shapes_dtypes_and_nan_exactly_where_no_truth():
    rig, calib, rectifier, _ = _chain()
    pair = _pair(SEED)
    w, h = calib.rectified_size
    assert pair.shape == (h, w) and h != w
    assert pair.left_bgr.dtype == pair.right_bgr.dtype == np.uint8
    assert pair.disparity_px.dtype == pair.depth_mm.dtype == np.float32
    assert pair.occluded.dtype == np.bool_ and pair.object_id.dtype == np.int16
    no_truth = np.isnan(pair.disparity_px)
    assert np.array_equal(no_truth, pair.object_id < 0)
    assert np.array_equal(no_truth, np.isnan(pair.depth_mm))
    assert not pair.occluded[no_truth].any()
    # no truth outside the left view; inside it every pixel sees the wall or an object (nothing escapes)
    left_valid = rectifier.valid_masks()[0]
    assert np.array_equal(no_truth, ~left_valid)
    assert set(np.unique(pair.object_id)) == {-1, 0, 1, 2, 3, 4}
    # the scene is rig_pair_scene's (the wall, then the objects in id order); the points carry the depth
    scene = rig_pair_scene(SEED, rig)
    assert [o.background for o in scene.objects] == [True, False, False, False, False]
    assert pair.points_mm.shape == (h, w, 3) and np.array_equal(np.isnan(pair.points_mm[..., 2]), no_truth)
    np.testing.assert_array_equal(pair.points_mm[..., 2], pair.depth_mm)
    # the matched convention: f B / Z minus the rectified principal points' offset (29 px on this rig)
    expected = calib.focal_px * calib.baseline_mm / pair.depth_mm.astype(np.float64) - calib.disparity_offset_px
    np.testing.assert_allclose(pair.disparity_px[~no_truth], expected[~no_truth], rtol=1e-5)
    assert calib.disparity_offset_px > 0 and np.nanmin(pair.disparity_px) > 0


def test_truth_points_project_to_their_pixel_and_to_x_minus_d_in_the_right_camera():
    """Closed form: through the calibration's rectified cameras P1, P2 the truth's point lands at x - d in
    the right view exactly where it lands at x in the left (the matched convention is P2's), on the same
    row; and near its own left pixel, up to the calibrated pinhole model's error on a convex view."""
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import render
    from mirrorstereo.sim.truth import rectified_truth

    rig, calib, rectifier, pose = _chain()
    frame = render(rig, random_object_scene(SEED, rig, count=4, allow_occlusion=True))
    truth = rectified_truth(frame.points_mm, frame.object_id, calib, rectifier.left, pose)
    has = np.isfinite(truth.disparity_px)
    points = np.concatenate([truth.points_mm[has].astype(np.float64), np.ones((has.sum(), 1))], axis=1)
    rows, columns = np.nonzero(has)
    left = points @ calib.left.P_rect.T
    right = points @ calib.right.P_rect.T
    left_px, right_px = left[:, :2] / left[:, 2:], right[:, :2] / right[:, 2:]
    off = np.hypot(left_px[:, 0] - columns, left_px[:, 1] - rows)
    # Measured: median 1.5 px, up to ~5 px at the top of the view on the far wall (950 mm, past the
    # 300-800 mm the boards covered, where a convex view's pinhole model errs most). A swapped axis,
    # flip or wrong pose is off by tens of px.
    assert np.median(off) < 2.5 and np.percentile(off, 99) < 8.0
    np.testing.assert_allclose(right_px[:, 0], left_px[:, 0] - truth.disparity_px[has], atol=1e-3)
    np.testing.assert_allclose(right_px[:, 1], left_px[:, 1], atol=1e-6)


def test_left_pixel_x_matches_right_pixel_x_minus_d():
    """Photometric: where the truth says visible, the right view at x - d looks like the left view; 3 px
    off it does not (the textures have a few-px grain)."""
    pair = _pair(SEED)
    d = pair.disparity_px
    height = d.shape[0]
    # stay a pixel away from depth edges: bilinear resampling there blends an object with the wall
    edge = cv2.dilate((cv2.Laplacian(np.nan_to_num(d, nan=-100.0), cv2.CV_32F) ** 2 > 0.25).astype(np.uint8),
                      np.ones((3, 3), np.uint8)).astype(bool)
    right_data = _right_at(pair, d).min(axis=2) > 0
    mask = pair.valid & ~pair.occluded & ~edge & right_data & (pair.left_bgr.min(axis=2) > 0)
    assert mask.mean() > 0.4
    rows = np.arange(height)[:, None]
    lower = mask & (rows >= height // 2)

    def error(shift: np.ndarray, where: np.ndarray) -> float:
        return float(np.abs(_right_at(pair, shift) - pair.left_bgr.astype(np.float32))[where].mean())

    # The lower half of the view, where the calibration fits: measured 3.5 grey levels (both views
    # resample one raw frame), against 21-24 at 3 px off.
    at_truth = error(d, lower)
    assert at_truth < 6.0
    assert at_truth < 0.35 * error(d + 3.0, lower) and at_truth < 0.35 * error(d - 3.0, lower)
    # The whole view: in the top ~3/8 of the rows the calibrated model of the convex views errs (rows a
    # pixel or more apart, f B / Z ~2 px short of the images' correspondence: see the module's note), so
    # the margin is smaller there (measured 9.3 against 20 and 28).
    at_truth = error(d, mask)
    assert at_truth < 0.6 * error(d + 3.0, mask) and at_truth < 0.6 * error(d - 3.0, mask)


def test_occluded_pixels_lie_just_left_of_nearer_surfaces():
    """The right camera sits at +x: a surface hides, in the right view, the wall just *left* of it in the
    left view. Every pixel hidden (not merely outside the right view) has, within the disparity jump to its
    right on its row, a pixel of a nearer surface whose right image covers its own: d(x + k) >= d(x) + k
    (less the sampling slack)."""
    pair = _pair(SEED)
    d = pair.disparity_px.astype(np.float64)
    height, width = d.shape
    column = np.rint(np.arange(width)[None, :] - np.nan_to_num(d)).astype(int)
    right_valid = _chain()[2].valid_masks()[1]
    inside = pair.valid & (column >= 0) & (column < width)
    inside &= right_valid[np.arange(height)[:, None], np.clip(column, 0, width - 1)]
    hidden = pair.occluded & inside
    assert 200 < hidden.sum() < 0.2 * pair.valid.sum()
    rows, columns = np.nonzero(hidden)
    reach = int(np.ceil(np.nanmax(d) - np.nanmin(d))) + 2
    slack = 1.5  # nearest-neighbour sampling (0.5 px) plus the occlusion tolerance
    steps = np.arange(1, reach + 1)
    ahead = np.clip(columns[:, None] + steps[None, :], 0, width - 1)
    behind = np.clip(columns[:, None] - steps[None, :], 0, width - 1)
    own = d[rows, columns][:, None]

    def nearer(others: np.ndarray) -> np.ndarray:
        others = np.nan_to_num(others, nan=-1e9)
        return np.any((others > own + OCCLUSION_TOLERANCE_PX) & (others >= own + steps - slack), axis=1)

    right_side, left_side = nearer(d[rows[:, None], ahead]), nearer(d[rows[:, None], behind])
    assert right_side.mean() > 0.97
    assert left_side.mean() < 0.5 * right_side.mean()
    # and the wall far from every object is visible wherever the right view has it
    objects = cv2.dilate((pair.object_id > 0).astype(np.uint8), np.ones((1, 2 * reach + 1), np.uint8)) > 0
    assert not hidden[(pair.object_id == 0) & ~objects].any()


def test_photometric_variety_varies():
    """Same scene, different looks: the exposure differs between seeds, and the two views' gains differ."""
    exposure, balance = [], []
    for seed in (0, 1, 3):
        plain, varied = _pair(seed), _pair(seed, photometric=True)
        assert np.array_equal(plain.disparity_px, varied.disparity_px, equal_nan=True)  # the same scene
        gains = []
        for view in ("left_bgr", "right_bgr"):
            ideal, seen = getattr(plain, view), getattr(varied, view)
            lit = ideal.min(axis=2) > 20  # inside the view and well above black (gamma keeps 0 at 0)
            gains.append(seen[lit].mean() / ideal[lit].mean())
        exposure.append(gains[0])
        balance.append(gains[0] / gains[1])
    assert np.ptp(exposure) > 0.1, exposure
    assert np.max(np.abs(np.log(balance))) > 0.01, balance


@pytest.mark.parametrize("kwargs", [dict(seed=-1), dict(seed=1.5), dict(objects=(0, 4)), dict(objects=(3, 2)),
                                    dict(objects=(1, 5))])
def test_bad_arguments_raise(kwargs):
    seed = kwargs.pop("seed", 0)
    with pytest.raises(ValueRangeError):
        make_rig_pair(seed, *_chain(), **kwargs)


def test_a_seed_whose_objects_do_not_fit_raises_a_placement_error():
    # seed 1165 of the acceptance's scenes (a sphere, a box and a cylinder, none hiding another) finds no
    # place for its third object in the default rig's views; a project error (one line on the command line)
    from mirrorstereo.check import MirrorStereoError
    from mirrorstereo.sim.random_scene import PlacementError, random_object_scene

    kinds = ("sphere", "box", "cylinder")
    with pytest.raises(PlacementError, match="seed 1165: placed only 2 of 3 objects") as info:
        random_object_scene(1165, kinds=kinds)  # the shipped default rig
    assert isinstance(info.value, MirrorStereoError) and isinstance(info.value, ValueError)
    assert len(random_object_scene(1164, kinds=kinds).objects) == 4  # the wall and three
