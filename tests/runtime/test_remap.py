"""RemapRectifier: cv2.remap over saved maps, torch-free, with the torch sampler's conventions."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from mirrorstereo.check import InputError, ShapeError
from mirrorstereo.runtime.remap import RemapRectifier

FRAME_SIZE = (11, 7)  # (w, h), W != H so that a swapped axis shows


def identity_maps(w, h):
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    return u, v


def bilinear_zero_border(image, map_x, map_y):
    """Reference sampler: bilinear between pixel centres, 0 outside (torch's grid_sample, zeros padding)."""
    h, w = image.shape[:2]
    x0, y0 = np.floor(map_x).astype(int), np.floor(map_y).astype(int)
    out = np.zeros(map_x.shape + image.shape[2:])
    for dy in (0, 1):
        for dx in (0, 1):
            xx, yy = x0 + dx, y0 + dy
            inside = (xx >= 0) & (xx < w) & (yy >= 0) & (yy < h)
            weight = np.abs(1 - dx - (map_x - x0)) * np.abs(1 - dy - (map_y - y0)) * inside
            out += image[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)] * weight[..., None]
    return out


def test_identity_and_flip_maps_return_the_pixels_exactly():
    w, h = FRAME_SIZE
    u, v = identity_maps(w, h)
    rectifier = RemapRectifier((u, v), (w - 1 - u, v), FRAME_SIZE)
    frame = np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)
    left, right = rectifier(frame)
    np.testing.assert_array_equal(left, frame)
    np.testing.assert_array_equal(right, frame[:, ::-1])
    assert rectifier.rectified_size == FRAME_SIZE
    assert all(mask.all() for mask in rectifier.valid_masks())


def test_subpixel_sampling_is_exact_bilinear_with_zero_border():
    w, h = FRAME_SIZE
    rng = np.random.default_rng(1)
    # sources from 1.5 px outside the frame to 1.5 px past it: the border blends with zeros, as in torch
    map_x = rng.uniform(-1.5, w + 0.5, (5, 9)).astype(np.float32)
    map_y = rng.uniform(-1.5, h + 0.5, (5, 9)).astype(np.float32)
    map_x[0, :3] = [-0.5, 0.0, w - 1]  # half outside, the first and the last pixel centre
    map_y[0, :3] = [2.0, 0.0, h - 1]
    rectifier = RemapRectifier((map_x, map_y), (map_x, map_y), FRAME_SIZE)
    frame = rng.random((h, w, 3), dtype=np.float32)
    expected = bilinear_zero_border(frame.astype(np.float64), map_x.astype(np.float64), map_y.astype(np.float64))
    left, _ = rectifier(frame)
    assert np.abs(left - expected).max() < 1e-5  # float32 arithmetic
    np.testing.assert_allclose(left[0, :3], [frame[2, 0] / 2, frame[0, 0], frame[h - 1, w - 1]], atol=1e-6)
    frame_u8 = np.round(frame * 255).astype(np.uint8)
    left_u8, _ = rectifier(frame_u8)
    expected_u8 = bilinear_zero_border(frame_u8.astype(np.float64), map_x.astype(np.float64),
                                       map_y.astype(np.float64))
    assert np.abs(left_u8 - expected_u8).max() <= 0.5 + 1e-3  # rounding to the nearest level only
    valid, _ = rectifier.valid_masks()
    np.testing.assert_array_equal(valid, (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1))


def test_save_load_round_trip(tmp_path):
    w, h = FRAME_SIZE
    u, v = identity_maps(6, 5)
    rectifier = RemapRectifier((u + 0.25, v), (u, v + 0.5), FRAME_SIZE)
    path = tmp_path / "maps" / "rectify.npz"
    rectifier.save(path)
    assert [p.name for p in path.parent.iterdir()] == ["rectify.npz"]
    loaded = RemapRectifier.load(path, frame_size=FRAME_SIZE, rectified_size=(6, 5))
    frame = np.random.default_rng(2).integers(0, 256, (h, w, 3), dtype=np.uint8)
    for a, b in zip(rectifier(frame), loaded(frame)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(InputError, match=r"frame_size: expected \(640, 480\), got \(11, 7\)"):
        RemapRectifier.load(path, frame_size=(640, 480))
    with pytest.raises(InputError, match="rectified_size"):
        RemapRectifier.load(path, rectified_size=(5, 6))


def write_npz(path, **arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


@pytest.mark.parametrize("case, message", [
    ("missing", "file not found"),
    ("garbage", "not a readable .npz"),
    ("foreign", "not a mirrorstereo remap file"),
    ("no_right", "right_map_x: missing"),
    ("float64", "left map_x: expected dtype float32"),
    ("mismatch", r"right maps: expected shape \(5, 6\)"),
    ("nan", "finite"),
    ("bad_size", "frame_size: expected 2 integers"),
])
def test_malformed_files_raise_input_error(tmp_path, case, message):
    u, v = identity_maps(6, 5)
    good = dict(left_map_x=u, left_map_y=v, right_map_x=u, right_map_y=v, frame_size=np.array(FRAME_SIZE),
                mirrorstereo_remap=np.asarray(1))
    path = tmp_path / "maps.npz"
    if case == "garbage":
        path.write_bytes(b"not a zip file at all")
    elif case == "foreign":
        write_npz(path, **{k: a for k, a in good.items() if k != "mirrorstereo_remap"})
    elif case == "no_right":
        write_npz(path, **{k: a for k, a in good.items() if not k.startswith("right_map_x")})
    elif case == "float64":
        write_npz(path, **{**good, "left_map_x": u.astype(np.float64)})
    elif case == "mismatch":
        write_npz(path, **{**good, "right_map_x": u[:4, :4], "right_map_y": v[:4, :4]})
    elif case == "nan":
        write_npz(path, **{**good, "left_map_y": np.full_like(v, np.nan)})
    elif case == "bad_size":
        write_npz(path, **{**good, "frame_size": np.array([11.0, 7.0, 1.0])})
    with pytest.raises(InputError, match=message) as info:
        RemapRectifier.load(path)
    assert str(path) in str(info.value)


def test_bad_frames_and_maps_raise_typed_errors():
    w, h = FRAME_SIZE
    u, v = identity_maps(w, h)
    rectifier = RemapRectifier((u, v), (u, v), FRAME_SIZE)
    with pytest.raises(ShapeError, match=r"frame_bgr: expected shape \(7, 11, 3\), got \(11, 7, 3\)"):
        rectifier(np.zeros((w, h, 3), np.uint8))
    with pytest.raises(InputError, match="dtype uint8"):
        rectifier(np.zeros((h, w, 3), np.uint16))
    with pytest.raises(InputError, match="numpy array"):
        rectifier([[0]])
    with pytest.raises(InputError, match="map_y: expected shape"):
        RemapRectifier((u, v[:3]), (u, v), FRAME_SIZE)
    with pytest.raises(InputError, match="frame_size"):
        RemapRectifier((u, v), (u, v), (0, 7))


def test_imports_and_runs_without_torch(tmp_path):
    script = textwrap.dedent("""
        import sys
        sys.modules["torch"] = None  # any "import torch" now raises ImportError
        import numpy as np
        from mirrorstereo.runtime.remap import RemapRectifier
        v, u = np.mgrid[0:4, 0:6].astype(np.float32)
        left, right = RemapRectifier((u, v), (5 - u, v), (6, 4))(np.zeros((4, 6, 3), np.uint8))
        assert "torch" not in [m.split(".")[0] for m, mod in sys.modules.items() if mod is not None]
        print("ok", left.shape)
    """)
    repo = Path(__file__).resolve().parents[2]  # so that the child imports this checkout's mirrorstereo
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=repo)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok (4, 6, 3)"
