"""The edge paths: cv2.remap maps and ONNX reproduce the torch Rectifier; the rectification figure."""

import numpy as np
import onnxruntime as ort
import pytest
import torch
from tests.rectify.example_rig import smooth_frame

from mirrorstereo.io import read_image
from mirrorstereo.rectify import Rectifier, export_onnx, rectification_maps, write_rectified
from mirrorstereo.runtime.remap import RemapRectifier

# both paths evaluate exact bilinear weights (OpenCV float maps have no 1/32 px table), so they differ only by
# float32 rounding; 1e-3 in [0, 1] is the brief's bound, measured ~1e-6
PARITY_TOL = 1e-3


def torch_views(calib, frame_bgr_float):
    frame = torch.from_numpy(frame_bgr_float).permute(2, 0, 1)[None]
    with torch.no_grad():
        return [v[0].permute(1, 2, 0).numpy() for v in Rectifier(calib)(frame)]


def interior(valid):
    """Valid pixels whose 4-neighbours are valid too (away from the data's border)."""
    inner = valid.copy()
    inner[1:] &= valid[:-1]
    inner[:-1] &= valid[1:]
    inner[:, 1:] &= valid[:, :-1]
    inner[:, :-1] &= valid[:, 1:]
    return inner


def test_remap_maps_reproduce_the_torch_rectifier(calib):
    remap = RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)
    assert remap.rectified_size == calib.rectified_size
    frame = smooth_frame(calib.frame_size)
    reference = torch_views(calib, frame)
    torch_valid = [v[0, 0].numpy() for v in Rectifier(calib).valid_masks()]
    for expected, got, valid, torch_mask in zip(reference, remap(frame), remap.valid_masks(), torch_valid):
        # the maps encode the mask (float32 rounding at the frame edge may flip a pixel or two)
        assert (valid != torch_mask).sum() <= 2
        assert np.abs(got - expected)[interior(valid)].max() < PARITY_TOL
        assert np.abs(got - expected).max() < 0.05  # edge pixels too, up to a mask flip's blend
    # uint8 in, uint8 out: OpenCV rounds the same bilinear value to the nearest level
    frame_u8 = np.round(frame * 255).astype(np.uint8)
    reference = torch_views(calib, frame_u8.astype(np.float32) / 255)
    for expected, got, valid in zip(reference, remap(frame_u8), remap.valid_masks()):
        assert got.dtype == np.uint8
        assert np.abs(got / 255.0 - expected)[interior(valid)].max() <= 0.5 / 255 + PARITY_TOL


@pytest.fixture(scope="module")
def onnx_files(calib, tmp_path_factory):
    folder = tmp_path_factory.mktemp("onnx")
    rectifier = Rectifier(calib)
    return (export_onnx(rectifier, folder / "dynamic.onnx", dynamic_batch=True),
            export_onnx(rectifier, folder / "static.onnx", dynamic_batch=False))


def session(path):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def test_onnx_matches_torch_at_another_batch_size(calib, onnx_files):
    dynamic, static = onnx_files
    w, h = calib.frame_size
    frames = np.stack([smooth_frame(calib.frame_size, seed) for seed in range(3)]).transpose(0, 3, 1, 2)
    with torch.no_grad():
        expected = Rectifier(calib)(torch.from_numpy(frames))
    # traced at batch 1, run at batch 3
    left, right = session(dynamic).run(["left", "right"], {"frame": frames})
    assert left.shape == (3, 3, calib.rectified_size[1], calib.rectified_size[0])
    for got, want in zip((left, right), expected):
        assert np.abs(got - want.numpy()).max() < PARITY_TOL
    left, _ = session(static).run(["left", "right"], {"frame": frames[:1]})
    assert np.abs(left - expected[0][:1].numpy()).max() < PARITY_TOL
    with pytest.raises(Exception, match="(?i)dimension|shape"):
        session(static).run(None, {"frame": frames})  # the static model is batch 1 only
    with pytest.raises(Exception, match="(?i)dimension|shape"):
        session(dynamic).run(None, {"frame": np.zeros((1, 3, w, h), np.float32)})  # H, W are fixed


def test_write_rectified_figure(calib, tmp_path):
    frame = np.round(smooth_frame(calib.frame_size) * 255).astype(np.uint8)
    paths = write_rectified(frame, calib, tmp_path / "figure", line_spacing_px=20)
    assert [p.name for p in paths] == ["left.png", "right.png", "side_by_side.png"]
    left, right, pair = (read_image(p) for p in paths)
    w, h = calib.rectified_size
    assert left.shape == right.shape == (h, w, 3) and pair.shape == (h, 2 * w, 3)
    remap = RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)
    for written, edge in zip((left, right), remap(frame)):
        assert np.abs(written.astype(int) - edge).max() <= 1  # both round the same bilinear value
    lines = np.all(pair == (0, 255, 0), axis=(1, 2))
    assert np.flatnonzero(lines).tolist() == list(range(20, h, 20))
    np.testing.assert_array_equal(pair[~lines, :w], left[~lines])
    assert not list(tmp_path.glob("figure/.*"))  # no temporary files left behind
