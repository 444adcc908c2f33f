"""Ray tracer physics: the law of reflection per ray, the exact planar virtual camera, where a point
lands through a convex mirror, and ground truth that lies on the surfaces."""


import numpy as np
import pytest
from scipy.optimize import least_squares

from mirrorstereo.config import resolve_config
from mirrorstereo.rig.optics import project_points
from mirrorstereo.rig.spec import load_rig
from mirrorstereo.rig.virtual import virtual_cameras
from mirrorstereo.sim.raytrace import mirror_rays, scene_frame, trace_camera_rays
from mirrorstereo.sim.render import NO_OBJECT, RenderOptions, render
from mirrorstereo.sim.scene import PrimitiveSpec, SceneSpec, load_scene


def rig(name):
    return load_rig(resolve_config(name, "rig"))


@pytest.mark.parametrize("name", ["default", "wide", "planar"])
def test_reflection_law_holds_per_ray(name):
    rays = mirror_rays(rig(name), 1)
    hit = rays.hit
    d, n, r = rays.incident[hit], rays.surface_normal[hit], rays.direction[hit]
    incident = np.arccos(np.clip(np.sum(-d * n, axis=1), -1, 1))
    reflected = np.arccos(np.clip(np.sum(r * n, axis=1), -1, 1))
    assert np.max(np.abs(incident - reflected)) < 1e-6  # the bound, rad
    coplanar = np.abs(np.sum(np.cross(d, n) * r, axis=1))
    assert np.max(coplanar) < 1e-9  # r lies in the plane of d and n (float64 round-off)
    assert hit.mean() > 0.95  # the mirrors fill the frame


def test_planar_rig_reproduces_the_reflected_camera_exactly():
    planar = rig("planar")
    frame = render(planar, load_scene(resolve_config("default", "scene")))
    h, w = frame.object_id.shape
    v, u = np.mgrid[0:h, 0:w]
    for index, cam in enumerate(virtual_cameras(planar)):
        sel = (frame.mirror_id == index) & np.isfinite(frame.points_mm[..., 0])
        local = (frame.points_mm[sel] - cam.centre_mm) @ cam.R.T
        uv = project_points(local, cam.K, cam.distortion)
        # the view is the raw frame flipped about its centre: u' = W - 1 - u
        assert np.max(np.abs(uv[:, 0] - (w - 1 - u[sel]))) < 1e-6
        assert np.max(np.abs(uv[:, 1] - v[sel])) < 1e-6


def _pixel_of_point(rig_spec, point, mirror, guess):
    """Solve for the raw pixel whose reflected ray passes through ``point`` (Alhazen's problem)."""

    def miss(uv):
        o, d, _, _, m = trace_camera_rays(rig_spec, uv[None])
        if m[0] != mirror:
            return np.array([1e3, 1e3, 1e3])
        to_point = point - o[0]
        return np.cross(to_point / np.linalg.norm(to_point), d[0]) * 1e3

    return least_squares(miss, guess, xtol=1e-12, ftol=1e-12).x


@pytest.mark.parametrize("name", ["default", "wide"])
def test_a_small_sphere_lands_where_the_mirror_geometry_predicts(name):
    rig_spec = rig(name)
    centre_scene = (15.0, -10.0, 450.0)
    scene = SceneSpec("dot", (PrimitiveSpec("sphere", centre_scene, radius_mm=4.0),))
    frame = render(rig_spec, scene)
    origin, R = scene_frame(rig_spec)
    centre_world = origin + R @ np.asarray(centre_scene)
    for mirror in (0, 1):
        v, u = np.nonzero((frame.object_id == 1) & (frame.mirror_id == mirror))
        assert u.size > 10
        centroid = np.array([u.mean(), v.mean()])
        predicted = _pixel_of_point(rig_spec, centre_world, mirror, centroid)
        # a 4 mm sphere covers a few pixels; its blob centroid sits within 0.5 px of the centre's image
        assert np.linalg.norm(predicted - centroid) < 0.5


def test_ground_truth_points_lie_on_the_surfaces():
    rig_spec = rig("default")
    scene = load_scene(resolve_config("default", "scene"))
    frame = render(rig_spec, scene)
    origin, R = scene_frame(rig_spec)
    sphere = next(o for o in scene.objects if o.kind == "sphere")
    sphere_id = 1 + [o for o in scene.objects if not o.background].index(sphere)
    points = frame.points_mm[frame.object_id == sphere_id]
    centre = origin + R @ np.asarray(sphere.centre_mm)
    np.testing.assert_allclose(np.linalg.norm(points - centre, axis=1), sphere.radius_mm, atol=1e-3)
    escaped = frame.object_id == NO_OBJECT
    assert np.all(np.isnan(frame.points_mm[escaped])) and np.all(np.isfinite(frame.points_mm[~escaped]))


def test_render_is_deterministic_and_seeded():
    rig_spec = rig("default")
    scene = load_scene(resolve_config("default", "scene"))
    a = render(rig_spec, scene, RenderOptions(noise_sigma=2.0, seed=3))
    b = render(rig_spec, scene, RenderOptions(noise_sigma=2.0, seed=3, threads=1))
    c = render(rig_spec, scene, RenderOptions(noise_sigma=2.0, seed=4))
    assert np.array_equal(a.image, b.image) and np.array_equal(a.points_mm, b.points_mm, equal_nan=True)
    assert not np.array_equal(a.image, c.image)
    assert a.image.shape == (480, 640, 3) and a.image.dtype == np.uint8
    assert a.object_id.dtype == np.int16 and a.mirror_id.dtype == np.int8


def test_supersampling_smooths_edges_but_keeps_centre_ray_truth():
    rig_spec = rig("planar")
    scene = SceneSpec("ball", (PrimitiveSpec("sphere", (0.0, 0.0, 500.0), radius_mm=50.0),))
    one = render(rig_spec, scene)
    four = render(rig_spec, scene, RenderOptions(supersample=4))
    assert np.array_equal(one.object_id, four.object_id)
    np.testing.assert_allclose(one.points_mm, four.points_mm, equal_nan=True)
    grey_levels = lambda f: len(np.unique(f.image[f.object_id == NO_OBJECT]))
    assert grey_levels(four) > grey_levels(one)  # anti-aliased rim: intermediate levels appear


@pytest.mark.parametrize("kind, extra", [
    ("box", {"size_mm": (60.0, 40.0, 30.0), "rotation_deg": (20.0, 35.0, 10.0)}),
    ("cylinder", {"radius_mm": 25.0, "height_mm": 70.0, "rotation_deg": (60.0, 0.0, 20.0)}),
])
def test_box_and_cylinder_points_lie_on_their_surfaces(kind, extra):
    rig_spec = rig("default")
    spec = PrimitiveSpec(kind, (0.0, 0.0, 500.0), **extra)
    frame = render(rig_spec, SceneSpec(kind, (spec,)))
    from mirrorstereo.sim.scene import compile_scene
    prim = compile_scene(SceneSpec(kind, (spec,)), *scene_frame(rig_spec))[0]
    local = (frame.points_mm[frame.object_id == 1] - prim.centre) @ prim.R
    assert len(local) > 500
    if kind == "box":
        half = np.asarray(spec.size_mm) / 2
        on_face = np.min(np.abs(np.abs(local) - half), axis=1)
        assert np.max(on_face) < 1e-6 and np.all(np.abs(local) <= half + 1e-6)
    else:
        radial = np.hypot(local[:, 0], local[:, 1])
        on_side = np.abs(radial - spec.radius_mm) < 1e-6
        on_cap = np.abs(np.abs(local[:, 2]) - spec.height_mm / 2) < 1e-6
        assert np.all(on_side | on_cap) and on_side.any()


def test_checker_plane_is_clean():
    rig_spec = rig("planar")
    from mirrorstereo.sim.textures import TextureSpec
    plane = PrimitiveSpec("plane", (0.0, 0.0, 500.0), texture=TextureSpec(kind="checker", scale_mm=40.0))
    frame = render(rig_spec, SceneSpec("checker", (plane,), ambient=1.0))
    grey = frame.image[..., 1].astype(int)
    # two flat levels: neighbours differ only across square edges, so most of a row is constant
    same = np.mean(grey[:, 1:] == grey[:, :-1])
    assert same > 0.9 and len(np.unique(grey)) <= 4
