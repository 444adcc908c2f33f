"""The shipped bundles (mirrorstereo/models/default and its half-resolution twin models/fast) load, agree with
each other and with their torch weights on a real frame, and give a dense refined disparity."""

from __future__ import annotations

import numpy as np
import pytest

from mirrorstereo.match import fill_holes, match
from mirrorstereo.match.refine_input import network_inputs
from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle
from mirrorstereo.runtime.pipeline import EdgePipeline
from tests.runtime.bundle_fixture import rendered_frame

FAST_BUNDLE = DEFAULT_BUNDLE.parent / "fast"


@pytest.fixture(scope="module", params=["default", "fast"])
def bundle(request):
    root = DEFAULT_BUNDLE if request.param == "default" else FAST_BUNDLE
    return Bundle.load(root)


def test_the_fast_bundle_is_the_default_at_half_resolution():
    full, half = Bundle.load(DEFAULT_BUNDLE), Bundle.load(FAST_BUNDLE)
    assert half.calib.rectified_size == tuple(round(n / 2) for n in full.calib.rectified_size)
    # the same rig: depth of a true disparity is the same at both resolutions (rescaled(0.5) exactly)
    expected = full.calib.rescaled(0.5)
    np.testing.assert_allclose(half.calib.left.P_rect, expected.left.P_rect, atol=1e-9)
    assert half.manifest["network"] == full.manifest["network"]


def test_onnx_reproduces_the_torch_weights_on_a_real_frame(bundle):
    import torch

    from mirrorstereo.refine.export import load_weights

    left, right = bundle.rectifier(rendered_frame())
    measured = match(left, right, bundle.matcher)
    filled = fill_holes(measured, left, bundle.fill)
    net = load_weights(bundle.root / "refine.pt")
    feed = network_inputs(left, right, filled, measured.valid, names=net.input_names)
    with torch.no_grad():
        expected = net(*(torch.from_numpy(feed[n]) for n in net.input_names))[0, 0].numpy()
    got = bundle.refiner("static")(left, right, measured, filled)
    # the contract: onnxruntime within 1e-3 px of torch (a flipped choice would be whole pixels)
    assert float(np.max(np.abs(got - expected))) < 1e-3


def test_the_edge_pipeline_gives_a_dense_refined_disparity_and_a_cloud(bundle):
    result = EdgePipeline(bundle)(rendered_frame(), objects=False)
    assert result.refined
    data = result.labels >= 0
    assert result.disparity.valid[data].mean() > 0.99 and len(result.cloud) > 0.9 * data.sum()
    assert result.segmented is None and result.object_depth_mm is None  # the fast path segments nothing


def test_the_edge_pipeline_takes_the_traced_depth_of_a_rig_fit_calibration(bundle):
    from mirrorstereo.recon import depth_from_disparity

    assert bundle.calib.traced is not None  # the shipped calibrations carry the rig fit
    pipeline = EdgePipeline(bundle)
    assert pipeline.depth_model == "traced"
    result = pipeline(rendered_frame(), objects=False)
    assert result.depth_model == "traced"
    disparity = result.disparity
    traced = depth_from_disparity(disparity.disparity_px, disparity.valid, bundle.calib, "traced")
    pinhole = depth_from_disparity(disparity.disparity_px, disparity.valid, bundle.calib, "pinhole")
    np.testing.assert_allclose(result.depth_mm, traced, rtol=1e-6)
    assert np.nanmax(np.abs(result.depth_mm / pinhole - 1)) > 1e-3  # not the pinhole's
    assert EdgePipeline(bundle, depth_model="pinhole")(rendered_frame(), objects=False).depth_model == "pinhole"
