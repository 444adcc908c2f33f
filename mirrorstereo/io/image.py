"""Images at the OpenCV border: (H, W, 3) uint8 BGR, read and written with clear errors.

Example:
    >>> import tempfile, pathlib, numpy as np
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "frame.png"
    >>> write_image(path, np.full((4, 6, 3), 7, np.uint8))
    >>> read_image(path).shape
    (4, 6, 3)
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from mirrorstereo.check import InputError
from mirrorstereo.io.atomic import atomic_path


def to_bgr_uint8(image: np.ndarray, name: str = "image") -> np.ndarray:
    """Convert a grey, BGRA, 16-bit or float [0, 1] image to (H, W, 3) uint8 BGR.

    16-bit images are scaled by 1/257 (full range to full range); float images must lie in [0, 1].
    """
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3 or image.shape[2] not in (1, 3, 4):
        raise InputError(f"{name}: expected a grey, BGR or BGRA image, got shape {image.shape}")
    if image.dtype == np.uint16:
        image = np.round(image / 257.0).astype(np.uint8)
    elif image.dtype.kind == "f":
        if not np.all(np.isfinite(image)):
            raise InputError(f"{name}: image holds NaN or inf")
        image = np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise InputError(f"{name}: expected an 8- or 16-bit image, got dtype {image.dtype}")
    if image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    elif image.shape[2] == 4:
        image = image[:, :, :3]
    return np.ascontiguousarray(image)


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 BGR; grey and 16-bit files are converted.

    Raises:
        InputError: the file is missing, empty, truncated or not an image.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not an image file")
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    data = np.fromfile(path, dtype=np.uint8)
    if data.size == 0:
        raise InputError(f"{path}: empty file")
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: not a readable image (truncated or unknown format)")
    if image.dtype.kind == "f" and np.all(np.isfinite(image)) and (image.min() < 0 or image.max() > 1):
        # clipping would silently turn e.g. a 0..255 float file into a white frame
        raise InputError(f"{path}: a float image must hold values in [0, 1], got {image.min():.4g}..{image.max():.4g}")
    return to_bgr_uint8(image, str(path))


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an image atomically; the format follows the extension (``.png``, ``.jpg``...)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise InputError(f"{path}: OpenCV could not write this image format")
