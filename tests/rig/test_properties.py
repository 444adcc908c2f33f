"""Property tests (hypothesis): round trips of the distortion model, both depth models and rig files."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.rig import depth, optics
from mirrorstereo.rig.spec import MirrorSpec, load_rig, save_rig

finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(k1=st.floats(-0.3, 0.3, **finite), k2=st.floats(-0.1, 0.1, **finite), k3=st.floats(-0.02, 0.02, **finite),
       x=st.floats(-0.6, 0.6, **finite), y=st.floats(-0.6, 0.6, **finite))
def test_distort_undistort_round_trip(k1, k2, k3, x, y):
    k = (k1, k2, k3)
    xy = np.array([[x, y]])
    r = math.hypot(x, y)
    # the inverse is defined only where the radial map still increases (before its fold)
    slope = 1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6
    if slope < 0.2:
        return
    back = optics.undistort_normalised(optics.distort_normalised(xy, k), k)
    np.testing.assert_allclose(back, xy, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(z=st.floats(50.0, 1e5, **finite), f=st.floats(100.0, 3000.0, **finite), b=st.floats(5.0, 500.0, **finite))
def test_pinhole_depth_round_trip(z, f, b):
    d = depth.disparity_pinhole(np.array([z]), f, b)
    assert math.isclose(float(depth.depth_pinhole(d, f, b)[0]), z, rel_tol=1e-12)


@settings(max_examples=200, deadline=None)
@given(d=st.floats(1e-4, 5.0, **finite), k=st.floats(50.0, 400.0, **finite), F=st.floats(50.0, 5000.0, **finite),
       lam=st.floats(1.0, 50.0, **finite), b=st.floats(10.0, 300.0, **finite))
def test_mirror_depth_round_trip(d, k, F, lam, b):
    z = depth.depth_mirror(np.array([d]), k, F, lam, b)
    assert math.isclose(float(depth.disparity_mirror(z, k, F, lam, b)[0]), d, rel_tol=1e-9)


@settings(max_examples=40, deadline=None)
@given(radius=st.one_of(st.just(math.inf), st.floats(200.0, 5000.0, **finite)),
       aperture=st.floats(50.0, 300.0, **finite), yaw=st.floats(5.0, 25.0, **finite))
def test_rig_file_round_trip(tmp_path_factory, radius, aperture, yaw):
    base = load_rig(CONFIG_ROOT / "rig" / "default.yaml")
    a = math.radians(yaw)
    mirrors = tuple(MirrorSpec(m.name, m.vertex_mm, (-side * math.sin(a), -0.64, -0.74), radius, aperture)
                    for side, m in zip((-1, 1), base.mirrors))
    from dataclasses import replace
    rig = replace(base, mirrors=mirrors)
    path = tmp_path_factory.mktemp("rig") / "rig.yaml"
    save_rig(path, rig)
    assert load_rig(path) == rig
