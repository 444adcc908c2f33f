"""Disparity and point-cloud files: PFM (Middlebury), 16-bit PNG (KITTI-style) and binary PLY; numpy archives.

* **PFM**: single channel ``Pf``, float32, a negative scale for little-endian data, rows stored from the
  bottom of the image to the top; +inf marks pixels without a value (Middlebury's convention). The
  scale's magnitude is written as 1 and ignored on reading, as Middlebury's own tools do.
* **PNG16**: uint16 ``round(disparity_px * 256)``, 0 = no value; disparities up to 255.996 px with a
  resolution of 1/256 px.
* **PLY**: ``binary_little_endian 1.0``, one ``vertex`` element with ``float x, y, z`` (mm) and
  optionally ``uchar red, green, blue``.
* **NPZ**: named arrays (``numpy.savez``), read without pickles.

Writers write atomically (:func:`mirrorstereo.io.atomic.atomic_path`); readers raise
:class:`~mirrorstereo.check.InputError` naming the file and the problem.

Example:
    >>> import tempfile, pathlib, numpy as np
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> disparity_px = np.array([[1.5, np.inf], [3.25, 4.0]], np.float32)
    >>> write_pfm(folder / "d.pfm", disparity_px)
    >>> read_pfm(folder / "d.pfm")
    array([[1.5 ,  inf],
           [3.25, 4.  ]], dtype=float32)
    >>> write_png16(folder / "d.png", disparity_px, np.isfinite(disparity_px))
    >>> read_png16(folder / "d.png")[1]
    array([[ True, False],
           [ True,  True]])
"""

from __future__ import annotations

import os
import re
import zipfile
from pathlib import Path

import cv2
import numpy as np

from mirrorstereo.check import InputError, ValueRangeError, check_finite, check_shape
from mirrorstereo.io.atomic import atomic_path, atomic_write_bytes

PNG16_SCALE = 256  # 16-bit PNG disparity: 1 unit = 1/256 px (KITTI's convention)

# "Pf", width, height, scale, then exactly one whitespace byte before the raster.
_PFM_HEADER = re.compile(rb"\A(P[fF])\s+(\d+)\s+(\d+)\s+([-+]?[0-9.]+(?:[eE][-+]?\d+)?)\s")

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_bytes(path: Path) -> bytes:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    data = path.read_bytes()
    if not data:
        raise InputError(f"{path}: empty file")
    return data


def write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray], compressed: bool = False) -> None:
    """Write named arrays to an ``.npz`` file atomically (``compressed``: deflated, ``numpy.savez_compressed``).

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.npz"
        >>> write_npz(path, {"depth_mm": np.array([1.5, 2.0])}, compressed=True)
        >>> read_npz(path)["depth_mm"].tolist()
        [1.5, 2.0]
    """
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        # a file object, so that numpy does not append ".npz" to the temporary name
        (np.savez_compressed if compressed else np.savez)(handle, **arrays)


def read_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file, by name (no pickled objects).

    Raises:
        InputError: naming the file, if it is missing or not a readable archive.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise InputError(f"{path}: not a readable .npz file ({err.__class__.__name__})") from None


def write_pfm(path: str | os.PathLike, disparity_px: np.ndarray) -> None:
    """Write a disparity map as a Middlebury PFM.

    Args:
        path: target file.
        disparity_px: (H, W) float disparity, px; put +inf at pixels without a value (NaN is written as
            is, but Middlebury's tools expect inf).
    """
    disparity_px = np.asarray(disparity_px)
    check_shape(disparity_px, ("H", "W"), "disparity_px")
    height, width = disparity_px.shape
    header = f"Pf\n{width} {height}\n-1\n".encode("ascii")  # negative scale: little-endian
    raster = np.ascontiguousarray(disparity_px[::-1], dtype="<f4")  # PFM stores the bottom row first
    atomic_write_bytes(path, header + raster.tobytes())


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Read a single-channel PFM written by :func:`write_pfm`, Middlebury or any other tool.

    Returns:
        (H, W) float32 in native byte order, top row first; +inf where the file has no value.

    Raises:
        InputError: missing file, not a ``Pf`` header, three-channel ``PF``, truncated or oversized data.
    """
    path = Path(path)
    data = _read_bytes(path)
    header = _PFM_HEADER.match(data)
    if header is None:
        raise InputError(f"{path}: not a PFM file (expected a 'Pf' header with width, height and scale)")
    kind, width, height, scale = header.groups()
    if kind == b"PF":
        raise InputError(f"{path}: three-channel PFM ('PF'); a disparity map must be single channel ('Pf')")
    width, height, scale = int(width), int(height), float(scale)
    if width == 0 or height == 0 or scale == 0:
        raise InputError(f"{path}: malformed PFM header (width {width}, height {height}, scale {scale})")
    expected = 4 * width * height
    raster = data[header.end():]
    if len(raster) != expected:
        problem = "truncated" if len(raster) < expected else "has trailing bytes"
        raise InputError(f"{path}: PFM data {problem}: expected {expected} bytes for {width}x{height}, "
                         f"got {len(raster)}")
    values = np.frombuffer(raster, dtype="<f4" if scale < 0 else ">f4").reshape(height, width)
    return np.ascontiguousarray(values[::-1], dtype=np.float32)


def write_png16(path: str | os.PathLike, disparity_px: np.ndarray, valid: np.ndarray) -> None:
    """Write a disparity map as a 16-bit PNG: ``round(disparity_px * 256)``, 0 where not ``valid``.

    A valid disparity below 1/512 px would round to 0 and read back as a hole; it is stored as 1
    (1/256 px) instead.

    Args:
        path: target file (``.png``).
        disparity_px: (H, W) float disparity, px; at valid pixels finite and in [0, 65535 / 256].
        valid: (H, W) bool.

    Raises:
        ValueRangeError: a valid disparity is negative, non-finite or too large for 16 bits.
    """
    disparity_px = np.asarray(disparity_px)
    check_shape(disparity_px, ("H", "W"), "disparity_px")
    valid = np.asarray(valid)
    check_shape(valid, disparity_px.shape, "valid")
    valid = valid.astype(bool)
    values = disparity_px[valid].astype(np.float64)
    check_finite(values, "disparity_px at valid pixels")
    limit = np.iinfo(np.uint16).max / PNG16_SCALE
    if values.size and (values.min() < 0 or values.max() > limit):
        raise ValueRangeError(f"disparity_px at valid pixels: expected values in [0, {limit:.3f}] px for a "
                              f"16-bit PNG, got [{values.min()}, {values.max()}]")
    encoded = np.zeros(disparity_px.shape, np.uint16)
    encoded[valid] = np.maximum(np.rint(values * PNG16_SCALE), 1).astype(np.uint16)
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), encoded):
            raise InputError(f"{path}: OpenCV could not write the 16-bit PNG")


def read_png16(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a 16-bit disparity PNG.

    Returns:
        disparity_px: (H, W) float32 px (``value / 256``; 0 at holes).
        valid: (H, W) bool, False where the file holds 0.

    Raises:
        InputError: missing, unreadable, or not a single-channel 16-bit image.
    """
    path = Path(path)
    data = _read_bytes(path)
    encoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if encoded is None:
        raise InputError(f"{path}: not a readable PNG (truncated or unknown format)")
    if encoded.dtype != np.uint16 or encoded.ndim != 2:
        channels = 1 if encoded.ndim == 2 else encoded.shape[2]
        raise InputError(f"{path}: expected a single-channel 16-bit disparity PNG, got {channels} channel(s) "
                         f"of {encoded.dtype}")
    return (encoded.astype(np.float32) / PNG16_SCALE), encoded > 0


def write_ply(path: str | os.PathLike, points_mm: np.ndarray, colors_bgr: np.ndarray | None = None) -> None:
    """Write a coloured point cloud as binary little-endian PLY (MeshLab, CloudCompare, Open3D read it).

    Args:
        path: target file (``.ply``).
        points_mm: (N, 3) float x, y, z in mm, finite (stored as float32).
        colors_bgr: (N, 3) uint8 BGR colours (stored as red, green, blue), or None for no colour.
    """
    points_mm = np.asarray(points_mm)
    check_shape(points_mm, ("N", 3), "points_mm")
    check_finite(points_mm, "points_mm")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors_bgr is not None:
        colors_bgr = np.asarray(colors_bgr)
        check_shape(colors_bgr, (points_mm.shape[0], 3), "colors_bgr")
        if colors_bgr.dtype != np.uint8:
            raise InputError(f"colors_bgr: expected dtype uint8, got {colors_bgr.dtype}")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(points_mm.shape[0], dtype=np.dtype(fields))
    for axis, name in enumerate("xyz"):
        vertices[name] = points_mm[:, axis]
    if colors_bgr is not None:
        vertices["red"], vertices["green"], vertices["blue"] = colors_bgr[:, 2], colors_bgr[:, 1], colors_bgr[:, 0]
    lines = ["ply", "format binary_little_endian 1.0", "comment mirrorstereo point cloud, mm",
             f"element vertex {len(vertices)}"]
    lines += [f"property {'float' if kind == '<f4' else 'uchar'} {name}" for name, kind in fields]
    lines.append("end_header")
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode("ascii") + vertices.tobytes())


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Read the vertices of a binary little-endian PLY with scalar properties (e.g. from :func:`write_ply`).

    Returns:
        points_mm: (N, 3) float32 x, y, z.
        colors_bgr: (N, 3) uint8 BGR, or None if the file has no red/green/blue.

    Raises:
        InputError: missing file, bad header, ASCII/big-endian format, list properties, no x/y/z, or fewer
            bytes than the header announces.
    """
    path = Path(path)
    data = _read_bytes(path)
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise InputError(f"{path}: not a PLY file (expected 'ply' ... 'end_header')")
    try:
        header = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise InputError(f"{path}: PLY header is not ASCII") from None
    body = data[end + len(b"end_header\n"):]
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if words[1:2] != ["binary_little_endian"]:
                raise InputError(f"{path}: unsupported PLY format {' '.join(words[1:])!r} "
                                 f"(expected binary_little_endian)")
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                raise InputError(f"{path}: PLY list properties are not supported ({line.strip()!r})")
            if len(words) != 3 or words[1] not in _PLY_TYPES:
                raise InputError(f"{path}: malformed PLY property line {line.strip()!r}")
            elements[-1][2].append((words[2], "<" + _PLY_TYPES[words[1]]))
        else:
            raise InputError(f"{path}: malformed PLY header line {line.strip()!r}")
    offset = 0
    for name, count, properties in elements:
        dtype = np.dtype(properties)
        size = count * dtype.itemsize
        if name != "vertex":
            offset += size  # elements before the vertices are skipped, those after are ignored
            continue
        if len(body) < offset + size:
            raise InputError(f"{path}: PLY data truncated: {count} vertices need {size} bytes, got "
                             f"{max(len(body) - offset, 0)}")
        vertices = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
        names = set(dtype.names or ())
        if not {"x", "y", "z"} <= names:
            raise InputError(f"{path}: PLY vertices have no x, y, z properties")
        points = np.stack([vertices[axis] for axis in "xyz"], axis=1).astype(np.float32)
        colors = None
        if {"red", "green", "blue"} <= names:
            colors = np.stack([vertices[c] for c in ("blue", "green", "red")], axis=1).astype(np.uint8)
        return points, colors
    raise InputError(f"{path}: PLY file has no vertex element")
