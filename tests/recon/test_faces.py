"""Flat-faced objects on their planes (recon.faces): a box's corner taken, a cylinder's side left alone."""

from __future__ import annotations

import numpy as np
import pytest

from scipy.spatial.transform import Rotation

from mirrorstereo.recon import FacesConfig, faces_surface
from mirrorstereo.recon.faces import _planes_and_inliers, cuboid_planes, object_planes
from mirrorstereo.recon.measure import triangle_areas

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


def _box(euler_deg, centre_mm=(0.0, 0.0, 620.0), size_mm=(80.0, 60.0, 50.0)):
    """A cuboid's depth (H, W) mm (NaN where missed), the face each pixel sees (-1 none) and their outward
    normals {face: (3,)}: each ray's entry into the slabs."""
    _, slope = _rays()
    axes = Rotation.from_euler("xyz", euler_deg, degrees=True).as_matrix()
    enter, leave = np.full((SIZE, SIZE), -np.inf), np.full((SIZE, SIZE), np.inf)
    face, normals = np.full((SIZE, SIZE), -1), {}
    for k in range(6):
        normal = (1 - 2 * (k % 2)) * axes[:, k // 2]
        normals[k] = normal
        facing = slope @ normal
        depth = ((np.asarray(centre_mm) + normal * size_mm[k // 2] / 2) @ normal) / facing
        later = (facing < 0) & (depth > enter)
        face[later], enter[later] = k, depth[later]
        leave = np.where(facing > 0, np.minimum(leave, depth), leave)
    hit = enter < leave
    return np.where(hit, enter, np.nan), np.where(hit, face, -1), normals


def _steepest(face, normals):
    """The face seen most obliquely (its normal's angle to its mean ray), and that angle in degrees."""
    _, slope = _rays()
    angle = {k: np.degrees(np.arccos(-normals[k] @ slope[face == k].mean(0) / np.linalg.norm(slope[face == k].mean(0))))
             for k in np.unique(face[face >= 0])}
    steep = max(angle, key=angle.get)
    return steep, angle[steep]


def _area_mm2(depth, labels):
    offset, slope = _rays()
    inside = labels == 1
    blocks = inside[:-1, :-1] & inside[1:, :-1] & inside[:-1, 1:] & inside[1:, 1:]
    return float(np.nansum(triangle_areas(offset + depth[..., None] * slope, (F_PX, F_PX))[blocks]))


@pytest.mark.parametrize("euler_deg", [(30, 40, 10), (35, -50, 20)])
def test_a_steep_faces_normal_comes_from_its_neighbours(euler_deg):
    # the steep face's (70-71 degrees) depth scatters 4 mm, the others' 0.5 mm: fitted alone its normal is off
    # by up to 1.3 degrees; at right angles to its neighbours by under 0.4
    true, face, normals = _box(euler_deg)
    steep, _ = _steepest(face, normals)
    offset, slope = _rays()
    inside = np.isfinite(true)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        noisy = true + rng.normal(0, 0.5, true.shape) + np.where(face == steep, rng.normal(0, 4.0, true.shape), 0)
        points = offset[inside] + noisy[inside][:, None] * slope[inside]
        planes, inliers = _planes_and_inliers(points, FacesConfig(), np.random.default_rng(0))
        assert len(planes) == 3
        faces = cuboid_planes(points, planes, inliers, slope[inside].mean(axis=0))
        assert len(faces) == 3  # all three seen: nothing to complete
        alone, joint = (min(np.degrees(np.arccos(min(1.0, abs(n @ normals[steep])))) for _, n in found)
                        for found in (planes, faces))
        assert joint < min(alone, 0.4), (seed, alone, joint)
        assert all(n @ slope[inside].mean(axis=0) < 0 for _, n in faces)  # turned to the camera


@pytest.mark.parametrize("euler_deg", [(30, 40, 10), (20, 45, 5), (5, 75, 0)])
def test_a_steep_face_without_depth_is_completed_along_its_neighbours_edge(euler_deg):
    # the steepest face (70-79 degrees) all holes, as the matcher leaves a face seen only by the left view:
    # the found faces' planes continued over it lose 17-48 % of the area; the cuboid's completed face, at right
    # angles to them through their points' edge, none
    true, face, normals = _box(euler_deg)
    steep, angle = _steepest(face, normals)
    assert 70 < angle < 80
    labels = np.isfinite(true).astype(np.int32)
    measured = np.where(labels == 1, true + np.random.default_rng(0).normal(0, 0.7, true.shape), 800.0)
    measured[face == steep] = np.nan
    surface = np.where(np.isnan(measured), 800.0, measured)
    truth = _area_mm2(np.where(labels == 1, true, 800.0), labels)
    cuboid = _area_mm2(faces_surface(measured, surface, labels, _rays()), labels)
    continued = _area_mm2(faces_surface(measured, surface, labels, _rays(), FacesConfig(cuboid=False)), labels)
    assert abs(cuboid / truth - 1) < 0.005, cuboid / truth - 1
    assert continued / truth - 1 < -0.1, continued / truth - 1


def test_a_plane_that_leaves_the_objects_points_outside_is_no_face():
    # a face-on square and, from the steep search, a "face" at right angles through its middle: half the
    # square's points lie outside it, so it is dropped and the square's four sides are completed instead
    rng = np.random.default_rng(0)
    square = np.c_[rng.uniform(-30, 30, (400, 2)), np.full(400, 600.0)]
    planes = [(np.array([0.0, 0.0, 600.0]), np.array([0.0, 0.0, 1.0])),
              (np.array([0.0, 0.0, 600.0]), np.array([1.0, 0.0, 0.0]))]
    faces = cuboid_planes(square, planes, [np.arange(400), np.flatnonzero(np.abs(square[:, 0]) < 1)],
                          np.array([0.0, 0.0, 1.0]))
    assert len(faces) == 5
    assert sorted(round(float(abs(p @ n))) for p, n in faces[1:]) == [30, 30, 30, 30]
    kept = cuboid_planes(square, planes, [np.arange(400), np.flatnonzero(np.abs(square[:, 0]) < 1)],
                         np.array([0.0, 0.0, 1.0]), FacesConfig(max_outside=1.0))
    assert len(kept) == 4  # kept, the two planes' common axis completed


@pytest.mark.parametrize("field, value", [("band", 0.0), ("share", 1.5), ("min_angle_deg", 95.0),
                                          ("max_planes", 0), ("min_plane_share", 0.0),
                                          ("steep_min_share", 0.0), ("edge_quantile", 0.4),
                                          ("max_outside", 1.5), ("outside_band_factor", 0.0),
                                          ("wide_band_factor", 0.5), ("wide_min_share", 1.5)])
def test_faces_config_refuses_bad_settings(field, value):
    with pytest.raises(ValueError, match=field):
        FacesConfig(**{field: value})


def test_a_box_with_a_noisier_depth_is_searched_again_within_a_wider_band():
    # a box almost face-on (its front face 2099 px, two sides of about 150), its depth scattering 1.25 mm at
    # 620 mm: too few of the front face's points lie within the band (0.3 %, 1.9 mm) for the share of 90 %;
    # within 1.5 bands enough do
    true, face, normals = _box((8, 10, 0))
    offset, slope = _rays()
    inside = np.isfinite(true)
    front = np.bincount(face[inside]).argmax()
    for seed in range(3):
        noisy = true + np.random.default_rng(seed).normal(0, 1.25, true.shape)
        points = offset[inside] + noisy[inside][:, None] * slope[inside]
        assert object_planes(points, FacesConfig(wide_band_factor=0.0)) is None
        planes = object_planes(points)
        assert planes is not None and len(planes) == 3
        assert np.degrees(np.arccos(min(1.0, abs(planes[0][1] @ normals[front])))) < 0.5
