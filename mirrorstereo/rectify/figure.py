"""The rectification figure: both rectified views and a side-by-side pair with horizontal guide lines.

On a correctly rectified pair every scene point lies on the same row in both views, so features cross the
guide lines at the same height on the left and the right.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from mirrorstereo.check import InputError, check_shape
from mirrorstereo.io.image import to_bgr_uint8, write_image
from mirrorstereo.rectify.module import Rectifier
from mirrorstereo.rig.calibration import RigCalibration

GUIDE_BGR = (0, 255, 0)


def draw_guide_lines(image: np.ndarray, spacing_px: int, color_bgr: tuple[int, int, int] = GUIDE_BGR
                     ) -> np.ndarray:
    """Copy of ``image`` with a 1 px horizontal line on every row ``k * spacing_px``, k >= 1.

    Args:
        image: (h, w, 3) uint8 BGR.
        spacing_px: distance between lines, px (>= 1).

    Returns:
        (h, w, 3) uint8 BGR.

    Example:
        >>> out = draw_guide_lines(np.zeros((5, 4, 3), np.uint8), 2)
        >>> out[:, 0, 1].tolist()
        [0, 0, 255, 0, 255]
    """
    if isinstance(spacing_px, bool) or not isinstance(spacing_px, (int, np.integer)) or spacing_px < 1:
        raise InputError(f"spacing_px: expected an integer >= 1, got {spacing_px!r}")
    out = image.copy()
    out[spacing_px::spacing_px] = color_bgr
    return out


def write_rectified(
    frame_bgr: np.ndarray,
    calib: RigCalibration,
    out_dir: str | os.PathLike,
    line_spacing_px: int = 32,
    rectifier: Rectifier | None = None,
) -> tuple[Path, Path, Path]:
    """Rectify a raw frame and write ``left.png``, ``right.png`` and ``side_by_side.png`` (atomically).

    Args:
        frame_bgr: (H, W, 3) uint8 BGR raw frame, (W, H) = ``calib.frame_size``.
        calib: the rig calibration.
        out_dir: folder to write into (created if missing).
        line_spacing_px: distance between the guide lines of the side-by-side image, px.
        rectifier: a (refined) Rectifier to use instead of one built from ``calib``.

    Returns:
        the paths of left.png, right.png and side_by_side.png. The side-by-side image is (h, 2 w, 3): left,
        then right, with green guide lines; invalid pixels are black in all three.
    """
    w, h = calib.frame_size
    check_shape(frame_bgr, (h, w, 3), "frame_bgr")
    if frame_bgr.dtype != np.uint8:
        raise InputError(f"frame_bgr: expected dtype uint8, got {frame_bgr.dtype}")
    rectifier = rectifier if rectifier is not None else Rectifier(calib)
    # the Rectifier samples channels independently, so BGR goes through as is: no colour conversion
    frame = torch.from_numpy(np.ascontiguousarray(frame_bgr)).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        views = [to_bgr_uint8(v[0].permute(1, 2, 0).numpy(), name) for v, name in
                 zip(rectifier(frame), ("left", "right"))]
    pair = draw_guide_lines(np.concatenate(views, axis=1), line_spacing_px)
    out_dir = Path(out_dir)
    paths = (out_dir / "left.png", out_dir / "right.png", out_dir / "side_by_side.png")
    for path, image in zip(paths, (*views, pair)):
        write_image(path, image)
    return paths
