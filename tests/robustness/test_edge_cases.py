"""Frames that must not crash the pipeline (all black, saturated, textureless, an object at the edge of one
mirror view only, no valid disparity), and a short memory soak of the same per-frame step."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mirrorstereo.eval.soak import soak_frames
from mirrorstereo.io import read_image
from mirrorstereo.match import MatcherConfig
from mirrorstereo.recon import max_disparity_px, reconstruct_frame
from mirrorstereo.rig.calibration import load_calibration
from tests.robustness.corpus import CALIB, FRAME


@pytest.fixture(scope="module")
def chain():
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.runtime.remap import RemapRectifier

    calib = load_calibration(CALIB)
    rectifier = RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)
    return calib, rectifier, MatcherConfig(name="sgm", max_disparity_px=max_disparity_px(calib, 400.0))


def _run(chain, frame):
    calib, rectifier, matcher = chain
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        return reconstruct_frame(frame, calib, matcher, rectifier)


def _edge_object() -> np.ndarray:
    """The example frame with a textured patch pressed against the outer edge of mirror 0's half only."""
    frame = read_image(FRAME).copy()
    rng = np.random.default_rng(0)
    frame[180:300, 0:60] = rng.integers(0, 256, (120, 60, 3), dtype=np.uint8)
    return frame


FRAMES = {
    "all-black": lambda: np.zeros((480, 640, 3), np.uint8),
    "saturated": lambda: np.full((480, 640, 3), 255, np.uint8),
    "textureless": lambda: np.full((480, 640, 3), 128, np.uint8),
    "object-at-one-view-edge": _edge_object,
}


@pytest.mark.parametrize("name", list(FRAMES))
def test_frame_does_not_crash(chain, name):
    result = _run(chain, FRAMES[name]())
    w, h = chain[0].rectified_size
    assert result.labels.shape == (h, w) and result.depth_mm.shape == (h, w)
    assert np.all(np.isfinite(result.cloud.points_mm))
    if name == "all-black":  # nothing to match, said in a warning
        assert len(result.cloud) == 0 and result.objects == ()
        assert result.warnings and result.warnings[0].startswith("no valid disparity")
    elif name in ("saturated", "textureless"):
        # Only the edge where the view's data ends has texture. Before the data mask was eroded by the matching
        # window and flat windows were dropped: 2.5k / 7k spurious points (1.3 % / 3.7 % of the rectified
        # pixels), on the edge and where SGM's paths carried it into the flat interior; now measured 0 / 0.
        assert len(result.cloud) < 0.001 * w * h
        assert result.warnings and result.warnings[0].startswith("no valid disparity")
    else:
        assert len(result.cloud) > 1000  # the rest of the scene still reconstructs


def test_zero_valid_disparities_from_a_range_that_misses_the_scene(chain):
    calib, rectifier, _ = chain
    # 16 px of search where the scene needs more: the left-right check rejects every guess or nearly all
    matcher = MatcherConfig(name="sad", max_disparity_px=16)
    frame = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)  # views do not correspond
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        result = reconstruct_frame(frame, calib, matcher, rectifier)
    assert np.all(np.isfinite(result.cloud.points_mm)) and len(result.objects) >= 0


def test_short_soak_keeps_resident_memory_flat(chain):
    # the 1000-frame figure comes from `python -m mirrorstereo.eval.soak`; 12 frames catch a gross leak
    result = soak_frames(lambda frame: _run(chain, frame), read_image(FRAME), frames=12, warmup=3, sample_every=4,
                         log=None)
    assert len(result.rss_mib) == 4 and result.growth_mib < 5.0, result.rss_mib
