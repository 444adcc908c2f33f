"""Depth, points and per-object measurements: closed forms, then rendered scenes against the simulator."""

import math

import cv2
import numpy as np
import pytest

from mirrorstereo.check import ConfigError, ShapeError
from mirrorstereo.match import MatcherConfig
from mirrorstereo.recon import (
    MeasureConfig,
    depth_from_disparity,
    max_disparity_px,
    measure_objects,
    point_cloud,
    points_from_depth,
    sensor_pitch_mm,
    triangle_areas,
)
from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
from mirrorstereo.rig.depth import depth_mirror
from tests.conftest import calibrated_chain, shipped_rig

# an ideal rectified pair with H != W and cx != cy, and a right principal point 6 px to the right
H, W, F_PX, B_MM, CX, CY, OFFSET = 90, 130, 400.0, 60.0, 70.5, 40.25, 6.0


def _calibration() -> RigCalibration:
    P = np.array([[F_PX, 0, CX, 0], [0, F_PX, CY, 0], [0, 0, 1, 0]])
    P_right = P.copy()
    P_right[0, 2] += OFFSET
    P_right[0, 3] = -F_PX * B_MM
    tx = -B_MM  # OpenCV's Q for a horizontal pair: Tx = P2[0, 3] / P2[0, 0]
    Q = np.array([[1, 0, 0, -CX], [0, 1, 0, -CY], [0, 0, 0, F_PX], [0, 0, -1 / tx, (CX - (CX + OFFSET)) / tx]])
    view = lambda mirror, proj: ViewCalibration(mirror, np.eye(3), np.zeros(5), np.eye(3), proj)  # noqa: E731
    return RigCalibration((W, H), (W, H), view(1, P), view(0, P_right), np.eye(3), np.array([-B_MM, 0, 0]), Q)


def test_fronto_parallel_plane_disparity_to_depth_to_points_closed_form():
    calib = _calibration()
    matched = np.full((H, W), 18.0, np.float32)  # true disparity 24 px: Z = 400 * 60 / 24 = 1000 mm
    valid = np.ones((H, W), bool)
    valid[0, 0] = False
    depth = depth_from_disparity(matched, valid, calib)
    assert np.isnan(depth[0, 0]) and np.allclose(depth[valid], 1000.0)
    points = points_from_depth(depth, calib)
    assert points.shape == (H, W, 3) and points.dtype == np.float32
    # X = (u - cx) Z / f at column 100, row 10 (u, v) = (column, row)
    np.testing.assert_allclose(points[10, 100], [(100 - CX) * 2.5, (10 - CY) * 2.5, 1000.0], rtol=1e-6)
    # the same points from OpenCV's Q: pins the offset's sign and the (u, v) order
    opencv = cv2.reprojectImageTo3D(matched, calib.Q)
    np.testing.assert_allclose(points[valid], opencv[valid], rtol=1e-5)
    cloud = point_cloud(points, np.full((H, W, 3), 7, np.uint8), np.ones((H, W), np.int32))
    assert len(cloud) == H * W - 1 and cloud.pixel[0].tolist() == [1, 0] and cloud.label.min() == 1
    np.testing.assert_allclose(cloud.points_mm[0], points[0, 1])


def test_mirror_model_uses_the_virtual_sensor_pitch():
    calib = _calibration()
    rig = shipped_rig("default")
    matched = np.full((4, 5), 18.0, np.float32)
    depth = depth_from_disparity(matched, np.ones((4, 5), bool), calib, "mirror", rig)
    pitch = rig.camera.focal_mm / F_PX
    assert sensor_pitch_mm(calib, rig) == pytest.approx(pitch)
    expected = depth_mirror(np.array(24.0 * pitch), rig.edge_distance_mm, rig.mirrors[0].focal_mm,
                            rig.camera.focal_mm, B_MM)
    np.testing.assert_allclose(depth, expected, rtol=1e-6)
    with pytest.raises(ConfigError, match="needs the rig"):
        depth_from_disparity(matched, np.ones((4, 5), bool), calib, "mirror")
    with pytest.raises(ConfigError, match="planar"):
        depth_from_disparity(matched, np.ones((4, 5), bool), calib, "mirror", shipped_rig("planar"))
    with pytest.raises(ShapeError):
        depth_from_disparity(matched, np.ones((5, 4), bool), calib)


def test_max_disparity_from_the_calibration():
    calib = _calibration()
    # f B / 500 - 6 = 42 px -> 47: the range 0..47 holds 48 disparities, SGBM's multiple of 16
    assert max_disparity_px(calib, 500.0) == 47
    assert max_disparity_px(calib, 480.0) == 47  # 44 px
    assert max_disparity_px(calib, 400.0 * 60 / 53) == 47  # 47 px exactly: still inside 0..47
    assert max_disparity_px(calib, 400.0 * 60 / 54) == 63  # 48 px: the next 16
    assert max_disparity_px(calib, 500.0, multiple=1) == 42


def _plane_points(normal, distance_mm, shape=(H, W)):
    """Points of the plane n . X = distance seen by the ideal view's pixel rays."""
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    rays = np.stack([(u - CX) / F_PX, (v - CY) / F_PX, np.ones_like(u)], -1)
    t = distance_mm / (rays @ np.asarray(normal, float))
    return rays * t[..., None]


def test_area_of_a_tilted_plane_patch_is_exact():
    # the pixel rays cut a plane in a projective grid: its triangles tile the quadrilateral spanned by
    # the patch's corner pixels exactly, whose area is known in closed form
    normal = np.array([math.sin(0.5), 0.0, math.cos(0.5)])  # tilted 28.6 deg about the y axis
    points = _plane_points(normal, 800.0)
    labels = np.zeros((H, W), np.int32)
    labels[20:71, 30:111] = 1
    (m,) = measure_objects(points, labels, (F_PX, F_PX))
    a, b, c, d = points[20, 30], points[20, 110], points[70, 110], points[70, 30]
    quad = 0.5 * np.linalg.norm(np.cross(c - a, d - b))  # planar quadrilateral: half the diagonals' cross
    assert m.area_mm2 == pytest.approx(quad, rel=1e-9)
    assert m.pixel_count == 51 * 81 and m.point_count == 51 * 81
    # a surface steeper than max_slope_deg against the line of sight is a jump and carries no area
    # (near the principal point, where the lines of sight are within 2 deg of the axis)
    centre = (slice(int(CY) - 10, int(CY) + 10), slice(int(CX) - 10, int(CX) + 10))
    for tilt_deg, carries_area in ((83.0, False), (77.0, True)):
        tilt = math.radians(tilt_deg)
        plane = _plane_points(np.array([math.sin(tilt), 0.0, math.cos(tilt)]), 800.0)
        area = triangle_areas(plane, (F_PX, F_PX), max_slope_deg=80.0)[centre]
        assert np.all(np.isfinite(area) == carries_area)


def test_block_slope_is_the_angle_between_the_normal_and_the_line_of_sight():
    from mirrorstereo.eval.objects import block_slope_deg

    tilt = 0.5  # rad, about the y axis
    points = _plane_points(np.array([math.sin(tilt), 0.0, math.cos(tilt)]), 800.0)
    slope = block_slope_deg(points)
    centre = (int(CY), int(CX))  # the block at the principal point looks along the axis
    assert slope[centre] == pytest.approx(math.degrees(tilt), abs=0.2)
    # a block off to the side looks at the plane along a ray that leans toward (or away from) its normal
    for col in (0, W - 2):
        p = points[int(CY), col: col + 2].mean(0)
        sight = math.degrees(math.atan2(p[0], p[2]))
        assert slope[int(CY), col] == pytest.approx(abs(math.degrees(tilt) - sight), abs=0.3)


def test_volume_of_a_box_against_a_wall_and_holes_are_made_up_for():
    # a box standing face-on against a wall 1000 mm away: its 100 mm deep front face at 900 mm covers
    # 30 x 40 px; the volume closed against the wall is the box's own: face area times depth
    z = np.full((H, W), 1000.0)
    z[30:60, 40:80] = 900.0
    calib = _calibration()
    points = points_from_depth(z, calib)
    labels = np.zeros((H, W), np.int32)
    labels[30:60, 40:80] = 1
    (m,) = measure_objects(points, labels, (F_PX, F_PX), np.full((H, W), 1000.0))
    face_w, face_h = 40 * 900 / F_PX, 30 * 900 / F_PX
    assert m.volume_mm3 == pytest.approx(face_w * face_h * 100.0, rel=1e-9)
    # area: (40 - 1) x (30 - 1) pixel steps of the face's triangles (the pixel centres span one less)
    assert m.area_mm2 == pytest.approx((face_w - 900 / F_PX) * (face_h - 900 / F_PX), rel=1e-9)
    np.testing.assert_allclose(m.box_size_mm, [39 * 2.25, 29 * 2.25, 0.0], atol=1e-6)
    assert m.distance_mm == pytest.approx(np.linalg.norm(points[30:60, 40:80].reshape(-1, 3).mean(0)))
    # a matcher hole in the face: neither area nor volume change (the face is uniform)
    holed = points.copy()
    holed[40:45, 50:55] = np.nan
    (h,) = measure_objects(holed, labels, (F_PX, F_PX), np.full((H, W), 1000.0))
    assert h.volume_mm3 == pytest.approx(m.volume_mm3, rel=1e-9)
    assert h.area_mm2 == pytest.approx(m.area_mm2, rel=1e-9)
    assert h.point_count == m.point_count - 25
    # no background: no volume
    (n,) = measure_objects(points, labels, (F_PX, F_PX))
    assert math.isnan(n.volume_mm3) and n.area_mm2 == pytest.approx(m.area_mm2)


def test_holes_at_a_curved_rim_take_the_area_of_their_neighbourhood():
    # a sphere (R 60 mm, 800 mm away) traced along the ideal view's rays; its 4 leftmost pixels in every
    # row (the left limb the right view does not see) become holes. The limb is the steepest part, its
    # blocks the largest: the object's mean block makes up for them 8 % short, the local mean of the
    # measured blocks around each hole (fill_sigma_px) 5.8 % (the nearest measured blocks are less
    # steep than the lost ones); both bounds are those figures with 0.5 points of margin
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(u - CX) / F_PX, (v - CY) / F_PX, np.ones_like(u)], -1)
    centre, radius = np.array([10.0, -5.0, 800.0]), 60.0
    b, a = rays @ centre, (rays ** 2).sum(-1)
    disc = b * b - a * (centre @ centre - radius ** 2)
    hit = disc > 0
    points = np.where(hit[..., None], rays * ((b - np.sqrt(np.maximum(disc, 0))) / a)[..., None], np.nan)
    labels = hit.astype(np.int32)
    (full,) = measure_objects(points, labels, (F_PX, F_PX))
    limb = hit & (np.arange(W)[None, :] < np.argmax(hit, axis=1)[:, None] + 4)
    holed = np.where(limb[..., None], np.nan, points)
    (local,) = measure_objects(holed, labels, (F_PX, F_PX))
    (mean,) = measure_objects(holed, labels, (F_PX, F_PX), config=MeasureConfig(fill_sigma_px=0))
    assert limb.sum() > 200 and local.point_count == full.point_count - limb.sum()
    assert -0.063 < local.area_mm2 / full.area_mm2 - 1 < 0
    assert mean.area_mm2 / full.area_mm2 - 1 < -0.075
    with pytest.raises(ValueError, match="fill_sigma_px"):
        MeasureConfig(fill_sigma_px=-1.0)


def test_reconstruct_objects_is_reconstruct_frames_chain_after_matching():
    # A layered fast pair (objects before a background) as an already rectified "frame": reconstruct_objects
    # on the disparity reconstruct_frame segmented (after the objects' checks) must give exactly its labels,
    # depths and measurements.
    from mirrorstereo.recon import reconstruct_frame, reconstruct_objects
    from mirrorstereo.sim.pairs import make_pair

    calib = _calibration()
    pair = make_pair(11, (W, H), 24)
    frame = np.zeros((H, W, 3), np.uint8)  # only its size is read: the stand-in rectifier returns the pair
    full = reconstruct_frame(frame, calib, MatcherConfig("sgm", 32, window_size_px=3),
                             lambda _: (pair.left_bgr, pair.right_bgr))
    data = full.labels >= 0  # the frame's data mask (the labels are -1 exactly outside it)
    assert "flip" in full.timings_s  # the objects' upside-down check ran: their disparity is not the matcher's
    alone = reconstruct_objects(full.left_bgr, full.segmented, calib, data)
    np.testing.assert_array_equal(alone.labels, full.labels)
    np.testing.assert_array_equal(alone.depth_mm, full.object_depth_mm)  # pixel-locking corrected, both
    assert (alone.background_depth_mm is None) == (full.background_depth_mm is None)
    if full.background_depth_mm is not None:
        np.testing.assert_array_equal(alone.background_depth_mm, full.background_depth_mm)
    assert len(alone.objects) == len(full.objects) >= 1
    for a, b in zip(alone.objects, full.objects):
        assert (a.label, a.point_count) == (b.label, b.point_count)
        np.testing.assert_array_equal([a.distance_mm, a.area_mm2, a.volume_mm3],
                                      [b.distance_mm, b.area_mm2, b.volume_mm3])


def test_measure_handles_no_objects_and_tiny_ones():
    points = points_from_depth(np.full((H, W), 500.0), _calibration())
    assert measure_objects(points, np.zeros((H, W), np.int32), (F_PX, F_PX)) == ()
    labels = np.zeros((H, W), np.int32)
    labels[5, 5] = 3
    (m,) = measure_objects(points, labels, (F_PX, F_PX), config=MeasureConfig(min_points=2))
    assert m.label == 3 and math.isnan(m.distance_mm) and math.isnan(m.area_mm2)


# ------------------------------------------------------------------------------------------------
# Rendered scenes: a sphere, a box and a cylinder 300-800 mm from the mirrors in front of a textured wall,
# through the default rig, with the calibration made by the calibrate stage (not the simulator's truth),
# against the truth ray-traced along the rig's own ray of each rectified pixel (mirrorstereo.eval.objects).

def _setup():
    return calibrated_chain("default", fit_rig=True)  # the views' calibration is the same with or without the fit


def _rendered_errors(seed):
    """:class:`~mirrorstereo.eval.objects.ObjectErrors` of scene ``seed``, all three depth models."""
    from mirrorstereo.eval.objects import objects_matcher, scene_object_errors

    rig, calib, pose, maps, rectifier = _setup()
    return scene_object_errors(seed, rig, calib, pose, rectifier, objects_matcher(calib),
                               depth_models=("pinhole", "mirror", "traced"))


def test_rendered_objects_depth_distance_area_volume():
    rows = [row for seed in (0, 1) for row in _rendered_errors(seed)]
    assert sorted(r.kind for r in rows) == ["box", "box", "cylinder", "cylinder", "sphere", "sphere"]
    pinhole = {q: np.abs([r.errors["pinhole"][q] for r in rows]) for q in ("distance", "area", "volume")}
    pinhole["depth"] = np.abs([r.depth["pinhole"] for r in rows])
    for r in rows:  # the error budget's all-true row is the truth through the estimate's own path
        # the truth lies on the rig's own rays, the pinhole model puts the same depths on its own: volume (depth
        # alone) exact, the centroid within 0.06 %, the area within 1.1 % here (seeds 200-299: 0.4 % median, 2 %
        # worst); before the truth was traced along the rig's rays, the pinhole's own, all three < 1e-4
        assert abs(r.budget["all_true"]["volume"]) < 1e-4, r.budget["all_true"]
        assert abs(r.budget["all_true"]["distance"]) < 1e-3, r.budget["all_true"]
        assert abs(r.budget["all_true"]["area"]) < 0.02, r.budget["all_true"]
        assert r.budget["measured"] == r.errors["pinhole"]
        # the area by slope splits the true-labels row: shares of the true area and errors both add up
        bands = r.area_by_slope.values()
        assert sum(b["share"] for b in bands) == pytest.approx(1.0, abs=1e-9)
        assert sum(b["error"] for b in bands) == pytest.approx(r.budget["true_labels"]["area"], abs=1e-9)
        if r.kind == "sphere":  # of a sphere's cap to 80 deg, (cos 70 - cos 80) / (1 - cos 80) = 20 % lies beyond 70
            assert r.area_by_slope["70-90"]["share"] > 0.1
            # and its true area grows smoothly with the cut: (sin 81 - sin 80) / (1 - cos 80) = 0.4 % per degree
            # on the smooth sphere, 1.5-1.9 % here on the pixel grid (seeds 0-9 and 100-199: all under 5 %)
            assert 0 < r.area_truth_jump < 0.03, r.area_truth_jump
        assert np.isfinite(r.area_truth_jump)
    # depth: median relative error of each object's pixels within 1 % (the bound); seeds 0-9
    # (30 objects): median 0.27 %, 26 of 30 within 1 %, worst 2.1 % (a cylinder at 900 mm)
    assert pinhole["depth"].max() <= 0.01, pinhole["depth"]
    # distance of the centroid within 5 % (the bound; seeds 0-9: all 30 within 2.2 %)
    assert pinhole["distance"].max() <= 0.05, pinhole["distance"]
    # area and volume against the ray-traced truth, seeds 0-9: area median 3.7 %, 19/30 within 5 %,
    # worst 28 % (a box); volume median 2.6 %, 21/30 within 5 %, worst 16 % (before holes took their
    # neighbourhood's area, watershed lines went by colour and the wall was refitted as a cubic: area
    # 6.7 %, 11/30; volume 3.6 %, 19/30; before the occlusion band seeded the background: area 3.9 %,
    # 18/30; volume 3.0 %, 21/30). The 5 % holds for the typical object, not for every
    # one: the matcher's disparity on tilted box faces comes in steps (its subpixel estimate clusters),
    # whose risers inflate the triangulated area (up to +54 % on development seeds), and it flattens the rims of
    # curved objects. Seeds 0 and 1 here: area median 7.2 %, worst 27.9 %; volume median 1.8 %, worst
    # 8.7 % (with GrabCut refining the labels: area 6.9 %, 26.8 %; volume 1.6 %, 9.4 %; seeds 0-9 area
    # 4.3 %, 19/30, volume 2.0 %, 20/30, worst 17 %). With the pixel-locking correction and the area
    # triangulated on the smoothed, rim-completed surface (recon.surface), seeds 0 and 1: area median
    # 2.3 %, worst 10.4 % (the cylinder of seed 1); volume 1.6 %, worst 9.4 %. With the rim's profile through
    # a secant (SurfaceConfig.secant_px 6): area 1.9 %, worst 6.2 %; with the curvature test at the secant's
    # inner point (better on 600 held-out and development objects, worse on these two seeds): 3.5 %, worst
    # 7.1 %. The bounds are those figures with margin, so a regression shows (the area's fail on the measured
    # points: 6.9 %, 26.8 %; without the secant 10.4 %). Against the truth traced along the rig's own rays
    # (what each pixel shows, not the calibrated pinhole's rays): area 2.6 %, worst 6.2 %; volume 1.2 %, 6.6 %.
    assert np.median(pinhole["volume"]) <= 0.04 and pinhole["volume"].max() <= 0.12, pinhole["volume"]
    assert np.median(pinhole["area"]) <= 0.04 and pinhole["area"].max() <= 0.095, pinhole["area"]
    # the paper's formula, side by side (seeds 0-9: depth 29-64 % too near, median 55 %): no reading of
    # its d (any constant unit) and its Z origin fits, because its d -> 0 intercept k (k + 2F) / (k + F)
    # = 265 mm (camera to its own paraxial virtual image) does not depend on d's unit, while the
    # unfolded distance from the camera is the virtual view's depth + k - s_i = Z + 35 mm; the pinhole
    # model is the one to use
    for r in rows:
        assert r.depth["mirror"] > 10 * r.depth["pinhole"]
        assert r.errors["mirror"]["distance"] < -0.25  # always too near, by at least a quarter
    # the rig fit's rays (traced): the pinhole model's depth drifts with distance from the boards' depths
    # (mirrorstereo calib-check --held-out-depth), the physical rig's does not. Seeds 0-9: depth median
    # 0.19 %, 30/30 within 1 %, worst 0.34 % (development seeds 100-129: 90/90, worst 0.40 %); distance
    # median 0.2 %, worst 0.7 %; volume median 1.5 %, 29/30 within 5 %, worst 6.6 % (pinhole: 2.6 %, 21/30);
    # area as the pinhole's (median 4.4 %, 18/30: the matcher's depth on the faces, not the geometry).
    # Seeds 0 and 1: depth worst 0.25 %, distance worst 0.31 %, volume median 1.6 %, worst 3.8 %; area
    # median 7.4 %, worst 31 %. With GrabCut refining the labels, seeds 0-9: volume 1.6 %, 30/30, worst
    # 4.9 %, area 3.5 %, 19/30; seeds 0 and 1: distance worst 0.4 %, volume 1.3 %, worst 4.5 %, area 7.3 %,
    # worst 29.9 %. With the surface (recon.surface): seeds 0 and 1 area 2.9 %, worst 10.0 %, volume 1.4 %,
    # worst 4.5 %, distance worst 0.4 %; with its rim through a secant, area 1.9 %, worst 7.3 % (3.0 %, 7.0 %
    # with the curvature test at the secant's inner point); against the rig's rays: area 2.9 %, worst 7.2 %,
    # volume 1.2 %, worst 1.8 %, distance worst 0.26 %, depth worst 0.20 %.
    traced = {q: np.abs([r.errors["traced"][q] for r in rows]) for q in ("distance", "area", "volume")}
    traced["depth"] = np.abs([r.depth["traced"] for r in rows])
    assert traced["depth"].max() <= 0.005, traced["depth"]
    assert traced["distance"].max() <= 0.01, traced["distance"]
    assert np.median(traced["volume"]) <= 0.03 and traced["volume"].max() <= 0.05, traced["volume"]
    assert np.median(traced["area"]) <= 0.04 and traced["area"].max() <= 0.095, traced["area"]


def test_the_main_jobs_range_reaches_the_nearest_acceptance_objects():
    # The shipped bundle's matcher (what `reconstruct` and `demo` search; `objects-check --bundle`): seed
    # 111's sphere comes to 388 mm (83.9 px matched disparity), nearer than the working range's near end
    # plus k (450 mm, 79 px), where the bundles once stopped: its front was cut off and its distance 9 %
    # too far. recon.NEAR_MM (330 mm, 0..111 px) reaches it: +0.4 % (+2.1 % before the objects' pixels got
    # the second, right-reference pass; the two-pass SGM of the object figures: within 1 %).
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.recon import NEAR_MM, max_disparity_px
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle

    rig, calib, pose, maps, rectifier = _setup()
    bundle = Bundle.load(DEFAULT_BUNDLE)
    assert bundle.manifest["near_mm"] == NEAR_MM
    assert bundle.matcher.max_disparity_px == max_disparity_px(calib, NEAR_MM)  # this calibration's too
    rows = scene_object_errors(111, rig, calib, pose, rectifier, bundle.matcher, depth_models=("traced",))
    (sphere,) = [r for r in rows if r.kind == "sphere"]
    assert sphere.distance_mm < 420  # the scene still has its near object
    assert abs(sphere.errors["traced"]["distance"]) <= 0.05, sphere.errors["traced"]  # the bound


def test_the_main_jobs_objects_are_measured_on_pixels_both_passes_confirm(tmp_path):
    # The bundle's one-pass edge SGM fattens seed 5's box into the wall beside its left edge; SGBM's own
    # check keeps those pixels, the label took them at the box's depth and the volume came out +5.1 %. The
    # objects' second pass (reconstruct_frame's object_check_px) drops them: +0.8 %, the sphere and the
    # cylinder 0.0 and +1.9 % (objects-check --bundle, seeds 0-9: volumes 29 -> 30 of 30 within 5 %).
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle

    rig, calib, pose, maps, rectifier = _setup()
    matcher = Bundle.load(DEFAULT_BUNDLE).matcher
    assert matcher.one_pass
    rows = {r.kind: r.errors["traced"] for r in scene_object_errors(5, rig, calib, pose, rectifier, matcher,
                                                                     depth_models=("traced",), arrays=tmp_path)}
    assert abs(rows["box"]["volume"]) <= 0.03, rows["box"]
    assert max(abs(r["volume"]) for r in rows.values()) <= 0.05, rows  # the bound
    assert max(abs(r["distance"]) for r in rows.values()) <= 0.01, rows
    _traced_arrays_replay_the_checks_areas(tmp_path, rows)


def test_the_main_jobs_labels_keep_a_dark_face_only_the_left_view_sees():
    # Development seed 120's box: its side face in shadow, which only the left view sees, has no measured
    # disparity, and GrabCut's colours gave it to the wall (volume -6.5 % with objects-check's calibration,
    # -4.1 % with this one). The second cut on the shading-invariant image
    # (WatershedConfig.shading_invariant_holes) gives those holes back to the box: -1.5 % here.
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle
    from mirrorstereo.segment import WatershedConfig, segmentation_for

    rig, calib, pose, maps, rectifier = _setup()
    matcher = Bundle.load(DEFAULT_BUNDLE).matcher
    volume = {}
    for invariant in (False, True):
        segmentation = segmentation_for(matcher, WatershedConfig(shading_invariant_holes=invariant))
        rows = scene_object_errors(120, rig, calib, pose, rectifier, matcher, depth_models=("traced",),
                                   segmentation=segmentation)
        volume[invariant] = {r.kind: r.errors["traced"]["volume"] for r in rows}
    assert volume[False]["box"] < -0.035, volume  # the face lost
    assert abs(volume[True]["box"]) <= 0.025, volume
    assert max(abs(v) for v in volume[True].values()) <= 0.05, volume


def test_the_main_jobs_labels_leave_the_wall_an_object_was_fattened_into():
    # Held-out seed 246's and fresh seeds 355's and 478's cylinders: the matcher fattened each into the wall
    # beside it (a tongue 7 to 14 px wide at disparities near the cylinder's), the 2 px erosion left the tongue's
    # middle in the sure-object core GrabCut starts from, and the label kept it: volume +5.4 / +9.8 / +23.3 %.
    # Opened (WatershedConfig.grabcut_core_open_px), the core leaves thin parts to the colours: +0.8 / +0.5 / +1.4 %.
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle
    from mirrorstereo.segment import WatershedConfig, segmentation_for

    # The core's chromaticity test (grabcut_core_chromaticity) takes these tongues out too; the opening is
    # measured without it, and the default with both. These volumes were measured against the segmentation's
    # background surface, which the closed and opened labels keep (wall_plane_share above 1); the default
    # closes against the plane (MeasureConfig's wall_plane_*: 246's tongue then gives +4.8 % instead of +5.4 %).
    from mirrorstereo.recon import MeasureConfig

    rig, calib, pose, maps, rectifier = _setup()
    matcher = Bundle.load(DEFAULT_BUNDLE).matcher
    assert WatershedConfig().grabcut_core_open_px > 0
    surface = MeasureConfig(wall_plane_share=2.0)
    configs = {"closed": (WatershedConfig(grabcut_core_open_px=0, grabcut_core_chromaticity=False), surface),
               "opened": (WatershedConfig(grabcut_core_chromaticity=False), surface),
               "default": (WatershedConfig(), MeasureConfig())}
    for seed in (246, 355, 478):
        cylinder = {}
        for name, (config, measure) in configs.items():
            rows = scene_object_errors(seed, rig, calib, pose, rectifier, matcher, depth_models=("traced",),
                                       segmentation=segmentation_for(matcher, config), measure=measure)
            (cylinder[name],) = [r for r in rows if r.kind == "cylinder"]
        closed = cylinder["closed"]
        assert closed.errors["traced"]["volume"] > 0.05 and closed.iou < 0.95, (seed, closed)
        for name in ("opened", "default"):
            assert abs(cylinder[name].errors["traced"]["volume"]) <= 0.025 and cylinder[name].iou > 0.97, (seed, name,
                                                                                                       cylinder[name])


def test_the_main_jobs_labels_take_a_face_in_shadow_measured_in_speckles():
    # Fresh seed 571's box and cylinder: each has a face in shadow the matcher measured in speckles, in front of
    # the wall but too thin for sure foreground, and outside the watershed's label, so neither cut gave it back:
    # volume -7.4 / -8.0 %. The shading-invariant cut takes such pixels
    # (WatershedConfig.shading_invariant_in_front_px): -1.9 / -1.3 % here.
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle
    from mirrorstereo.segment import WatershedConfig, segmentation_for

    rig, calib, pose, maps, rectifier = _setup()
    matcher = Bundle.load(DEFAULT_BUNDLE).matcher
    assert WatershedConfig().shading_invariant_in_front_px > 0
    rows = {}
    for in_front in (False, True):
        config = WatershedConfig() if in_front else WatershedConfig(shading_invariant_in_front_px=0)
        segmentation = segmentation_for(matcher, config)
        rows[in_front] = {r.kind: r for r in scene_object_errors(571, rig, calib, pose, rectifier, matcher,
                                                                 depth_models=("traced",), segmentation=segmentation)}
    for kind in ("box", "cylinder"):
        assert rows[False][kind].errors["traced"]["volume"] < -0.06, rows[False][kind]
        assert abs(rows[True][kind].errors["traced"]["volume"]) <= 0.025, rows[True][kind]
        assert rows[True][kind].iou > rows[False][kind].iou + 0.04, (rows[False][kind], rows[True][kind])
    assert max(abs(r.errors["traced"]["volume"]) for r in rows[True].values()) <= 0.05, rows[True]


def test_the_main_jobs_labels_leave_a_tongue_too_thick_for_the_opening():
    # Fresh seed 640's cylinder: the matcher fattened its cap into the wall beside it, a tongue about 8 px wide
    # that the left-right check let through and the core's opening (grabcut_core_open_px) left in GrabCut's sure
    # core: volume +5.0 % with the test's calibration, IoU 0.95. The tongue has the wall's chromaticity, so the
    # core loses it (WatershedConfig.grabcut_core_chromaticity) and the cut gives it back to the wall: +1.6 %.
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle
    from mirrorstereo.segment import WatershedConfig, segmentation_for

    rig, calib, pose, maps, rectifier = _setup()
    matcher = Bundle.load(DEFAULT_BUNDLE).matcher
    assert WatershedConfig().grabcut_core_chromaticity
    cylinder = {}
    for chromaticity in (False, True):
        segmentation = segmentation_for(matcher, WatershedConfig(grabcut_core_chromaticity=chromaticity))
        (cylinder[chromaticity],) = [r for r in scene_object_errors(640, rig, calib, pose, rectifier, matcher,
                                                                    depth_models=("traced",),
                                                                    segmentation=segmentation)
                                     if r.kind == "cylinder"]
    assert cylinder[False].errors["traced"]["volume"] > 0.04 and cylinder[False].iou < 0.96, cylinder[False]
    assert abs(cylinder[True].errors["traced"]["volume"]) <= 0.025 and cylinder[True].iou > 0.975, cylinder[True]


def test_the_main_jobs_volumes_close_against_the_wall_as_a_plane():
    # Fresh seed 603's sphere stands about 60 mm before the wall, 890 mm from the camera. The segmentation's
    # background surface, a cubic in disparity, lay 6.4 mm in front of the true wall behind it (0.7 % of its
    # depth), and the volume closed over that short gap came out -6.0 % (-5.95 % with the test's calibration).
    # The wall fitted as a plane in 3D on the traced rays (recon.planar_wall_depth): -3.6 %.
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.recon import MeasureConfig
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle

    rig, calib, pose, maps, rectifier = _setup()
    matcher = Bundle.load(DEFAULT_BUNDLE).matcher
    sphere = {}
    for name, measure in (("surface", MeasureConfig(wall_plane_share=2.0)), ("plane", MeasureConfig())):
        (sphere[name],) = [r for r in scene_object_errors(603, rig, calib, pose, rectifier, matcher,
                                                          depth_models=("traced",), measure=measure)
                           if r.kind == "sphere"]
    assert sphere["surface"].errors["traced"]["volume"] < -0.05, sphere["surface"]
    assert abs(sphere["plane"].errors["traced"]["volume"]) <= 0.04, sphere["plane"]
    assert sphere["plane"].errors["traced"]["area"] == sphere["surface"].errors["traced"]["area"]  # volume only
    with pytest.raises(ValueError, match="wall_plane_band"):
        MeasureConfig(wall_plane_band=0.0)


def _main_job_errors(seed, measures):
    """{name: {kind: traced errors}} of scene ``seed`` through the main job's matcher (the shipped bundle's),
    measured with each of ``measures`` ({name: MeasureConfig})."""
    from mirrorstereo.eval.objects import scene_object_errors
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle

    rig, calib, pose, maps, rectifier = _setup()
    matcher = Bundle.load(DEFAULT_BUNDLE).matcher
    return {name: {r.kind: r.errors["traced"] for r in scene_object_errors(
        seed, rig, calib, pose, rectifier, matcher, depth_models=("traced",), measure=measure)}
        for name, measure in measures.items()}


def _only_its_area_moved(rows, kind, before, after, volume=True):
    """Between the measurements ``before`` and ``after`` of :func:`_main_job_errors`, the other kinds' errors
    are the same, and with ``volume`` so is ``kind``'s volume: the change touches ``kind``'s area only."""
    for other in {"sphere", "box", "cylinder"} - {kind}:
        assert rows[after][other] == rows[before][other], (other, rows)
    if volume:
        assert rows[after][kind]["volume"] == rows[before][kind]["volume"], rows


def test_the_main_jobs_box_takes_its_area_on_its_faces_planes():
    # Development seed 150's box: on the quadric surface its area came out -9.4 % (the quadric rounds the
    # edges where its faces meet, the rim's profile continues the front face over a narrow side face). Its
    # measured points lie on planes at right angles (recon.faces), and on those it is within 1 % (-9.4 and
    # -0.5 % with the test's calibration). The sphere and the cylinder hold no such planes and keep theirs.
    from mirrorstereo.recon import MeasureConfig

    rows = _main_job_errors(150, {"quadric": MeasureConfig(faces=None, cylinders=None),
                                  "faces": MeasureConfig(cylinders=None)})
    assert rows["quadric"]["box"]["area"] < -0.06, rows
    assert abs(rows["faces"]["box"]["area"]) <= 0.02, rows
    _only_its_area_moved(rows, "box", "quadric", "faces")


def test_the_main_jobs_cylinder_takes_its_area_on_its_fitted_cylinder():
    # Development seed 166's cylinder: on the quadric surface its area came out -10.2 % (the quadric rounds
    # the edge where the cap meets the side, the rim's profile guesses the steep side). Fitted whole, a cap
    # plane and a circle around its normal (recon.cylinders), it is within 1 % (+0.5 % with the test's
    # calibration). The sphere and the box are not cylinders and keep theirs; volumes do not change.
    from mirrorstereo.recon import MeasureConfig

    rows = _main_job_errors(166, {"faces": MeasureConfig(cylinders=None), "cylinders": MeasureConfig()})
    assert rows["faces"]["cylinder"]["area"] < -0.08, rows
    assert abs(rows["cylinders"]["cylinder"]["area"]) <= 0.02, rows
    _only_its_area_moved(rows, "cylinder", "faces", "cylinders")


def test_the_main_jobs_box_completes_a_face_without_depth_as_a_cuboid():
    # Development seed 118's box: its face at 78 degrees, seen by the left view only, is 82 % holes; the
    # planes found on its other two faces, continued over it, made it -22.3 %. Taken as a cuboid (recon.faces
    # cuboid_planes: the faces refitted at right angles, the missing one completed through their edge) -0.3 %.
    from mirrorstereo.recon import FacesConfig, MeasureConfig

    rows = _main_job_errors(118, {"planes": MeasureConfig(faces=FacesConfig(cuboid=False, wide_band_factor=0.0)),
                                  "cuboid": MeasureConfig()})
    assert rows["planes"]["box"]["area"] < -0.15, rows
    assert abs(rows["cuboid"]["box"]["area"]) <= 0.02, rows
    _only_its_area_moved(rows, "box", "planes", "cuboid")


def test_the_main_jobs_box_with_a_noisier_face_is_found_in_a_wider_band():
    # Development seed 126's box, almost face-on: too few of its points lie within the faces' band, so it fell
    # to the quadric, which rounds its edges and grows its narrow sides: +34.5 %. Searched again within 1.5
    # bands (FacesConfig.wide_band_factor) it is taken on its planes: -1.3 %.
    from mirrorstereo.recon import FacesConfig, MeasureConfig

    rows = _main_job_errors(126, {"one band": MeasureConfig(faces=FacesConfig(wide_band_factor=0.0)),
                                  "wider": MeasureConfig()})
    assert rows["one band"]["box"]["area"] > 0.2, rows
    assert abs(rows["wider"]["box"]["area"]) <= 0.03, rows
    _only_its_area_moved(rows, "box", "one band", "wider", volume=False)


def _traced_arrays_replay_the_checks_areas(folder, rows):
    """The traced model's points lie on its rays, which the arrays' folder keeps once (left_rays.npz)."""
    from mirrorstereo.check import InputError
    from mirrorstereo.eval.objects import RAYS_FILE, replay_areas

    assert sorted(p.name for p in folder.iterdir()) == [RAYS_FILE, "seed5.npz"]
    replayed = {r.kind: r.error for r in replay_areas(folder)}
    assert replayed == pytest.approx({kind: r["area"] for kind, r in rows.items()}, abs=1e-9)
    saved = dict(np.load(folder / "seed5.npz"))
    assert str(saved["depth_model"]) == "traced"
    # the same depths on the pinhole rays (arrays saved before the rays were) give other areas
    np.savez(folder / "seed6.npz", **{k: v for k, v in saved.items() if k not in ("depth_model", "rays_sha256")})
    pinhole = [r.error for r in replay_areas(folder) if r.seed == 6]
    assert max(abs(a - b) for a, b in zip(pinhole, replayed.values())) > 1e-4
    # rays of another calibration in the folder, or none, are named
    np.savez(folder / "seed7.npz", **{**saved, "rays_sha256": np.asarray("0" * 64)})
    with pytest.raises(InputError, match="seed7.npz: saved with other rays than"):
        replay_areas(folder)
    (folder / "seed7.npz").unlink()
    (folder / RAYS_FILE).unlink()
    with pytest.raises(InputError, match=f"seed5.npz: saved with the traced model, but .*{RAYS_FILE} is missing"):
        replay_areas(folder)


def test_an_object_the_watershed_does_not_find_is_counted_not_a_crash(tmp_path):
    # a segmentation that keeps no object (every marker below min_object_px): each true object is reported
    # as not found (NaN errors, IoU 0; the rows labelled by the truth still measured), the tables count it
    # outside every bound, and its picture shows only the truth
    from mirrorstereo.eval.objects import budget_table, objects_matcher, scene_object_errors, summarise
    from mirrorstereo.segment import WatershedConfig

    rig, calib, pose, maps, rectifier = _setup()
    rows = scene_object_errors(1, rig, calib, pose, rectifier, objects_matcher(calib),
                               segmentation=WatershedConfig(min_object_px=10 ** 7), pictures=tmp_path)
    assert len(rows) == 3
    for r in rows:
        assert r.iou == 0 and all(math.isnan(e) for e in r.errors["pinhole"].values())
        assert math.isnan(r.budget["measured"]["area"]) and abs(r.budget["true_labels"]["distance"]) < 0.05
    summary = summarise(rows)
    assert summary["volume"]["all"][1:3] == (0, 3) and math.isinf(summary["volume"]["all"][3])
    assert "worst: one not found" in budget_table(rows)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed1-box.png", "seed1-cylinder.png", "seed1-sphere.png"]


def test_object_picture_shows_the_blocks_areas_of_truth_and_estimate():
    # two more panels: each block's area over its footprint (viridis), red where a block counts none
    # (a depth jump), black outside the object
    from mirrorstereo.eval.objects import object_picture

    left = np.full((30, 40, 3), 128, np.uint8)
    mask = np.zeros((30, 40), bool)
    mask[10:20, 10:25] = True
    true_area = np.where(mask[:-1, :-1], 2.0, np.nan)
    estimate = true_area.copy()
    estimate[12, 12] = 0.0  # a block across a jump
    plain = object_picture(left, mask, mask, np.zeros_like(mask), margin_px=2, zoom=1)
    both = object_picture(left, mask, mask, np.zeros_like(mask), margin_px=2, zoom=1,
                          block_areas_mm2=(true_area, estimate, 1.0))
    width = plain.shape[1] // 2
    assert both.shape == (plain.shape[0], 4 * width, 3)
    truth_panel, estimate_panel = both[:, 2 * width:3 * width], both[:, 3 * width:]
    red = np.all(estimate_panel == (0, 0, 255), axis=-1)
    assert red.sum() == 1 and not np.all(truth_panel == (0, 0, 255), axis=-1).any()
    assert np.all(truth_panel[0, 0] == 0)  # outside the object
    np.testing.assert_array_equal(truth_panel[~red], estimate_panel[~red])  # the same areas elsewhere


def test_a_face_near_the_cut_makes_the_true_area_jump():
    # a box's side face at 78 degrees counts 4.8 times its footprint with the cut past 78 and none before:
    # the true area jumps by the face's share between two cuts a degree apart; a face at 70 degrees never
    from mirrorstereo.eval.objects import area_truth_jump

    labels = np.zeros((H, W), np.int32)
    labels[30:61, 40:100] = 1
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(u - CX) / F_PX, (v - CY) / F_PX, np.ones_like(u)], -1)
    for tilt_deg, jumps in ((77.5, True), (70.0, False)):
        # columns 90-99: the side face, each pixel's depth step tan(tilt) times its own pixel's width, so
        # that every block of the face is cut at the same slope
        ramp = np.clip(np.arange(W) - 90, 0, 10)[None, :]
        z = 800.0 * (1 + np.tan(math.radians(tilt_deg)) / F_PX) ** ramp * np.ones((H, 1))
        points = rays * z[..., None]
        jump = area_truth_jump(points, labels, (F_PX, F_PX))[1]
        face = triangle_areas(points, (F_PX, F_PX), 89.9)[30:60, 90:99].sum()
        total = triangle_areas(points, (F_PX, F_PX), 89.9)[30:60, 40:99].sum()
        if jumps:
            assert jump == pytest.approx(face / total, rel=0.05), (jump, face / total)
        else:
            assert jump < 1e-9


def test_conditioning_splits_the_hits_by_the_truths_jump():
    from mirrorstereo.eval.objects import ObjectErrors, conditioning, conditioning_table

    def row(kind, area_error, jump):
        return ObjectErrors(0, kind, 500.0, {}, {}, {"measured": {"area": area_error}}, 1.0, {}, jump)

    rows = [row("box", 0.01, 0.0), row("box", 0.2, 0.3), row("box", 0.04, 0.06), row("sphere", 0.06, 0.015),
            row("sphere", 0.03, 0.03), row("cylinder", math.nan, 0.01), row("cylinder", 0.0, math.nan)]
    counts = conditioning(rows)
    assert counts["< 2 %"] == {"all": (1, 3), "sphere": (0, 1), "box": (1, 1), "cylinder": (0, 1)}
    assert counts["2-5 %"] == {"all": (1, 1), "sphere": (1, 1)}
    assert counts[">= 5 %"] == {"all": (1, 2), "box": (1, 2)}
    assert counts["unknown"] == {"all": (1, 1), "cylinder": (1, 1)}
    table = conditioning_table(rows)
    assert "| >= 5 % | 1/2 | - | 1/2 | - |" in table and table.count("\n") == 5


def test_band_what_if_counts_objects_with_one_band_exact_and_with_one_band_alone():
    # two objects whose bands cancel (+6 % faces, -6 % rims: the total is inside 5 %) and one whose rims
    # alone are wrong (-8 %): with the rims exact the first two fall out and the third comes in; the rims
    # alone put all three out
    from mirrorstereo.eval.objects import ObjectErrors, band_what_if, band_what_if_table, slope_bands

    def row(kind, errors):
        bands = {name: {"share": 0.2, "error": errors.get(name, 0.0)} for name in slope_bands()}
        total = sum(b["error"] for b in bands.values())
        return ObjectErrors(0, kind, 500.0, {}, {}, {"true_labels": {"area": total}}, 1.0, bands)

    rows = [row("sphere", {"0-40": 0.06, "70-90": -0.06}), row("cylinder", {"0-40": 0.06, "70-90": -0.06}),
            row("sphere", {"70-90": -0.08})]
    counts = band_what_if(rows)
    assert counts["70-90"]["all"] == (1, 0, 3)  # exact: +6, +6, 0; alone: -6, -6, -8
    assert counts["0-40"]["all"] == (0, 1, 3)   # exact: -6, -6, -8; alone: +6, +6, 0
    assert counts["40-60"]["all"] == (2, 3, 3)  # a band without error: the totals as they are; alone 0
    assert counts["70-90"]["sphere"] == (1, 0, 2) and "box" not in counts["70-90"]
    table = band_what_if_table(rows)
    assert "| 70-90 | exact 1/3, alone 0/3 | exact 1/2, alone 0/2 | - | exact 0/1, alone 0/1 |" in table
