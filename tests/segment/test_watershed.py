"""Object identification: background fit, markers and watershed, IoU scoring, and rendered scenes."""


import numpy as np
import pytest

from mirrorstereo.check import ValueRangeError
from mirrorstereo.match import Disparity, MatcherConfig
from mirrorstereo.segment import (
    NO_DATA,
    WatershedConfig,
    fit_background_surface,
    match_objects,
    refit_background_surface,
    segment_objects,
    segmentation_for,
    view_data_mask,
)
from tests.conftest import calibrated_chain

H, W = 90, 130  # H != W so a swapped axis shows


def _wall(seed=0, shape=(H, W)):
    """A textured grey wall image and its disparity: a gentle slope, as a tilted wall gives."""
    rng = np.random.default_rng(seed)
    image = rng.integers(90, 170, (*shape, 3), dtype=np.uint8)
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float32)
    return image, 12.0 + 0.02 * u - 0.01 * v


def _paint(image, disparity, rows, cols, colour, disparity_px):
    image[rows, cols] = colour
    disparity[rows, cols] = disparity_px


def test_background_plane_is_recovered_under_objects_in_front():
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    disparity = 8.0 + 0.03 * u + 0.05 * v
    disparity[10:60, 20:90] += 20.0  # a large object: 30 % of the pixels
    disparity[70:80, 100:120] -= 0.0
    surface = fit_background_surface(disparity, np.ones((H, W), bool), order=1)
    np.testing.assert_allclose(surface.evaluate((H, W)), 8.0 + 0.03 * u + 0.05 * v, atol=1e-3)
    assert surface.inlier_fraction == pytest.approx(1 - 50 * 70 / (H * W), abs=1e-6)


def test_background_prefers_the_far_surface_over_a_large_front_face():
    # a front face covering 55 % of the view still leaves the wall behind it: nothing may lie behind the
    # background, so the face (which has the whole wall behind it) loses
    disparity = np.full((H, W), 10.0, np.float32)
    disparity[:, : int(0.55 * W)] = 30.0
    surface = fit_background_surface(disparity, np.ones((H, W), bool), order=2)
    assert np.allclose(surface.evaluate((H, W)), 10.0, atol=1e-3)


def test_background_refit_on_the_background_pixels_follows_a_cubic_wall():
    # a cubic wall a quadratic cannot follow (0.34 px off at worst), an object 15 px in front: refitted
    # on the pixels outside the object at order 3, the wall is exact (float32 disparities: 1e-4 px)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    un, vn = (u - W / 2) / W, (v - H / 2) / W
    wall = (20 + 3 * un - 2 * vn + 4 * un * un + 6 * vn ** 3 + 5 * un ** 3).astype(np.float32)
    disparity = wall.copy()
    disparity[30:60, 40:80] += 15
    quadratic = fit_background_surface(disparity, np.ones((H, W), bool), order=2)
    assert np.abs(quadratic.evaluate((H, W)) - wall).max() > 0.1
    background = np.ones((H, W), bool)
    background[30:60, 40:80] = False
    cubic = refit_background_surface(quadratic, disparity, background, order=3)
    assert cubic.order == 3 and cubic.coefficients.shape == (10,) and cubic.inlier_fraction == 1.0
    np.testing.assert_allclose(cubic.evaluate((H, W)), wall, atol=1e-4)
    # too few pixels to refit: the surface comes back as it was
    assert refit_background_surface(quadratic, disparity, np.zeros((H, W), bool)) is quadratic
    with pytest.raises(ValueRangeError):
        refit_background_surface(quadratic, disparity, background, order=4)


def test_background_refit_on_pixels_along_one_row_still_follows_that_row():
    # a cubic in u and v fitted on one row only: its v terms are free (a singular normal matrix), and the
    # least squares must still give a finite surface through that row's disparities
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    un, vn = (u - W / 2) / W, (v - H / 2) / W
    wall = (20 + 3 * un - 2 * vn + 5 * un ** 3).astype(np.float32)
    plane = fit_background_surface(wall, np.ones((H, W), bool), order=1)
    row = np.zeros((H, W), bool)
    row[40] = True
    cubic = refit_background_surface(plane, wall, row, order=3)
    assert cubic.order == 3 and np.all(np.isfinite(cubic.coefficients))
    np.testing.assert_allclose(cubic.evaluate((H, W))[40], wall[40], atol=1e-4)


def test_watershed_lines_go_to_the_side_whose_colour_they_share():
    # a flat red square on a textured wall with exact disparities: the watershed's line along its
    # outline takes the square's or the wall's label by colour, so the footprint is the square's (1200 px
    # here; giving the whole line to the wall left 1147, 53 short)
    image, disparity = _wall(3)
    _paint(image, disparity, slice(30, 60), slice(40, 80), (40, 40, 220), 25.0)
    seg = segment_objects(image, Disparity(disparity, np.ones((H, W), bool)))
    assert seg.count == 1 and abs(int((seg.labels == 1).sum()) - 30 * 40) <= 8


def test_background_fit_needs_data():
    assert fit_background_surface(np.zeros((H, W), np.float32), np.zeros((H, W), bool)) is None


def test_two_objects_touching_in_the_image_stay_two_and_no_data_is_marked():
    image, disparity = _wall()
    _paint(image, disparity, slice(20, 60), slice(20, 60), (40, 40, 220), 30.0)
    _paint(image, disparity, slice(25, 65), slice(60, 100), (220, 60, 40), 22.0)  # adjacent, 8 px farther
    truth = np.zeros((H, W), int)
    truth[20:60, 20:60] = 1
    truth[25:65, 60:100] = 2
    data = np.ones((H, W), bool)
    data[:, -8:] = False
    image[:, -8:] = 0
    seg = segment_objects(image, Disparity(disparity, np.ones((H, W), bool)), data_mask=data)
    assert seg.count == 2
    score = match_objects(seg.labels, truth)
    assert score.iou.min() > 0.85 and score.unmatched == 0
    assert np.all(seg.labels[:, -8:] == NO_DATA) and seg.labels.dtype == np.int32
    assert seg.labels[5, 5] == 0


def test_holes_next_to_an_object_are_flooded_not_marked_background():
    # the object's left limb has no disparity (the right view cannot see it): the watershed must give it
    # to the object by colour instead of the wall's filled disparity giving it to the background
    image, disparity = _wall(1)
    _paint(image, disparity, slice(20, 70), slice(30, 80), (40, 200, 40), 35.0)
    valid = np.ones((H, W), bool)
    valid[20:70, 22:36] = False  # the occlusion band plus 6 px of the object's own limb
    truth = np.zeros((H, W), int)
    truth[20:70, 30:80] = 1
    seg = segment_objects(image, Disparity(disparity, valid))
    assert match_objects(seg.labels, truth).mean_iou > 0.9


def test_a_background_frame_finds_objects_the_matcher_missed():
    background, disparity = _wall(2)
    image = background.copy()
    image[30:60, 40:80] = (30, 30, 200)
    valid = np.ones((H, W), bool)
    valid[30:60, 40:80] = False  # no disparity on the object at all
    truth = np.zeros((H, W), int)
    truth[30:60, 40:80] = 1
    without = segment_objects(image, Disparity(disparity, valid))
    with_bg = segment_objects(image, Disparity(disparity, valid), background_bgr=background)
    assert without.count == 0
    assert with_bg.count == 1 and match_objects(with_bg.labels, truth).mean_iou > 0.9


def test_all_black_view_has_no_data_and_no_objects():
    black = np.zeros((H, W, 3), np.uint8)
    seg = segment_objects(black, Disparity(np.zeros((H, W), np.float32), np.zeros((H, W), bool)))
    assert seg.count == 0 and seg.background is None and np.all(seg.labels == NO_DATA)
    assert not view_data_mask(black).any()


def test_view_data_mask_keeps_dark_pixels_inside_the_view():
    image = np.zeros((H, W, 3), np.uint8)
    image[10:80, 10:120] = 120
    image[40:45, 50:55] = 0  # a black patch of texture inside the view
    mask = view_data_mask(image)
    assert mask[42, 52] and not mask[5, 5] and mask.sum() == 70 * 110


def test_match_objects_is_one_to_one_and_counts_false_positives():
    truth = np.array([[1, 1, 0, 2, 2, 0, 0]])
    labels = np.array([[5, 5, 0, 3, 0, 7, 7]])
    score = match_objects(labels, truth)
    assert score.truth_ids.tolist() == [1, 2] and score.assignment.tolist() == [5, 3]
    np.testing.assert_allclose(score.iou, [1.0, 0.5])
    assert score.unmatched == 1 and score.mean_iou == pytest.approx(0.75)
    assert match_objects(np.zeros((1, 7), int), truth).iou.tolist() == [0.0, 0.0]


@pytest.mark.parametrize("field, value", [("background_order", 3), ("foreground_px", 0.5),
                                          ("min_object_px", -1), ("smooth_px", -1.0), ("refit_order", 4),
                                          ("occlusion_margin_px", -1.0), ("grabcut_iterations", -1),
                                          ("grabcut_margin_px", 1.5), ("grabcut_core_open_px", -1),
                                          ("shading_invariant_in_front_px", 2.5), ("bridge_holes_px", -1)])
def test_config_rejects_values_that_cannot_work(field, value):
    with pytest.raises(ValueError, match=field):
        WatershedConfig(**{field: value})


def test_occlusion_band_is_the_disparity_step_wide_from_the_wall_side():
    from mirrorstereo.segment.watershed import _occlusion_band

    config = WatershedConfig(occlusion_margin_px=2.0)
    d = np.full((3, 40), 10.0, np.float32)
    d[:, 25:] = 20.0  # an object 10 px nearer than the wall from column 25
    measured = np.ones((3, 40), bool)
    measured[0, 10:25] = False  # row 0: a 15 px run, the 10 px band then 5 px of the object's limb
    measured[1, 17:25] = False  # row 1: an 8 px run cannot hold a 10 px band
    measured[2, 10:25] = False
    near = d - 10.0
    near[2, 9] = 5.0  # row 2: the run starts on another object, not on the wall
    band = _occlusion_band(d, measured, near, config)
    assert np.flatnonzero(band[0]).tolist() == list(range(10, 18))  # 10 px less the 2 px margin
    assert not band[1].any() and not band[2].any()


def test_occlusion_band_over_a_one_pass_ramp():
    # a one-pass matcher measures the object's first pixels after the band on a ramp (14, 16, 18, then
    # its 20 px): the ramp's first pixel sizes the band 4 px wide, its top (within occlusion_ramp_px) 10 px
    from mirrorstereo.segment.watershed import _occlusion_band

    d = np.full((2, 40), 10.0, np.float32)
    d[:, 20:23] = (14.0, 16.0, 18.0)
    d[:, 23:] = 20.0
    measured = np.ones((2, 40), bool)
    measured[0, 10:20] = False  # a 10 px run: the whole band
    measured[1, 14:20] = False  # a 6 px run, shorter than its 10 px band: the ramp covers the rest
    near = d - 10.0
    narrow = _occlusion_band(d, measured, near, WatershedConfig(occlusion_margin_px=2.0))
    ramped = _occlusion_band(d, measured, near, WatershedConfig(occlusion_margin_px=2.0, occlusion_ramp_px=7))
    assert np.flatnonzero(narrow[0]).tolist() == [10, 11] and np.flatnonzero(narrow[1]).tolist() == [14, 15]
    assert np.flatnonzero(ramped[0]).tolist() == list(range(10, 18))
    assert np.flatnonzero(ramped[1]).tolist() == list(range(14, 20))


def test_segmentation_for_a_matcher_ramps_only_without_a_second_pass():
    one_pass = MatcherConfig("sgm", 32, lr_tolerance_px=float("inf"))
    assert segmentation_for(one_pass).occlusion_ramp_px > 1
    assert segmentation_for(MatcherConfig("sgm", 32)).occlusion_ramp_px == 0
    assert segmentation_for(one_pass, WatershedConfig(edge_px=4.0)).edge_px == 4.0  # the rest is kept



def _smooth_noise(rng, shape, sigma_px=2.0):
    import cv2

    noise = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), sigma_px)
    return (noise - noise.mean()) / noise.std()


def test_grabcut_gives_an_object_its_shaded_side_face_and_not_the_wall():
    # a box whose side face (columns 30-39, the box's colours in shade) the right view cannot see: it is a
    # hole with the band before it, and the label holds the front face only, as the flooding leaves it
    # when it stops at the crease. GrabCut's colour models give the face back, and no wall.
    import cv2

    from mirrorstereo.segment.watershed import _refine_by_colour

    rng = np.random.default_rng(3)
    wall = np.array([150, 110, 90]) + 25 * _smooth_noise(rng, (H, W))[..., None]  # bluish grey, BGR
    face = np.array([60, 200, 210]) * (0.75 + 0.15 * _smooth_noise(rng, (H, W)))[..., None]  # yellow
    image = wall.copy()
    image[20:70, 40:90] = face[20:70, 40:90]
    image[20:70, 30:40] = 0.7 * face[20:70, 30:40]
    image = np.clip(image, 0, 255).astype(np.uint8)
    labels = np.zeros((H, W), np.int32)
    labels[20:70, 40:90] = 1
    measured = np.ones((H, W), bool)
    measured[20:70, 22:40] = False  # the band and the side face
    near = np.where(labels > 0, 20.0, 0.0).astype(np.float32)
    refined = _refine_by_colour(image, labels, measured, near, WatershedConfig())
    assert (refined[20:70, 30:40] == 1).mean() > 0.95  # the side face
    assert np.all(refined[20:70, 40:90] == 1)  # the front face stays
    assert np.all(refined[:, :30] == 0) and np.all(refined[:, 90:] == 0) and np.all(refined[:20] == 0)
    cv2.setRNGSeed(99)  # GrabCut's k-means draws on OpenCV's global generator: the result must not
    cv2.randu(np.zeros(8), 0, 1)
    np.testing.assert_array_equal(_refine_by_colour(image, labels, measured, near, WatershedConfig()), refined)
    # nothing measured in front of the wall: no sure object to model, the label is left as it is
    np.testing.assert_array_equal(_refine_by_colour(image, labels, measured, np.zeros_like(near), WatershedConfig()),
                                  labels)


def _shadowed_box(seed, front=(40, 90), side=(34, 40)):
    """(H, W, 3) uint8: a lit olive box face (rows 20-69, columns ``front``) with its side face at 60 % of its
    brightness (columns ``side``) on a mottled pink wall, the colours of held-out seed 245."""
    rng = np.random.default_rng(seed)
    image = np.array([146, 146, 188]) * (1 + 0.2 * _smooth_noise(rng, (H, W)))[..., None]  # BGR
    face = np.array([81, 119, 126]) * (1.4 + 0.2 * _smooth_noise(rng, (H, W)))[..., None]
    image[20:70, slice(*front)] = face[20:70, slice(*front)]
    image[20:70, slice(*side)] = 0.6 * face[20:70, slice(*side)]
    return np.clip(image + rng.normal(0, 1, image.shape), 0, 255).astype(np.uint8)


def _shadowed_side_face(seed):
    """:func:`_shadowed_box` and its disparity: the band the box hides from the right view, the side face and
    the limb are matcher holes (columns 16-41), as the occlusion geometry makes them."""
    disparity = np.full((H, W), 12.0, np.float32)
    disparity[20:70, 40:90] = 30.0
    valid = np.ones((H, W), bool)
    valid[20:70, 16:42] = False  # 18 px of band (30 - 12), the side face, 2 px of limb
    return _shadowed_box(seed), Disparity(disparity, valid)


def test_the_shading_invariant_cut_gives_a_box_its_face_in_shadow():
    # GrabCut on the view's colours gives the shadowed face to the mottled wall; in chromaticity it is the
    # box's. Over eight seeded scenes the second cut (shading_invariant_holes) must bring the face back in
    # most, and neither cut may take any wall.
    wall = np.ones((H, W), bool)
    wall[20:70, 34:90] = False
    taken = {False: 0, True: 0}
    for seed in range(8):
        image, disparity = _shadowed_side_face(seed)
        for invariant in (False, True):
            labels = segment_objects(image, disparity, WatershedConfig(shading_invariant_holes=invariant)).labels
            taken[invariant] += int((labels[20:70, 34:40] == 1).mean() > 0.9)
            assert not (labels[wall] > 0).any(), (seed, invariant)
    assert taken[False] <= 2 and taken[True] >= 6, taken


def test_holes_that_start_as_object_let_a_wide_face_in_shadow_back():
    # A 12 px side face with no disparity, beside 18 px of the band the box hides from the right view: with
    # the holes starting as wall, GrabCut's first wall model learns the face's colours and keeps it.
    from mirrorstereo.segment.watershed import _refine_by_colour, shading_invariant

    labels = np.zeros((H, W), np.int32)
    labels[20:70, 60:110] = 1  # the front face, as the flooding leaves it
    measured = np.ones((H, W), bool)
    measured[20:70, 30:62] = False  # band, side face (48-59), limb
    near = np.where(labels > 0, 18.0, 0.0).astype(np.float32)
    wall = np.ones((H, W), bool)
    wall[20:70, 48:110] = False
    taken = {False: 0, True: 0}
    for seed in range(8):
        image = shading_invariant(_shadowed_box(seed, front=(60, 110), side=(48, 60)))
        for probable in (False, True):
            out = _refine_by_colour(image, labels, measured, near, WatershedConfig(), holes_probable=probable)
            taken[probable] += int((out[20:70, 48:60] == 1).mean() > 0.9)
            assert np.all(out[20:70, 60:110] == 1) and not (out[wall] > 0).any(), (seed, probable)
    assert taken[False] <= 2 and taken[True] >= 7, taken


def _creased_box(seed):
    """A box seen over its crease: a side face in shadow whose disparity rises 25 -> 30 px (columns 20-49) and
    a lit front face at 30 px (columns 50-89), rows 20-69, on a textured wall; the matcher left a 4 px run of
    holes across the crease every fourth row, each enclosed by the box's measured pixels."""
    image, disparity = _wall(seed)
    cols = np.arange(20, 50, dtype=np.float32)
    _paint(image, disparity, slice(20, 70), slice(20, 50), (60, 80, 40), 25.0 + 5.0 * (cols - 20) / 30)
    _paint(image, disparity, slice(20, 70), slice(50, 90), (110, 150, 70), 30.0)
    valid = np.ones((H, W), bool)
    valid[22:68:4, 48:52] = False
    return image, Disparity(disparity, valid)


def test_short_enclosed_holes_across_a_crease_do_not_split_an_object():
    # The 2 px foreground erosion widens each run of holes to 5 rows: stacked every fourth row they cut the
    # sure foreground in two, and without the bridges the box becomes two objects (fresh seed 399's box).
    truth = np.zeros((H, W), int)
    truth[20:70, 20:90] = 1
    for seed in range(3):
        image, disparity = _creased_box(seed)
        assert segment_objects(image, disparity, WatershedConfig(bridge_holes_px=0)).count == 2
        seg = segment_objects(image, disparity)
        assert seg.count == 1 and match_objects(seg.labels, truth).mean_iou > 0.95, seed


def test_a_gap_of_holes_between_two_objects_at_one_depth_is_no_bridge():
    # Two boxes side by side at one depth, 4 px apart: the right view sees other parts of the wall through the
    # gap, so it is holes from top to bottom, as short as a crease's runs; but the holes run out onto the
    # wall above and below the boxes, and the boxes stay two.
    truth = np.zeros((H, W), int)
    truth[20:70, 20:48], truth[20:70, 52:90] = 1, 2
    for seed in range(3):
        image, disparity = _wall(seed)
        _paint(image, disparity, slice(20, 70), slice(20, 48), (60, 80, 40), 30.0)
        _paint(image, disparity, slice(20, 70), slice(52, 90), (110, 150, 70), 30.0)
        valid = np.ones((H, W), bool)
        valid[20:70, 48:52] = False
        seg = segment_objects(image, Disparity(disparity, valid))
        assert seg.count == 2 and match_objects(seg.labels, truth).iou.min() > 0.9, seed


# ------------------------------------------------------------------------------------------------
# Rendered scenes through the default rig and its calibration (made by the calibrate stage).

def _setup():
    return calibrated_chain("default")


def _scene_iou(seed):
    from mirrorstereo.eval.truth import rectified_truth
    from mirrorstereo.recon import max_disparity_px, reconstruct_frame
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render

    rig, calib, pose, maps, rectifier = _setup()
    frame = render(rig, random_object_scene(seed, rig), RenderOptions(supersample=2, noise_sigma=1.0))
    matcher = MatcherConfig("sgm", max_disparity_px=max_disparity_px(calib, near_mm=400.0))
    result = reconstruct_frame(frame.image, calib, matcher, rectifier, rig)
    truth = rectified_truth(frame.points_mm, frame.object_id, calib, maps[0], pose)
    return match_objects(result.labels, truth.object_id.astype(np.int32))


def test_rendered_scenes_mean_iou():
    # acceptance: mean IoU >= 0.85 against the simulator's object ids. Three seeds here for time; over
    # seeds 0-19 (61 objects) the mean is 0.968, the worst object 0.89 (see the report)
    scores = [_scene_iou(seed) for seed in (0, 3, 7)]
    ious = np.concatenate([s.iou for s in scores])
    assert ious.mean() >= 0.85, ious
    assert sum(s.unmatched for s in scores) <= 1


def test_occlusion_band_keeps_the_wall_an_object_hides_from_the_right_view():
    # seed 6 (a sphere, a box, a cylinder), the watershed's labels alone (no GrabCut): without the band,
    # 526 wall pixels the right view cannot see flood into the objects (the sphere's volume +4.5 %); with
    # it 342, and one object pixel more is lost. GrabCut after it (the default) takes the leak to 131
    # and the wall in objects from 421 to 189 pixels, for 21 object pixels more lost (137 -> 158)
    from mirrorstereo.eval.truth import rectified_truth
    from mirrorstereo.recon import max_disparity_px, reconstruct_frame
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.rig_pairs import occluded_in_right

    rig, calib, pose, maps, rectifier = _setup()
    scene = random_object_scene(6, rig, kinds=("sphere", "box", "cylinder"))
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=1.0))
    matcher = MatcherConfig("sgm", max_disparity_px=max_disparity_px(calib, near_mm=400.0))
    result = reconstruct_frame(frame.image, calib, matcher, rectifier, rig)
    left = rectified_truth(frame.points_mm, frame.object_id, calib, maps[0], pose)
    right = rectified_truth(frame.points_mm, frame.object_id, calib, maps[1], pose)
    hidden_wall = occluded_in_right(left.disparity_px, right.disparity_px) & (left.object_id == 0)
    leaked, lost, wall = {}, {}, {}
    configs = {False: WatershedConfig(occlusion_band=False, grabcut_iterations=0),
               True: WatershedConfig(occlusion_band=True, grabcut_iterations=0), "grabcut": WatershedConfig()}
    for key, config in configs.items():
        labels = segment_objects(result.left_bgr, result.disparity, config).labels
        leaked[key] = int((hidden_wall & (labels > 0)).sum())
        lost[key] = int(((left.object_id > 0) & (labels == 0)).sum())
        wall[key] = int(((left.object_id == 0) & (labels > 0)).sum())
    assert leaked[False] > 300, leaked  # the scene does leak without the band
    assert leaked[True] < 0.75 * leaked[False], leaked
    assert lost[True] <= 1.05 * lost[False], lost
    assert leaked["grabcut"] < 0.5 * leaked[True] and wall["grabcut"] < 0.6 * wall[True], (leaked, wall)
    assert lost["grabcut"] <= 1.25 * lost[True], lost


def test_occlusion_ramp_keeps_the_wall_a_one_pass_matcher_ramps_an_object_into():
    # the bundle's one-pass edge SGM on seed 5: its box's disparity ramps down into the band the box
    # hides from the right view; without the ramp setting 782 of those wall pixels end up in objects, with
    # it 480, for 23 object pixels more lost (73 -> 96), the watershed's labels alone. GrabCut after it
    # (the default): 184 leaked, 51 lost
    import dataclasses

    from mirrorstereo.eval.truth import rectified_truth
    from mirrorstereo.recon import max_disparity_px, reconstruct_frame
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle
    from mirrorstereo.sim.random_scene import random_object_scene
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.rig_pairs import occluded_in_right

    rig, calib, pose, maps, rectifier = _setup()
    matcher = dataclasses.replace(Bundle.load(DEFAULT_BUNDLE).matcher,
                                  max_disparity_px=max_disparity_px(calib, near_mm=400.0))
    assert segmentation_for(matcher).occlusion_ramp_px > 1  # the main job's matcher is one-pass
    scene = random_object_scene(5, rig, kinds=("sphere", "box", "cylinder"))
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=1.0))
    result = reconstruct_frame(frame.image, calib, matcher, rectifier, rig)
    left = rectified_truth(frame.points_mm, frame.object_id, calib, maps[0], pose)
    right = rectified_truth(frame.points_mm, frame.object_id, calib, maps[1], pose)
    hidden_wall = occluded_in_right(left.disparity_px, right.disparity_px) & (left.object_id == 0)
    leaked, lost = {}, {}
    ramps = (0, segmentation_for(matcher).occlusion_ramp_px)
    for ramp in ramps:
        labels = segment_objects(result.left_bgr, result.disparity,
                                 WatershedConfig(occlusion_ramp_px=ramp, grabcut_iterations=0)).labels
        leaked[ramp] = int((hidden_wall & (labels > 0)).sum())
        lost[ramp] = int(((left.object_id > 0) & (labels == 0)).sum())
    none, ramped = ramps
    assert leaked[none] > 600, leaked  # the scene does leak without it
    assert leaked[ramped] < 0.75 * leaked[none], leaked
    assert leaked[none] - leaked[ramped] > 3 * (lost[ramped] - lost[none]), (leaked, lost)
    labels = segment_objects(result.left_bgr, result.disparity, segmentation_for(matcher)).labels  # with GrabCut
    assert int((hidden_wall & (labels > 0)).sum()) < 0.5 * leaked[ramped], leaked
    assert int(((left.object_id > 0) & (labels == 0)).sum()) <= lost[ramped], lost
