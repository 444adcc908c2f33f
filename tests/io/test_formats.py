"""PFM, 16-bit PNG and PLY: exact round trips, the on-disk layout, and clear errors on bad files."""

import struct

import cv2
import numpy as np
import pytest

from mirrorstereo.check import InputError, ShapeError, ValueRangeError
from mirrorstereo.io import read_pfm, read_ply, read_png16, write_pfm, write_ply, write_png16


@pytest.fixture
def asymmetric_disparity():
    """(5, 7) float32: H != W and every row different, so a transposed or flipped read shows."""
    values = np.arange(35, dtype=np.float32).reshape(5, 7) * 0.37 + 1.0
    values[1, 2] = np.inf  # Middlebury's "no value"
    return values


# ---------------------------------------------------------------------------------------------- PFM


def test_pfm_round_trip_is_exact(tmp_path, asymmetric_disparity):
    write_pfm(tmp_path / "d.pfm", asymmetric_disparity)
    back = read_pfm(tmp_path / "d.pfm")
    assert back.dtype == np.float32 and back.shape == (5, 7)
    np.testing.assert_array_equal(back, asymmetric_disparity)  # inf compares equal to inf


def test_pfm_layout_is_middlebury(tmp_path, asymmetric_disparity):
    write_pfm(tmp_path / "d.pfm", asymmetric_disparity)
    data = (tmp_path / "d.pfm").read_bytes()
    header = b"Pf\n7 5\n-1\n"  # width first; negative scale = little-endian
    assert data.startswith(header)
    raster = np.frombuffer(data[len(header):], "<f4").reshape(5, 7)
    np.testing.assert_array_equal(raster[0], asymmetric_disparity[-1])  # bottom row stored first
    np.testing.assert_array_equal(raster[::-1], asymmetric_disparity)


def test_pfm_reads_big_endian_and_other_headers(tmp_path, asymmetric_disparity):
    # A positive scale means big-endian; fields may be separated by any whitespace.
    raster = np.ascontiguousarray(asymmetric_disparity[::-1], ">f4").tobytes()
    (tmp_path / "be.pfm").write_bytes(b"Pf\n7\t5\n2.0\n" + raster)
    np.testing.assert_array_equal(read_pfm(tmp_path / "be.pfm"), asymmetric_disparity)


@pytest.mark.parametrize("content, message", [
    (b"P5\n7 5\n-1\n" + bytes(140), "not a PFM"),
    (b"PF\n7 5\n-1\n" + bytes(420), "three-channel"),
    (b"Pf\n7 5\n-1\n" + bytes(139), "truncated"),
    (b"Pf\n7 5\n-1\n" + bytes(141), "trailing"),
    (b"Pf\n0 5\n-1\n", "malformed"),
    (b"", "empty"),
])
def test_pfm_malformed_files(tmp_path, content, message):
    path = tmp_path / "bad.pfm"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message) as error:
        read_pfm(path)
    assert "bad.pfm" in str(error.value)


def test_pfm_missing_file_and_bad_shape(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_pfm(tmp_path / "none.pfm")
    with pytest.raises(ShapeError):
        write_pfm(tmp_path / "d.pfm", np.zeros((2, 3, 3), np.float32))


# -------------------------------------------------------------------------------------------- PNG16


def test_png16_round_trip_is_exact_for_multiples_of_1_256(tmp_path):
    rng = np.random.default_rng(0)
    disparity_px = rng.integers(1, 65536, (5, 7)).astype(np.float32) / 256  # exactly representable
    valid = rng.random((5, 7)) > 0.3
    write_png16(tmp_path / "d.png", disparity_px, valid)
    back, back_valid = read_png16(tmp_path / "d.png")
    np.testing.assert_array_equal(back_valid, valid)
    np.testing.assert_array_equal(back[valid], disparity_px[valid])
    assert np.all(back[~valid] == 0)
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (5, 7)
    np.testing.assert_array_equal(raw[valid], disparity_px[valid] * 256)


def test_png16_rounds_to_1_256_and_keeps_tiny_valid_disparities_valid(tmp_path):
    write_png16(tmp_path / "d.png", np.array([[1.0 / 3, 0.0, 5.0]], np.float32), np.array([[1, 1, 0]], bool))
    back, valid = read_png16(tmp_path / "d.png")
    np.testing.assert_array_equal(valid, [[True, True, False]])
    assert back[0, 0] == np.round(256 / 3) / 256  # rounded, error <= 1/512 px
    assert back[0, 1] == 1 / 256  # a valid 0 px is stored as 1/256 px, not as a hole


@pytest.mark.parametrize("value", [-1.0, 256.0, np.nan])
def test_png16_rejects_unrepresentable_valid_values(tmp_path, value):
    with pytest.raises(ValueRangeError):
        write_png16(tmp_path / "d.png", np.array([[value, 1.0]], np.float32), np.array([[1, 1]], bool))
    # The same value at an invalid pixel is ignored.
    write_png16(tmp_path / "d.png", np.array([[value, 1.0]], np.float32), np.array([[0, 1]], bool))


def test_png16_rejects_8_bit_and_truncated_files(tmp_path):
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((4, 5, 3), np.uint8))
    with pytest.raises(InputError, match="16-bit"):
        read_png16(tmp_path / "rgb.png")
    write_png16(tmp_path / "d.png", np.ones((4, 5), np.float32), np.ones((4, 5), bool))
    (tmp_path / "cut.png").write_bytes((tmp_path / "d.png").read_bytes()[:20])
    with pytest.raises(InputError, match="cut.png"):
        read_png16(tmp_path / "cut.png")


# ---------------------------------------------------------------------------------------------- PLY


def test_ply_round_trip_and_exact_layout(tmp_path):
    points_mm = np.array([[1.5, -2.0, 300.25], [0.0, 1e3, 512.0]], np.float32)
    colors_bgr = np.array([[10, 20, 30], [200, 100, 0]], np.uint8)
    write_ply(tmp_path / "c.ply", points_mm, colors_bgr)
    back_points, back_colors = read_ply(tmp_path / "c.ply")
    np.testing.assert_array_equal(back_points, points_mm)
    np.testing.assert_array_equal(back_colors, colors_bgr)
    # What standard readers (MeshLab, Open3D, plyfile) expect: this exact header and packed records.
    header = (b"ply\nformat binary_little_endian 1.0\ncomment mirrorstereo point cloud, mm\n"
              b"element vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
              b"property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    records = b"".join(struct.pack("<fffBBB", *p, c[2], c[1], c[0]) for p, c in zip(points_mm, colors_bgr))
    assert (tmp_path / "c.ply").read_bytes() == header + records


def test_ply_without_colours_and_empty_cloud(tmp_path):
    write_ply(tmp_path / "p.ply", np.ones((3, 3)))
    points, colors = read_ply(tmp_path / "p.ply")
    assert colors is None and points.shape == (3, 3)
    write_ply(tmp_path / "e.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
    points, colors = read_ply(tmp_path / "e.ply")
    assert points.shape == (0, 3) and colors.shape == (0, 3)


def test_ply_input_errors(tmp_path):
    with pytest.raises(ShapeError):
        write_ply(tmp_path / "p.ply", np.ones((3, 2)))
    with pytest.raises(ValueRangeError):
        write_ply(tmp_path / "p.ply", np.array([[0.0, np.nan, 1.0]]))
    with pytest.raises(InputError, match="uint8"):
        write_ply(tmp_path / "p.ply", np.ones((1, 3)), np.ones((1, 3), np.float32))
    assert not (tmp_path / "p.ply").exists()  # a failed write leaves nothing behind


def test_ply_malformed_files(tmp_path):
    write_ply(tmp_path / "c.ply", np.ones((4, 3)), np.ones((4, 3), np.uint8))
    data = (tmp_path / "c.ply").read_bytes()
    cases = {
        "cut.ply": (data[:-1], "truncated"),
        "ascii.ply": (data.replace(b"binary_little_endian", b"ascii"), "format"),
        "nothing.ply": (b"hello", "not a PLY"),
        "list.ply": (b"ply\nformat binary_little_endian 1.0\nelement face 1\n"
                     b"property list uchar int vertex_indices\nend_header\n", "list"),
    }
    for name, (content, message) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError, match=message) as error:
            read_ply(tmp_path / name)
        assert name in str(error.value)


def test_writes_are_atomic(tmp_path, asymmetric_disparity, monkeypatch):
    # A writer that fails halfway must leave the previous file intact and no temporary behind.
    write_pfm(tmp_path / "d.pfm", asymmetric_disparity)
    before = (tmp_path / "d.pfm").read_bytes()
    monkeypatch.setattr(cv2, "imwrite", lambda *args: False)
    with pytest.raises(InputError):
        write_png16(tmp_path / "d.png", np.ones((2, 2), np.float32), np.ones((2, 2), bool))
    assert (tmp_path / "d.pfm").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.pfm"]
