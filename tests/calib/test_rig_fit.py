"""The physical rig fit and the ``traced`` depth model, on rendered boards against the simulator's truth."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from mirrorstereo.calib.accuracy import depth_error_by_distance, detect_pairs, left_camera_pose, rectify_points
from mirrorstereo.calib.calibrate import board_object_points, corner_noise_mrad, traced_rig
from mirrorstereo.calib.rig_fit import RigFitError, fit_rig
from mirrorstereo.calib.simulated import as_designed
from mirrorstereo.check import ConfigError
from mirrorstereo.recon import depth_from_disparity
from mirrorstereo.recon.traced import traced_points_at, triangulate_rays
from mirrorstereo.rig.calibration import load_calibration, save_calibration
from mirrorstereo.sim.board import BoardSpec, render_boards
from mirrorstereo.sim.raytrace import trace_camera_rays
from tests.conftest import calibrated, shipped_rig

BOARD = BoardSpec()
OBJECT_POINTS = board_object_points(BOARD.corners, BOARD.square_mm).astype(np.float64)


def images(pairs):
    return [frame.image for frame, _ in pairs]


def fitted():
    """(calibration with a rig fit from a design off the rig by the tolerances, the design), default rig."""
    rig, calib, report, _, _ = calibrated("default", fit_rig=True)
    assert report.rig_fit_mrad == calib.traced.rms_mrad
    return calib, as_designed(rig, seed=1)


@functools.lru_cache(maxsize=None)
def far_boards():
    """Held-out boards out to 1000 mm from the edge (the training boards stop at 800), with their raw corners."""
    rig = shipped_rig("default")
    return render_boards(rig, BOARD, 8, seed=1002, depth_range_mm=(300.0, 1000.0))


def _raw_corners(calib, frames):
    """(2, B, N, 2) raw pixels of each board's corners through mirror 0 and 1, and the boards' indices."""
    pairs = detect_pairs(calib, frames, BOARD.corners)
    by_mirror = {calib.left.mirror: [p[1] for p in pairs], calib.right.mirror: [p[2] for p in pairs]}
    pixels = np.stack([np.stack([c.reshape(-1, 2) for c in by_mirror[m]]) for m in (0, 1)]).astype(np.float64)
    pixels[..., 0] = calib.frame_size[0] - 1 - pixels[..., 0]
    return pixels, [p[0] for p in pairs]


def _per_board_range_error(rig, pixels, world):
    """Median signed error of each board's triangulated corner distances from the camera, fraction."""
    rays = [trace_camera_rays(rig, pixels[m].reshape(-1, 2))[:2] for m in (0, 1)]
    found = np.linalg.norm(triangulate_rays(*rays[0], *rays[1]), axis=1)
    true = np.linalg.norm(world.reshape(-1, 3), axis=1)
    return np.median((found / true - 1).reshape(len(world), -1), axis=1)


def test_rig_fit_holds_depth_beyond_the_boards():
    calib, design = fitted()
    rig = shipped_rig("default")
    held = far_boards()
    pixels, index = _raw_corners(calib, images(held))
    world = np.stack([held[i][1] for i in index])
    assert len(index) >= 6
    error = {name: _per_board_range_error(r, pixels, world) for name, r in
             (("fit", calib.traced.rig), ("design", design), ("truth", rig))}
    # per-board median error of the corners' distances, these 8 boards: the design alone 4.3 % median, 9.8 %
    # worst; the fit 0.07 %, 0.24 % worst; the true rig 0.05 %, 0.12 % worst (the corners' own noise). On 24
    # boards of another seed (a throwaway script) the fit's worst was 0.30 %, the true rig's 0.22 %: hence 0.4 %
    assert np.max(np.abs(error["design"])) > 0.02, error["design"]
    assert np.max(np.abs(error["fit"])) <= 0.004, error["fit"]
    assert np.max(np.abs(error["truth"])) <= 0.004, error["truth"]  # the harness: true rig, same corners
    assert calib.traced.rms_mrad < corner_noise_mrad(calib)  # converged: below the corners' own noise


def test_traced_points_of_held_out_corners_match_the_truth():
    calib, _ = fitted()
    rig, _, _, train, _ = calibrated("default")
    held = far_boards()
    # the truth carried into the left camera frame as every object figure does (true training corners)
    R, t = left_camera_pose(calib, images(train), [c for _, c in train], BOARD.corners, BOARD.square_mm)
    for index, left, right in detect_pairs(calib, images(held), BOARD.corners):
        left_px = rectify_points(calib.left, left)
        right_px = rectify_points(calib.right, right)
        true_disparity = left_px[:, 0] - right_px[:, 0] + calib.disparity_offset_px
        points = traced_points_at(calib, left_px, true_disparity)
        true = (held[index][1] @ R.T + t) @ calib.left.R_rect.T
        # Z within 0.5 % of each board (the rig fit's 0.4 % plus the pose's own fit), no ray lost
        assert np.all(np.isfinite(points))
        assert abs(np.median(points[:, 2] / true[:, 2] - 1)) <= 0.005, index
    # the map form (depth_from_disparity) gives the point form's depth at a pixel centre, and NaN elsewhere
    v, u = np.rint(left_px[0, ::-1]).astype(int)
    disparity = np.full(calib.rectified_size[::-1], np.nan, np.float32)
    disparity[v, u] = true_disparity[0] - calib.disparity_offset_px
    depth = depth_from_disparity(disparity, np.isfinite(disparity), calib, "traced")
    true_px = np.array([disparity[v, u] + calib.disparity_offset_px])
    expected = traced_points_at(calib, np.array([[u, v]], float), true_px)
    assert np.isclose(depth[v, u], expected[0, 2], rtol=1e-6) and np.isnan(depth).sum() == depth.size - 1


def test_the_depth_map_blends_the_right_rays_within_a_ten_thousandth_of_tracing_each_match():
    calib, _ = fitted()
    width, height = calib.rectified_size
    rng = np.random.default_rng(3)
    v, u = rng.integers(0, height, 4000), rng.integers(0, width, 4000)
    matched = rng.uniform(5.0, 100.0, 4000)  # fractional: the right ray falls between two columns
    disparity = np.full((height, width), np.nan, np.float32)
    disparity[v, u] = matched
    depth = depth_from_disparity(disparity, np.isfinite(disparity), calib, "traced")
    true_px = disparity[v, u].astype(np.float64) + calib.disparity_offset_px  # a pixel drawn twice keeps one
    expected = traced_points_at(calib, np.stack([u, v], axis=1).astype(float), true_px)[:, 2]
    both = np.isfinite(depth[v, u]) & np.isfinite(expected)
    assert both.sum() > 1000  # most matches land on both mirrors
    stored = true_px - calib.disparity_offset_px
    inside = (u - stored >= 0) & (u - stored <= width - 1)  # the match's right pixel in the right view
    # NaN where the traced ray misses its mirror, and where the match's right pixel leaves the view
    assert np.array_equal(np.isfinite(depth[v, u])[inside], np.isfinite(expected)[inside])
    assert np.isnan(depth[v, u][~inside]).all()
    error = np.abs(depth[v, u][both] / expected[both] - 1)
    assert error.max() < 1e-4 and np.median(error) < 1e-5, (error.max(), np.median(error))


@pytest.mark.parametrize("scale, boards", [(3.0, 20), (6.0, 8)])
def test_a_design_far_from_the_rig_is_refused(scale, boards):
    # 3x the tolerances (design seed 0, the 20 boards): the fit stalls in a wrong minimum at 0.45 mrad, 1.7x the
    # corners' noise (converged fits: 0.7x), which an absolute bound of 0.6 mrad let through
    calib, _ = fitted()
    rig, _, _, train, _ = calibrated("default")
    pixels, _ = _raw_corners(calib, images(train[:boards]))
    with pytest.raises(RigFitError, match="did not converge"):
        fit_rig(as_designed(rig, seed=0, scale=scale), pixels, OBJECT_POINTS, corner_noise_mrad(calib))


def test_a_second_start_converges_where_the_first_stalls():
    # the same stalled design through the calibrate stage: the boards as the left view's own calibration poses
    # them, carried into the world by the design's virtual camera, are a second start, and it converges
    calib, _ = fitted()
    rig, _, _, train, _ = calibrated("default")
    pairs = detect_pairs(calib, images(train), BOARD.corners)
    image_points = [None, None]
    image_points[calib.left.mirror] = [p[1] for p in pairs]
    image_points[calib.right.mirror] = [p[2] for p in pairs]
    design = as_designed(rig, seed=0, scale=3.0)
    traced = traced_rig(calib, design, tuple(image_points), OBJECT_POINTS.astype(np.float32))
    assert traced.rms_mrad < corner_noise_mrad(calib)


def test_planar_rig_and_bad_shapes_are_refused():
    planar = shipped_rig("planar")
    with pytest.raises(RigFitError, match="planar"):
        fit_rig(planar, np.zeros((2, 3, len(OBJECT_POINTS), 2)), OBJECT_POINTS, 0.2)
    with pytest.raises(ValueError, match="expected"):
        fit_rig(shipped_rig("default"), np.zeros((3, len(OBJECT_POINTS), 2)), OBJECT_POINTS, 0.2)


def test_traced_needs_a_rig_fit():
    _, calib, _, _, _ = calibrated("default")
    assert calib.traced is None
    disparity = np.ones(calib.rectified_size[::-1], np.float32)
    with pytest.raises(ConfigError, match="--fit-rig"):
        depth_from_disparity(disparity, np.ones(disparity.shape, bool), calib, "traced")


def test_calibration_with_a_rig_fit_round_trips(tmp_path):
    calib, _ = fitted()
    save_calibration(tmp_path / "calib.yaml", calib)
    back = load_calibration(tmp_path / "calib.yaml")
    assert back.traced.rig == calib.traced.rig
    assert np.array_equal(back.traced.R, calib.traced.R) and np.array_equal(back.traced.t, calib.traced.t)
    assert back.traced.rms_mrad == calib.traced.rms_mrad
    # without a fit the file has no 'traced' key, as before the fit existed
    plain = dataclasses.replace(calib, traced=None)
    save_calibration(tmp_path / "plain.yaml", plain)
    assert "traced" not in (tmp_path / "plain.yaml").read_text()
    assert load_calibration(tmp_path / "plain.yaml").traced is None


@pytest.mark.parametrize("name, bound_pct", [("default", 0.2), ("wide", 0.3)])
def test_traced_depth_by_distance_on_the_convex_rigs(name, bound_pct):
    # held-out boards in the working range, signed depth error in three bands of depth, median per band.
    # Measured: default traced +0.06/-0.08/+0.03 % (pinhole +0.49/-0.16/-0.27 %); wide (thin-prism views)
    # traced -0.17/+0.06/+0.14 % (pinhole +0.13/+0.13/+0.09 %: its richer model holds in the working range;
    # `calib-check --rig wide --held-out 24 --held-out-depth 300 1000 --fit-rig`, farthest band: standard
    # views pinhole -1.07 %, traced -0.10 %; thin-prism views -0.28 % and +0.13 %)
    rig, calib, _, train, held = calibrated(name, fit_rig=True)
    pose = left_camera_pose(calib, images(train), [c for _, c in train], BOARD.corners, BOARD.square_mm)
    found = {model: depth_error_by_distance(calib, pose, images(held), [c for _, c in held], BOARD.corners,
                                            model=model) for model in ("pinhole", "traced")}
    traced = np.array([band[2] for band in found["traced"]])
    assert np.all(np.abs(traced) <= bound_pct), found
    if name == "default":
        assert np.abs(traced).max() < np.abs([band[2] for band in found["pinhole"]]).max(), found


def test_traced_points_lie_on_the_traced_rays():
    # a pixel's depth through the traced model belongs to the point its traced ray reaches. The rendered
    # scene's physical point seen at each object pixel, placed at its own depth: here (seed 200, this
    # calibration) 0.17 mm off on the pinhole ray, median (0.35 mm at the 90th percentile), 0.024 mm (0.035)
    # on the traced ray; objects-check's calibration, seeds 200-209: 0.34 (0.84) and 0.13 (0.25) mm
    from mirrorstereo.recon import points_from_depth
    from mirrorstereo.recon.traced import raw_pixels
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.raytrace import scene_frame
    from mirrorstereo.sim.render import trace_scene
    from mirrorstereo.sim.scene import compile_scene
    from mirrorstereo.sim.truth import traced_rectified_truth

    rig, calib, _, train, _ = calibrated("default", fit_rig=True)
    R, t = left_camera_pose(calib, images(train), [c for _, c in train], BOARD.corners, BOARD.square_mm)
    scene = random_object_scene(200, rig)
    width, height = calib.rectified_size
    rows, cols = np.nonzero(traced_rectified_truth(rig, scene, calib, (R, t), (height, width)).object_id > 0)
    origin, direction, *_ = trace_camera_rays(rig, raw_pixels(calib, calib.left, np.stack([cols, rows], 1)
                                                              .astype(np.float64)))
    hit, _ = trace_scene(compile_scene(scene, *scene_frame(rig)), origin, direction)
    seen = ((origin + direction * hit[:, None]) @ R.T + t) @ calib.left.R_rect.T  # what each pixel shows
    depth = np.full((height, width), np.nan, np.float32)
    depth[rows, cols] = seen[:, 2]
    off = {model: np.linalg.norm(points_from_depth(depth, calib, model)[rows, cols] - seen, axis=1)
           for model in ("pinhole", "traced")}
    ok = np.isfinite(off["traced"]) & np.isfinite(off["pinhole"])
    assert ok.mean() > 0.99 and len(ok) > 2000
    assert np.median(off["traced"][ok]) < 0.2 and np.percentile(off["traced"][ok], 90) < 0.4
    assert np.median(off["traced"][ok]) < 0.6 * np.median(off["pinhole"][ok]), {m: np.median(o[ok]) for m, o in
                                                                                  off.items()}
    # the depth itself is kept; without a rig fit the traced placement is refused
    assert np.allclose(points_from_depth(depth, calib, "traced")[rows, cols, 2], seen[:, 2], atol=1e-3)
    with pytest.raises(ConfigError, match="rig fit"):
        points_from_depth(depth, calibrated("default")[1], "traced")


def test_raw_pixels_agree_with_the_rectification_maps():
    # recon.traced maps rectified pixels back to raw pixels with OpenCV (no torch on the edge path); the
    # rectifier's maps come from the torch model: the two must name the same raw pixel
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.recon.traced import raw_pixels

    calib, _ = fitted()
    w, h = calib.rectified_size
    for view, (map_x, map_y) in zip(calib.views(), rectification_maps(calib, own_half=False)):
        v, u = np.mgrid[0:h:7, 0:w:7]
        found = raw_pixels(calib, view, np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64))
        expected = np.stack([map_x[v, u].ravel(), map_y[v, u].ravel()], axis=1)
        inside = (expected[:, 0] >= 0) & (expected[:, 1] >= 0)
        assert inside.sum() > 1000
        np.testing.assert_allclose(found[inside], expected[inside], atol=1e-3)  # float32 maps
