"""Rectification for the edge: the torch grid as OpenCV remap maps, and the Rectifier as ONNX.

Both carry the same sampling as :class:`~mirrorstereo.rectify.module.Rectifier`: bilinear, pixel centres
exact, 0 outside the frame and at invalid pixels (whose source is :data:`~mirrorstereo.rectify.grid.OUTSIDE_PX`).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from kornia.geometry.conversions import normalize_pixel_coordinates
from torch import nn

from mirrorstereo.io.atomic import atomic_path
from mirrorstereo.rectify.module import Rectifier
from mirrorstereo.rig.calibration import RigCalibration

Maps = tuple[np.ndarray, np.ndarray]


def rectification_maps(calib: RigCalibration, flip: bool = True, own_half: bool = True) -> tuple[Maps, Maps]:
    """Per-view ``cv2.remap`` maps, computed by the torch model in float64.

    Args:
        calib: the rig calibration.
        flip: the views are the raw frame flipped about its centre.
        own_half: mask each view's pixels that belong to the other mirror (see :class:`Rectifier`).

    Returns:
        ((left_map_x, left_map_y), (right_map_x, right_map_y)), each (h, w) float32 raw-frame px, for
        ``cv2.remap(frame, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)``. Invalid pixels
        hold :data:`~mirrorstereo.rectify.grid.OUTSIDE_PX`, so the remap gives 0 there and
        ``0 <= map_x <= W - 1 and 0 <= map_y <= H - 1`` is the valid mask.

    Example:
        >>> import numpy as np
        >>> from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
        >>> K = np.array([[60.0, 0, 31.5], [0, 60, 23.5], [0, 0, 1]])
        >>> view = ViewCalibration(0, K, np.zeros(5), np.eye(3), np.hstack([K, np.zeros((3, 1))]))
        >>> calib = RigCalibration((64, 48), (64, 48), view, view, np.eye(3), [-100.0, 0, 0], np.eye(4))
        >>> (map_x, map_y), _ = rectification_maps(calib, own_half=False)
        >>> map_x.shape, map_x.dtype, float(map_x[0, 0]), float(map_y[0, 0])
        ((48, 64), dtype('float32'), 63.0, 0.0)
    """
    rectifier = Rectifier(calib, flip=flip, own_half=own_half)
    with torch.no_grad():
        grids = rectifier.grids()
    return tuple(_to_maps(grid) for grid in grids)


def _to_maps(grid: torch.Tensor) -> Maps:
    array = grid[0].numpy()
    return (np.ascontiguousarray(array[..., 0], dtype=np.float32),
            np.ascontiguousarray(array[..., 1], dtype=np.float32))


class RectifierExport(nn.Module):
    """Export adapter: the Rectifier with its grids frozen as float32 constants, plain tensors in and out.

    Args:
        rectifier: the (possibly refined) Rectifier to freeze.

    Inputs/outputs: ``frame`` (B, 3, H, W) float32 in [0, 1] -> ``left``, ``right`` (B, 3, h, w) float32.
    """

    def __init__(self, rectifier: Rectifier) -> None:
        super().__init__()
        with torch.no_grad():
            left, right = rectifier.grids()
        w, h = rectifier.frame_size
        # normalised here, once, with the align_corners=True convention that sample_view (kornia's remap)
        # uses, so that the graph is just one GridSample per view
        self.register_buffer("left_grid", normalize_pixel_coordinates(left, h, w).float())
        self.register_buffer("right_grid", normalize_pixel_coordinates(right, h, w).float())
        self.frame_size = rectifier.frame_size

    def forward(self, frame: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._sample(frame, self.left_grid), self._sample(frame, self.right_grid)

    @staticmethod
    def _sample(frame: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
        grid = grid.expand(frame.shape[0], -1, -1, -1)
        return F.grid_sample(frame, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def export_onnx(rectifier: Rectifier, path: str | os.PathLike, dynamic_batch: bool = True,
                opset: int = 17) -> Path:
    """Write the Rectifier as ONNX (one GridSample per view; GridSample needs opset >= 16).

    Args:
        rectifier: the Rectifier to export (its current parameters are frozen into the grids).
        path: target ``.onnx`` file, written atomically.
        dynamic_batch: True: the batch axis is symbolic (``batch``); False: fixed at 1.
        opset: ONNX opset version.

    Returns:
        the path written. Input ``frame`` (B, 3, H, W) float32 in [0, 1]; outputs ``left``, ``right``
        (B, 3, h, w) float32. H and W are fixed to the calibrated frame size.
    """
    path = Path(path)
    adapter = RectifierExport(rectifier).eval()
    w, h = rectifier.frame_size
    example = torch.zeros(1, 3, h, w)
    axes = {"frame": {0: "batch"}, "left": {0: "batch"}, "right": {0: "batch"}} if dynamic_batch else None
    with atomic_path(path) as tmp, warnings.catch_warnings():
        # torch 2.13 warns that the TorchScript exporter is legacy; the torch.export one needs onnxscript,
        # which the project does not depend on, and this graph (two GridSamples) exports exactly either way
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", category=UserWarning, module=r"torch\.onnx.*")
        torch.onnx.export(adapter, (example,), str(tmp), dynamo=False, input_names=["frame"],
                          output_names=["left", "right"], dynamic_axes=axes, opset_version=opset,
                          do_constant_folding=True)
    return path
