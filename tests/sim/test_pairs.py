"""mirrorstereo.sim.pairs: determinism and the correctness of the rendered disparity and occlusions."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import cv2
import numpy as np
import pytest

from mirrorstereo.check import ValueRangeError
from mirrorstereo.sim.pairs import Pair, make_pair

SIZE = (160, 112)  # (w, h), w != h so a swapped axis shows


def _digest(pair: Pair) -> str:
    h = hashlib.sha256()
    for array in (pair.left_bgr, pair.right_bgr, pair.disparity_px, pair.occluded):
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


def _warp_right(pair: Pair, disparity_px: np.ndarray) -> np.ndarray:
    """The right view resampled at x - d: reproduces the left view where the disparity is right."""
    height, width = disparity_px.shape
    map_x = (np.arange(width, dtype=np.float32)[None, :] - disparity_px).astype(np.float32)
    map_y = np.repeat(np.arange(height, dtype=np.float32)[:, None], width, axis=1)
    return cv2.remap(pair.right_bgr, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _error(pair: Pair, disparity_px: np.ndarray, mask: np.ndarray) -> np.ndarray:
    diff = np.abs(_warp_right(pair, disparity_px).astype(np.int16) - pair.left_bgr.astype(np.int16))
    return diff.max(axis=2)[mask]


def test_same_seed_same_bytes_even_in_a_fresh_process():
    first = _digest(make_pair(11, SIZE, 32.0))
    assert _digest(make_pair(11, SIZE, 32.0)) == first
    assert _digest(make_pair(12, SIZE, 32.0)) != first
    # A fresh interpreter has none of this process's caches (noise table, lattices): still the same bytes.
    code = ("import hashlib, numpy as np; from mirrorstereo.sim.pairs import make_pair; "
            "p = make_pair(11, (160, 112), 32.0); h = hashlib.sha256(); "
            "[h.update(np.ascontiguousarray(a).tobytes()) for a in (p.left_bgr, p.right_bgr, p.disparity_px, "
            "p.occluded)]; print(h.hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == first


def test_shapes_dtypes_and_range():
    pair = make_pair(3, SIZE, 40.0)
    assert pair.left_bgr.shape == (112, 160, 3) and pair.right_bgr.shape == (112, 160, 3)
    assert pair.left_bgr.dtype == np.uint8 and pair.disparity_px.dtype == np.float32
    assert pair.occluded.dtype == np.bool_ and pair.shape == (112, 160)
    assert 0.0 <= pair.disparity_px.min() and pair.disparity_px.max() <= 40.0


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_ground_truth_warps_right_onto_left(seed):
    pair = make_pair(seed, SIZE, 32.0, photometric=False)
    visible = ~pair.occluded
    # Tolerances: uint8 rounding of both views plus linear interpolation of a texture that the right view
    # already samples at sub-pixel positions, and pixels next to a depth edge (whose right-view neighbours
    # belong to another surface). Measured over seeds 0-39: median 0-2 levels, mean 0.6-3.9 levels.
    error = _error(pair, pair.disparity_px, visible)
    assert np.median(error) <= 2
    assert error.mean() < 5.0
    # The check can fail: the same warp with the disparity off by 1.5 px is far worse (3-11x measured).
    assert _error(pair, pair.disparity_px + 1.5, visible).mean() > 2.5 * error.mean()


def test_photometric_effects_keep_the_geometry():
    pair = make_pair(5, SIZE, 32.0, photometric=True)
    visible = ~pair.occluded
    # Gain, vignetting and noise differ per view, so only the comparison with a wrong disparity is fair.
    assert _error(pair, pair.disparity_px, visible).mean() < _error(pair, pair.disparity_px + 1.5, visible).mean()
    plain = make_pair(5, SIZE, 32.0, photometric=False)
    assert np.array_equal(pair.disparity_px, plain.disparity_px) and np.array_equal(pair.occluded, plain.occluded)
    assert not np.array_equal(pair.left_bgr, plain.left_bgr)


def test_occlusions_are_where_the_left_pixel_has_no_match():
    for seed in range(4):
        pair = make_pair(seed, SIZE, 32.0, photometric=False)
        x = np.arange(SIZE[0])[None, :]
        outside = x - pair.disparity_px < 0  # the match falls off the right image's left border
        assert np.all(pair.occluded[outside])
        assert 0.0 < pair.occluded.mean() < 0.5
        # An occluded pixel sees another surface at x - d in the right view: the warp disagrees there.
        inside = pair.occluded & ~outside
        if inside.sum() > 50:
            assert _error(pair, pair.disparity_px, inside).mean() > 2 * _error(pair, pair.disparity_px,
                                                                               ~pair.occluded).mean()


def test_bad_arguments_raise_typed_errors():
    with pytest.raises(ValueRangeError, match="seed"):
        make_pair(-1)
    with pytest.raises(ValueRangeError, match="max_disparity_px"):
        make_pair(0, SIZE, 0.0)
    with pytest.raises(ValueRangeError, match="size"):
        make_pair(0, (4, 100))
