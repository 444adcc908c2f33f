"""Flat-faced objects on their planes (recon.faces): a box's corner taken, a cylinder's side left alone."""

from __future__ import annotations

import numpy as np
import pytest

from mirrorstereo.recon import FacesConfig, faces_surface

F_PX, SIZE = 400.0, 120


def _rays():
    v, u = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    slope = np.stack([(u - SIZE / 2) / F_PX, (v - SIZE / 2) / F_PX, np.ones_like(u)], axis=-1)
    return np.zeros_like(slope), slope


def _depth_on_planes(planes):
    """(H, W) depth of the convex object bounded by ``planes`` (point, outward normal): the largest of each
    pixel's ray's depths on them."""
    _, slope = _rays()
    return np.max([(np.dot(c, n)) / (slope @ n) for c, n in planes], axis=0)


def test_a_box_corner_is_taken_on_its_three_faces():
    # three faces of a cube seen corner-on (each 55 degrees to the view), the corner 600 mm away, 1 mm noise
    r = 1 / np.sqrt(3)
    normals = np.array([[np.sqrt(2 / 3), 0, -r], [-1 / np.sqrt(6), 1 / np.sqrt(2), -r],
                        [-1 / np.sqrt(6), -1 / np.sqrt(2), -r]])  # outward, each facing the camera
    corner = np.array([0.0, 0.0, 600.0])
    true = _depth_on_planes([(corner, n) for n in normals])
    labels = np.zeros((SIZE, SIZE), np.int32)
    labels[20:100, 20:100] = 1
    noisy = true + np.random.default_rng(1).normal(0, 1.0, true.shape)
    done = faces_surface(noisy, noisy, labels, _rays())
    inside = labels == 1
    assert np.abs(done - true)[inside].max() < 0.5, np.abs(done - true)[inside].max()
    assert np.array_equal(done[~inside], noisy[~inside].astype(np.float32))  # the rest as it was given
    assert np.array_equal(done, faces_surface(noisy, noisy, labels, _rays()))  # seeded: the same again


def test_a_cylinders_side_keeps_its_own_surface():
    # a vertical cylinder of radius 40 mm, its axis 640 mm away: the planes its side breaks into meet at
    # small angles, so it is not taken as flat-faced
    _, slope = _rays()
    x = slope[..., 0]
    # the ray (x Z, Z) meets the circle (X)^2 + (Z - 640)^2 = 40^2 at its nearer root
    a, b, c = x * x + 1, -2 * 640.0, 640.0 ** 2 - 40.0 ** 2
    disc = b * b - 4 * a * c
    labels = np.where(disc > 0.2 * disc.max(), 1, 0).astype(np.int32)  # short of the limbs
    true = np.where(labels == 1, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 700.0)
    noisy = true + np.random.default_rng(2).normal(0, 0.5, true.shape)
    assert np.array_equal(faces_surface(noisy, noisy, labels, _rays()), noisy.astype(np.float32))
    # the angle test is what leaves it: without it, planes cover the side
    loose = FacesConfig(min_angle_deg=0.0, band=0.01, share=0.8)
    assert not np.array_equal(faces_surface(noisy, noisy, labels, _rays(), loose), noisy.astype(np.float32))


@pytest.mark.parametrize("field, value", [("band", 0.0), ("share", 1.5), ("min_angle_deg", 95.0),
                                          ("max_planes", 0), ("min_plane_share", 0.0),
                                          ("steep_min_share", 0.0)])
def test_faces_config_refuses_bad_settings(field, value):
    with pytest.raises(ValueError, match=field):
        FacesConfig(**{field: value})
