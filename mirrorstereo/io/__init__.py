"""File formats and the numpy/OpenCV border: images, YAML, PFM, 16-bit PNG, PLY, atomic writes."""

from mirrorstereo.io.atomic import atomic_path, atomic_write_bytes, atomic_write_text, check_writable
from mirrorstereo.io.formats import (read_npz, read_pfm, read_ply, read_png16, write_npz, write_pfm, write_ply,
                                     write_png16)
from mirrorstereo.io.image import read_image, write_image
from mirrorstereo.io.yamlio import load_yaml, save_yaml

__all__ = [
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_writable",
    "load_yaml",
    "read_image",
    "read_npz",
    "read_pfm",
    "read_ply",
    "read_png16",
    "save_yaml",
    "write_image",
    "write_npz",
    "write_pfm",
    "write_ply",
    "write_png16",
]
