"""Cylinders fitted whole (recon.cylinders): a tilted cylinder's cap and side recovered from noisy depth, a
box's faces, a ball and a cylinder seen without its cap left alone, the rays' entry into the solid."""

from __future__ import annotations

import numpy as np
import pytest

from mirrorstereo.recon import Cylinder, CylinderConfig, FacesConfig, cylinder_depth, faces_surface, object_cylinder
from mirrorstereo.recon.faces import object_planes

F_PX, SIZE = 400.0, 140


def _rays():
    v, u = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    slope = np.stack([(u - SIZE / 2) / F_PX, (v - SIZE / 2) / F_PX, np.ones_like(u)], axis=-1)
    return np.zeros_like(slope), slope


def _tilted(tilt_deg: float = 35.0, radius_mm: float = 30.0) -> Cylinder:
    """A cylinder 620 mm away, its axis tilted ``tilt_deg`` from the view (about the x axis), its cap facing
    the camera 40 mm in front of the centre."""
    tilt = np.radians(tilt_deg)
    axis = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    centre = np.array([5.0, -3.0, 620.0])
    return Cylinder(centre, axis, radius_mm, centre - 40 * axis)


def _depth(cylinder: Cylinder, noise_mm: float, seed: int, height_mm: float = 70.0):
    """(true, noisy, labels) of the cylinder ``height_mm`` long: a ray that enters the infinite one farther
    from the cap misses it (the far cap faces away)."""
    offset, slope = _rays()
    true = cylinder_depth(cylinder, offset, slope)
    true[((true[..., None] * slope - cylinder.cap_mm) @ cylinder.axis) > height_mm] = np.nan
    labels = np.isfinite(true).astype(np.int32)
    noisy = np.where(labels == 1, true + np.random.default_rng(seed).normal(0, noise_mm, true.shape), 900.0)
    return true, noisy, labels


def _points(depth, labels):
    _, slope = _rays()
    inside = labels == 1
    return (depth[..., None] * slope)[inside], slope[inside].mean(axis=0)


def test_cylinder_depth_enters_the_solid_through_its_cap_or_its_side():
    offset, slope = _rays()
    cylinder = _tilted()
    depth = cylinder_depth(cylinder, offset, slope)
    points = depth[..., None] * slope
    hit = np.isfinite(depth)
    assert 0.1 < hit.mean() < 0.6  # the cylinder fills part of the view, the rest misses it: NaN
    w = points[hit] - cylinder.centre_mm
    radial = np.linalg.norm(w - (w @ cylinder.axis)[:, None] * cylinder.axis, axis=1)
    along = (points[hit] - cylinder.cap_mm) @ cylinder.axis
    # every entry lies on the solid's boundary: the cap's plane (within its disk) or the side (past the cap)
    on_cap = np.abs(along) < 1e-6
    assert np.all(radial[on_cap] <= cylinder.radius_mm + 1e-6)
    assert np.allclose(radial[~on_cap], cylinder.radius_mm, atol=1e-6) and np.all(along[~on_cap] > 0)
    assert 0.2 < on_cap.mean() < 0.9  # both are seen at 35 degrees


def test_a_tilted_cylinder_is_recovered_from_noisy_depth():
    cylinder = _tilted()
    true, noisy, labels = _depth(cylinder, 0.5, 0)  # about the matcher's scatter on a face
    points, view = _points(noisy, labels)
    found = object_cylinder(points, view)
    assert found is not None
    assert abs(found.radius_mm - cylinder.radius_mm) < 0.5, found.radius_mm
    assert np.degrees(np.arccos(found.axis @ cylinder.axis)) < 1.0  # oriented into the solid, as the truth
    assert abs((found.cap_mm - cylinder.cap_mm) @ cylinder.axis) < 0.2
    # the surface it gives: every label pixel on the fitted solid, the noise gone; the rest as given
    done = faces_surface(noisy, noisy, labels, _rays(), FacesConfig(), CylinderConfig())
    inside = labels == 1
    error = np.abs(done - true)[inside]
    assert np.median(error) < 0.1 and np.median(error) < 0.2 * np.median(np.abs(noisy - true)[inside])
    assert np.array_equal(done[~inside], noisy[~inside].astype(np.float32))
    # without cylinders, the faces leave it to the surface it was given: it makes no box
    assert np.array_equal(faces_surface(noisy, noisy, labels, _rays()), noisy.astype(np.float32))
    # seeded per object: the same again
    assert np.array_equal(done, faces_surface(noisy, noisy, labels, _rays(), FacesConfig(), CylinderConfig()))


def test_a_cylinder_seen_almost_end_on_is_taken_from_the_faces():
    # at 8 degrees the side is a strip a few pixels wide: the faces find the cap and a plane along the strip,
    # at right angles; the strip fits a circle better than a plane, so it is taken as a cylinder
    cylinder = _tilted(8.0)
    true, noisy, labels = _depth(cylinder, 0.3, 1)
    points, _ = _points(noisy, labels)
    faces = object_planes(points, FacesConfig())
    assert faces is not None and len(faces) == 2
    done = faces_surface(noisy, noisy, labels, _rays(), FacesConfig(), CylinderConfig())
    planes = faces_surface(noisy, noisy, labels, _rays(), FacesConfig(), None)
    inside = labels == 1
    assert np.nanmax(np.abs(done - true)[inside]) < np.nanmax(np.abs(planes - true)[inside])


def test_a_box_a_ball_and_a_cylinder_without_its_cap_are_not_cylinders():
    _, slope = _rays()
    rng = np.random.default_rng(2)
    # two faces of a box meeting at a vertical edge, seen at 45 degrees each: Z = 600 +/- X
    x = slope[..., 0]
    box = np.maximum(600 / (1 + x), 600 / (1 - x))
    labels = np.zeros((SIZE, SIZE), np.int32)
    labels[30:110, 30:110] = 1
    points, view = _points(box + rng.normal(0, 0.5, box.shape), labels)
    assert object_cylinder(points, view) is None
    # a ball: no plane holds a tenth of it
    u, v = np.meshgrid(np.arange(SIZE) - SIZE / 2, np.arange(SIZE) - SIZE / 2)
    ball = 600 - np.sqrt(np.maximum(45 ** 2 - u ** 2 - v ** 2, 0))
    round_labels = (u ** 2 + v ** 2 < 44 ** 2).astype(np.int32)
    points, view = _points(ball + rng.normal(0, 0.5, ball.shape), round_labels)
    assert object_cylinder(points, view) is None
    # a vertical cylinder seen from the side: its caps out of sight, no axis from a cap
    side = Cylinder(np.array([0.0, 0.0, 640.0]), np.array([0.0, 1.0, 0.0]), 40.0, np.array([0.0, -1e4, 640.0]))
    _, noisy, side_labels = _depth(side, 0.5, 3, height_mm=2e4)
    points, view = _points(noisy, side_labels)
    assert len(points) > 3000
    assert object_cylinder(points, view) is None


def test_a_cylinder_whose_side_is_all_holes_is_made_from_its_cap():
    # the side seen by the left view only: no depth there at all, so the faces take the cap as one plane and
    # the side's pixels on it; the cap's outline is a circle, which gives the radius and the axis's place
    cylinder = _tilted(30.0)
    true, noisy, labels = _depth(cylinder, 0.3, 4)
    points_all = true[..., None] * _rays()[1]
    on_side = np.abs((points_all - cylinder.cap_mm) @ cylinder.axis) > 1e-6
    holed = np.where(on_side & (labels == 1), np.nan, noisy)
    points, view = _points(np.where(np.isfinite(holed), holed, 0.0), labels & np.isfinite(holed))
    found = object_cylinder(points, view)
    assert found is not None and abs(found.radius_mm - cylinder.radius_mm) < 1.0, found
    side = on_side & (labels == 1)
    done = faces_surface(holed, holed, labels, _rays(), FacesConfig(), CylinderConfig())
    assert np.nanmedian(np.abs(done - true)[side]) < 1.0
    flat = faces_surface(holed, holed, labels, _rays(), FacesConfig(), CylinderConfig(disc_band_factor=0.0))
    assert np.nanmedian(np.abs(flat - true)[side]) > 5.0  # on the cap's plane, as a box's face would be
    # a square face with the same holes beside it is no disc: left to the faces
    _, slope = _rays()
    square = np.zeros((SIZE, SIZE), np.int32)
    square[40:100, 40:100] = 1
    face = np.where(square == 1, 600.0 + np.random.default_rng(5).normal(0, 0.3, (SIZE, SIZE)), np.nan)
    points, view = _points(np.nan_to_num(face), square)
    assert object_cylinder(points, view) is None


@pytest.mark.parametrize("field, value", [("band", 0.0), ("side_band_factor", 0.5), ("cap_share", 1.0),
                                          ("share", 0.0), ("plane_ratio", 0.9), ("min_radius_mm", 0.0),
                                          ("max_radius_mm", 1.0), ("disc_cap_share", 0.0),
                                          ("disc_band_factor", -1.0), ("hypotheses", 0)])
def test_cylinder_config_refuses_bad_settings(field, value):
    with pytest.raises(ValueError, match=field):
        CylinderConfig(**{field: value})
