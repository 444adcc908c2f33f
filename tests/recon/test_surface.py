"""The surface areas are triangulated on (recon.surface): closed-form sphere and plane depth maps."""

import cv2
import numpy as np
import pytest

from mirrorstereo.recon import SurfaceConfig, measure_objects, object_surface

H, W, F_PX = 120, 140, 500.0
CX, CY = 71.3, 58.7  # cx != cy, so a swapped axis shows
_v, _u = np.mgrid[0:H, 0:W].astype(np.float64)
RAYS = np.stack([(_u - CX) / F_PX, (_v - CY) / F_PX, np.ones((H, W))], -1)  # z = 1


def _points(depth):
    return RAYS * np.asarray(depth, np.float64)[..., None]


def _area(depth, labels):
    (m,) = measure_objects(_points(depth), labels, (F_PX, F_PX))
    return m.area_mm2


def _sphere(centre_mm, radius_mm):
    """(H, W) depth of a sphere along the pixels' rays, NaN where a ray misses it."""
    d = RAYS / np.linalg.norm(RAYS, axis=-1, keepdims=True)
    b = d @ np.asarray(centre_mm)
    disc = b ** 2 - (np.dot(centre_mm, centre_mm) - radius_mm ** 2)
    return np.where(disc > 0, (b - np.sqrt(np.maximum(disc, 0))) * d[..., 2], np.nan)


def _outline_px(labels):
    return cv2.distanceTransform(np.pad(labels > 0, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]


def _flattened_sphere(noise_seed):
    """(true, flat, labels): a 40 mm ball at 800 mm (25 px radius, 1.6 mm pixels) with 0.5 mm noise, its outer
    3 px flattened to the depth just inside them, as a window matcher returns a rim."""
    true = _sphere(np.array([5.0, -3.0, 800.0]), 40.0)
    labels = np.isfinite(true).astype(np.int32)
    outline = _outline_px(labels)
    measured = true + np.random.default_rng(noise_seed).normal(0, 0.5, true.shape)
    rim = (labels > 0) & (outline <= 3)
    ring = (labels > 0) & (outline > 3) & (outline <= 5)
    # each rim pixel takes the depth of the nearest pixel of the ring inside it
    nearest = cv2.distanceTransformWithLabels((~ring).astype(np.uint8), cv2.DIST_L2, 5,
                                              labelType=cv2.DIST_LABEL_PIXEL)[1]
    ring_values = np.zeros(nearest.max() + 1)
    ring_values[nearest[ring]] = measured[ring]
    flat = measured.copy()
    flat[rim] = ring_values[nearest[rim]]
    return true, flat, labels


def test_a_spheres_flattened_rim_is_continued_to_its_occluding_contour():
    # the flattened rim makes the area 15 % short; on the surface the rim turns to the line of sight at
    # the outline (observed -1.7 %; from the noise-free depth -1.6 %)
    true, flat, labels = _flattened_sphere(0)
    rim = (labels > 0) & (_outline_px(labels) <= 3)
    truth_area = _area(true, labels)
    flat_error = _area(flat, labels) / truth_area - 1
    surface = object_surface(flat.astype(np.float32), labels, (F_PX, F_PX))
    error = _area(surface, labels) / truth_area - 1
    assert flat_error < -0.12, flat_error
    assert abs(error) < 0.03 and abs(error) < 0.5 * abs(flat_error), (flat_error, error)
    rim_error = np.abs(surface - true)[rim].mean()
    assert rim_error < 0.25 * np.abs(flat - true)[rim].mean(), rim_error  # observed 0.95 mm against 6.8 mm
    # from the noise-free depth the completed rim is as close
    exact = object_surface(true.astype(np.float32), labels, (F_PX, F_PX))
    assert abs(_area(exact, labels) / truth_area - 1) < 0.03


@pytest.mark.parametrize("noise_seed", range(5))
def test_the_rims_circle_through_a_secant_beats_the_fits_slope_at_one_point(noise_seed):
    # the circle through the fit's depths at the profile's start and secant_px further in, against the one
    # through the start with the fit's slope there (secant_px=0): over noise seeds 0-4 the area error
    # 3.7-7.7 % -> 1.3-1.8 %, the rim's mean error 1.6-2.5 -> 0.9-1.0 mm
    true, flat, labels = _flattened_sphere(noise_seed)
    rim = (labels > 0) & (_outline_px(labels) <= 3)
    truth_area = _area(true, labels)
    errors = {}
    for secant_px in (0.0, 6.0):
        surface = object_surface(flat.astype(np.float32), labels, (F_PX, F_PX), SurfaceConfig(secant_px=secant_px))
        errors[secant_px] = (abs(_area(surface, labels) / truth_area - 1), np.abs(surface - true)[rim].mean())
    (slope_area, slope_rim), (secant_area, secant_rim) = errors[0.0], errors[6.0]
    assert secant_area < 0.03 and secant_area < 0.75 * slope_area, errors
    assert secant_rim < 0.8 * slope_rim, errors


def test_a_noisy_planes_area_loses_the_noise_and_its_edges_stay_on_the_plane():
    # a plane tilted about both axes, 700 mm away (1.4 mm pixels), 0.5 mm noise: each step between pixels
    # is area, +18 %; on the surface +0.2 %. Its edges are a face that ends, not a contour: the line
    # through the fit's depths at 5 and 11 px in continues it (median 0.17 mm off the plane in the rim,
    # worst 1.2 mm; the fit's own slope at 5 px: 0.32 and 1.4 mm)
    normal, point = np.array([0.3, -0.2, 1.0]), np.array([0.0, 0.0, 700.0])
    labels = np.zeros((H, W), np.int32)
    labels[30:90, 35:105] = 1
    plane = np.where(labels > 0, (normal @ point) / (RAYS @ normal), np.nan)
    noisy = plane + np.random.default_rng(1).normal(0, 0.5, plane.shape)
    truth_area = _area(plane, labels)
    surface = object_surface(noisy.astype(np.float32), labels, (F_PX, F_PX))
    assert _area(noisy, labels) / truth_area - 1 > 0.1
    assert abs(_area(surface, labels) / truth_area - 1) < 0.02
    rim = (labels > 0) & (_outline_px(labels) <= SurfaceConfig().rim_px)
    assert np.median(np.abs(surface - plane)[rim]) < 0.5
    assert np.isfinite(surface[labels > 0]).all()


def test_the_surface_changes_only_objects_it_can_fit():
    rng = np.random.default_rng(2)
    depth = rng.uniform(900, 1000, (H, W)).astype(np.float32)
    depth[5:9, 5:9] = np.nan
    labels = np.zeros((H, W), np.int32)
    labels[:, :3] = -1  # no data
    labels[40:46, 50:56] = 2  # 6 x 6 px: nothing lies more than rim_px inside it
    labels[60:100, 20:60] = 1
    surface = object_surface(depth, labels, (F_PX, F_PX))
    assert surface.dtype == np.float32 and surface.shape == depth.shape
    outside = labels <= 0
    np.testing.assert_array_equal(surface[outside], depth[outside])
    np.testing.assert_array_equal(surface[labels == 2], depth[labels == 2])
    assert not np.array_equal(surface[labels == 1], depth[labels == 1])
    # a frame without objects is returned as it is
    np.testing.assert_array_equal(object_surface(depth, np.zeros((H, W), np.int32), (F_PX, F_PX)), depth)


@pytest.mark.parametrize("field, value", [("rim_px", 0.0), ("sigma_px", -1.0), ("curvature_ratio", 1.0),
                                          ("sigma_px", float("nan")), ("secant_px", -1.0),
                                          ("secant_px", float("nan"))])
def test_bad_surface_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        SurfaceConfig(**{field: value})
