"""Every matcher on the synthetic layered scene: accuracy, occlusion handling, sub-pixel, input errors."""

import cv2
import numpy as np
import pytest

from mirrorstereo.check import InputError, ShapeError
from mirrorstereo.match import Disparity, GraphCutConfig, MatcherConfig, graphcut, match, sad, sgm, ssd

# Window sizes: 5 px for the window matchers and SGBM (small against the 24 x 32 rectangle), 3 px for
# the graph cut's data term (its smoothness term does the rest).
WINDOWS = {"sad": 5, "ssd": 5, "sgm": 5, "graphcut": 3}
NAMES = list(WINDOWS)


def _config(name, **kwargs):
    return MatcherConfig(name, max_disparity_px=16, window_size_px=WINDOWS[name], **kwargs)


@pytest.fixture(scope="module")
def results(scene):
    return {name: match(scene.left_bgr, scene.right_bgr, _config(name)) for name in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_output_convention(results, scene, name):
    result = results[name]
    assert isinstance(result, Disparity)
    assert result.disparity_px.dtype == np.float32 and result.disparity_px.shape == scene.gt_px.shape
    assert result.valid.dtype == np.bool_ and result.valid.shape == scene.gt_px.shape
    assert np.all(result.disparity_px[result.valid] >= 0)


@pytest.mark.parametrize("name", NAMES)
def test_recovers_disparity_on_non_occluded_pixels(results, scene, name):
    result = results[name]
    visible = ~scene.occluded
    error = np.abs(result.disparity_px - scene.gt_px)
    # The true disparities are integers, so the winner is exact and the parabola moves it by < 0.5 px.
    # 5 % of the visible pixels may miss: windows straddling the rectangle's vertical edges take the
    # foreground's disparity ("fattening", about a window radius per edge: 2 %), plus SGBM's speckles.
    assert np.mean(error[visible] <= 0.5) >= 0.95
    # Most visible pixels must also survive the left-right check.
    assert np.mean(result.valid[visible]) >= 0.95


@pytest.mark.parametrize("name", NAMES)
def test_left_right_check_invalidates_the_occluded_band(results, scene, name):
    # The band beside the rectangle has no match in the right view: whatever a matcher guesses there,
    # the right view's disparity at the guessed match disagrees. Allow 15 % to slip through where a
    # wrong guess happens to be consistent (SGBM passes ~88 %, the others > 90 %).
    assert np.mean(~results[name].valid[scene.band]) >= 0.85


@pytest.mark.parametrize("name", NAMES)
def test_valid_pixels_are_mostly_right(results, scene, name):
    error = np.abs(results[name].disparity_px - scene.gt_px)
    # What survives the check should be trustworthy: at most 2 % of all pixels valid but off by > 1 px
    # (observed: < 1 %, at the rectangle's corners).
    assert np.mean(results[name].valid & (error > 1.0)) <= 0.02


@pytest.mark.parametrize("name", NAMES)
def test_subpixel_disparity(name):
    # A smooth texture shifted by a fractional 3.25 px (cubic interpolation), constant disparity.
    rng = np.random.default_rng(5)
    height, width, shift = 40, 90, 3.25
    texture = cv2.GaussianBlur(rng.integers(0, 256, (height, width + 20, 3), dtype=np.uint8), (0, 0), 1.5)
    left = np.ascontiguousarray(texture[:, 10:10 + width])
    right = cv2.warpAffine(texture, np.float32([[1, 0, 10 + shift], [0, 1, 0]]), (width, height),
                           flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)  # right(x) = texture(x + 10 + d)
    result = match(left, right, MatcherConfig(name, 10, window_size_px=7 if name in ("sad", "ssd") else 5))
    inner = (slice(None), slice(15, -5))  # away from the no-match left border and the warp's right edge
    error = np.abs(result.disparity_px[inner][result.valid[inner]] - shift)
    # Integer disparities alone would be off by 0.25 px everywhere. Observed 90th percentiles: SSD and
    # graph cut 0.05-0.06 px, SAD 0.09 px (a parabola fitted to SAD's V-shaped cost is biased toward
    # integers), SGBM 0.13 px (its own interpolation and 1/16 px fixed point).
    assert np.percentile(error, 90) <= 0.2


def test_matcher_functions_agree_with_match(results, scene):
    for name, function in (("sad", sad), ("ssd", ssd), ("sgm", sgm), ("graphcut", graphcut)):
        direct = function(scene.left_bgr, scene.right_bgr, _config(name))
        np.testing.assert_array_equal(direct.disparity_px, results[name].disparity_px)
        np.testing.assert_array_equal(direct.valid, results[name].valid)


@pytest.mark.parametrize("name", NAMES)
def test_infinite_tolerance_keeps_every_estimate(scene, name):
    unchecked = match(scene.left_bgr, scene.right_bgr, _config(name, lr_tolerance_px=float("inf")))
    checked = match(scene.left_bgr, scene.right_bgr, _config(name))
    assert np.all(unchecked.valid >= checked.valid)  # the check only removes pixels
    if name != "sgm":  # SGBM's uniqueness and speckle filters still remove some; the others guess everywhere
        assert unchecked.valid.all()


def test_window_matchers_have_no_estimate_left_of_the_smallest_disparity(scene):
    result = match(scene.left_bgr, scene.right_bgr, MatcherConfig("sad", 16, min_disparity_px=6))
    assert not result.valid[:, :6].any()  # x < min disparity: every candidate match is off the image


def test_sgm_estimates_the_border_band_sgbm_leaves_empty(scene):
    # Plain StereoSGBM has no value in its first minDisparity + numDisparities columns (here 16); the
    # padding in sgm() gives the visible ones (x >= 4 px, the background disparity) an estimate.
    result = match(scene.left_bgr, scene.right_bgr, _config("sgm"))
    band = (slice(None), slice(6, 16))
    assert np.mean(result.valid[band]) >= 0.9
    assert np.mean(np.abs(result.disparity_px[band] - scene.d_back)[result.valid[band]] <= 0.5) >= 0.95


def _one_pass(**kwargs):
    from mirrorstereo.match import SgmConfig

    return _config("sgm", lr_tolerance_px=float("inf"), sgm=SgmConfig(mode="sgbm_3way", disp12_max_diff=1), **kwargs)


def test_one_pass_sgm_drops_matches_onto_the_right_views_missing_data(scene):
    # Rectification writes 0 where a view has no data; SGBM's one-pass check cannot see it (the second pass
    # did: the right view's own disparity is missing there). Blank the right view from column 70 on.
    right = scene.right_bgr.copy()
    right[:, 70:] = 0
    result = match(scene.left_bgr, right, _one_pass())
    x = np.arange(scene.gt_px.shape[1])[None, :] - result.disparity_px
    assert not result.valid[x >= 70 - 2].any()  # the match's 5 px window touches the blank columns
    from mirrorstereo.match.semiglobal import create_sgbm, from_fixed_point, _compute_padded

    config = _one_pass()
    raw, has = from_fixed_point(_compute_padded(create_sgbm(config), scene.left_bgr, right, config), 0)
    assert has[np.arange(scene.gt_px.shape[1])[None, :] - raw >= 70 - 2].mean() > 0.5  # what SGBM alone keeps
    # elsewhere the one pass keeps its estimates, and they are right
    keep = (x < 70 - 2) & ~scene.occluded
    assert result.valid[keep].mean() >= 0.9
    assert np.mean(np.abs(result.disparity_px - scene.gt_px)[keep & result.valid] <= 0.5) >= 0.95


def test_one_pass_sgm_keeps_the_border_band(scene):
    # a match past the image's left edge is not off the view's data: the padded band keeps its estimates
    result = match(scene.left_bgr, scene.right_bgr, _one_pass())
    band = (slice(None), slice(6, 16))
    assert np.mean(result.valid[band]) >= 0.9


def test_graphcut_potts(scene):
    config = MatcherConfig("graphcut", 16, window_size_px=3, graphcut=GraphCutConfig(smoothness="potts"))
    result = match(scene.left_bgr, scene.right_bgr, config)
    assert np.mean(np.abs(result.disparity_px - scene.gt_px)[~scene.occluded] <= 0.5) >= 0.95


def test_input_errors(scene):
    config = _config("sad")
    with pytest.raises(ShapeError, match="right_bgr"):
        match(scene.left_bgr, scene.right_bgr[:, :-1], config)
    with pytest.raises(ShapeError, match="left_bgr"):
        match(scene.left_bgr[:, :, 0], scene.right_bgr[:, :, 0], config)
    with pytest.raises(InputError, match="uint8"):
        match(scene.left_bgr.astype(np.float32), scene.right_bgr.astype(np.float32), config)
    with pytest.raises(InputError, match="width"):
        match(scene.left_bgr[:, :16], scene.right_bgr[:, :16], config)


def test_check_left_right_gives_a_one_pass_matcher_the_second_pass(scene):
    from mirrorstereo.match import check_left_right

    one_pass = match(scene.left_bgr, scene.right_bgr, _one_pass())
    checked = check_left_right(scene.left_bgr, scene.right_bgr, one_pass, _one_pass(), tol_px=1.0)
    # the values stay, the check only takes pixels away
    np.testing.assert_array_equal(checked.disparity_px, one_pass.disparity_px)
    assert not (checked.valid & ~one_pass.valid).any()
    # SGBM's own one-pass check lets part of the occluded band through; the second pass takes it out,
    # as the two-pass matcher's does (test_left_right_check_invalidates_the_occluded_band)
    assert np.mean(~checked.valid[scene.band]) >= 0.85
    assert np.mean(~checked.valid[scene.band]) > np.mean(~one_pass.valid[scene.band])
    two_pass = match(scene.left_bgr, scene.right_bgr, _config("sgm", sgm=_one_pass().sgm))
    assert np.mean(checked.valid == two_pass.valid) >= 0.99
    visible = ~scene.occluded
    assert np.mean(checked.valid[visible]) >= 0.95


def test_check_left_right_refuses_a_disparity_of_another_size(scene):
    from mirrorstereo.match import check_left_right

    small = Disparity(np.zeros((4, 4), np.float32), np.zeros((4, 4), bool))
    with pytest.raises(ShapeError):
        check_left_right(scene.left_bgr, scene.right_bgr, small, _one_pass())


def test_check_upside_down_takes_the_background_out_of_a_surfaces_top_rows():
    from mirrorstereo.match import SgmConfig, check_upside_down
    from tests.match.layered_scene import make_layered_scene

    scene = make_layered_scene(height=96, width=160)
    top, bottom, x0, x1 = scene.rectangle
    config = MatcherConfig("sgm", 32, lr_tolerance_px=float("inf"), sgm=SgmConfig(mode="sgbm", disp12_max_diff=1))
    once = match(scene.left_bgr, scene.right_bgr, config)
    both = check_upside_down(scene.left_bgr, scene.right_bgr, once, config)

    def background_share(result, row):  # of the row's valid pixels across the rectangle, those at the back
        valid = result.valid[row, x0 + 4:x1 - 4]
        nearer_back = np.abs(result.disparity_px[row, x0 + 4:x1 - 4] - scene.d_back) < np.abs(
            result.disparity_px[row, x0 + 4:x1 - 4] - scene.d_front)
        return np.mean(nearer_back[valid]) if valid.any() else 0.0

    # SGBM's paths come from above: the rectangle's top row takes the background's disparity, its bottom not
    assert background_share(once, top) >= 0.2 and background_share(once, bottom - 1) <= 0.05
    assert background_share(both, top) <= 0.05 and background_share(both, bottom - 1) <= 0.05
    # inside, both passes agree: kept, at their mean, within the parabola's half pixel of the truth
    inside = np.zeros(scene.gt_px.shape, bool)
    inside[top + 3:bottom - 3, x0 + 4:x1 - 4] = True
    assert np.mean(both.valid[inside]) >= 0.95
    assert np.all(np.abs(both.disparity_px - scene.gt_px)[inside & both.valid] <= 0.5)
    assert not (both.valid & ~once.valid).any()
    with pytest.raises(ShapeError):
        check_upside_down(scene.left_bgr, scene.right_bgr, Disparity(np.zeros((4, 4), np.float32),
                                                                     np.zeros((4, 4), bool)), config)
