import cv2
import numpy as np
import pytest

from mirrorstereo.rig import optics


@pytest.fixture
def camera():
    # Asymmetric on purpose: fx != fy, cx != cy, so a swapped axis shows.
    K = np.array([[610.0, 0.0, 331.0], [0.0, 590.0, 229.0], [0.0, 0.0, 1.0]])
    k = (-0.21, 0.06, -0.008)
    return K, k


def test_chain_matches_opencv_project_points(camera):
    K, k = camera
    rng = np.random.default_rng(0)
    points = rng.uniform([-200, -150, 400], [200, 150, 900], (200, 3))
    rvec = np.array([0.1, -0.2, 0.05])
    T = np.array([10.0, -5.0, 30.0])
    R, _ = cv2.Rodrigues(rvec)
    ours = optics.project_points(points, K, k, R, T)
    dist = np.array([k[0], k[1], 0.0, 0.0, k[2]])
    ref, _ = cv2.projectPoints(points, rvec, T, K, dist)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)  # same model: float64 round-off only


def test_distortion_round_trip_and_pixel_round_trip(camera):
    K, k = camera
    xy = np.random.default_rng(1).uniform(-0.5, 0.5, (500, 2))
    back = optics.undistort_normalised(optics.distort_normalised(xy, k), k)
    np.testing.assert_allclose(back, xy, atol=1e-12)
    uv = optics.normalised_to_pixel(xy, K)
    np.testing.assert_allclose(optics.pixel_to_normalised(uv, K), xy, atol=1e-12)


def test_world_camera_round_trip():
    R, _ = cv2.Rodrigues(np.array([0.3, 0.1, -0.4]))
    T = np.array([1.0, 2.0, 3.0])
    X = np.random.default_rng(2).normal(size=(10, 3))
    np.testing.assert_allclose(optics.camera_to_world(optics.world_to_camera(X, R, T), R, T), X, atol=1e-12)


def test_sensor_mapping_equals_intrinsics():
    # u = x / sx + cx with x = f X / Z on the sensor is the same as fx = f / sx in K.
    f, sx, sy, c = 4.0, 0.006, 0.0055, (321.5, 241.0)
    K = np.array([[f / sx, 0, c[0]], [0, f / sy, c[1]], [0, 0, 1]])
    xy_norm = np.array([[0.1, -0.2], [0.0, 0.3]])
    np.testing.assert_allclose(optics.sensor_to_pixel(f * xy_norm, (sx, sy), c),
                               optics.normalised_to_pixel(xy_norm, K), atol=1e-9)


def test_reflection_law():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(100, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = rng.normal(size=(100, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r = optics.reflect(d, n)
    np.testing.assert_allclose(np.sum(-d * n, axis=1), np.sum(r * n, axis=1), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0, atol=1e-12)


def test_axis_angle_matches_rodrigues():
    rvec = np.array([0.2, -0.5, 0.7])
    R, _ = cv2.Rodrigues(rvec)
    np.testing.assert_allclose(optics.rotation_to_axis_angle(R), rvec, atol=1e-12)
