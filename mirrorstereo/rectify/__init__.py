"""Undistortion + rectification of the two mirror views as one differentiable sampling grid per view.

``rectification_grid`` gives, for each rectified pixel, the raw-frame pixel to sample (forward lens model
only); ``Rectifier`` samples both views of a (B, 3, H, W) frame with it; ``rectification_maps`` and
``export_onnx`` carry the same sampling to the edge (``cv2.remap`` or onnxruntime).
"""

from mirrorstereo.rectify.figure import draw_guide_lines, write_rectified
from mirrorstereo.rectify.grid import (
    OUTSIDE_PX,
    mask_grid,
    pixel_grid,
    rectification_grid,
    rectification_valid,
    rectified_to_raw,
    rectify_grid,
    sample_view,
    view_tensors,
)
from mirrorstereo.rectify.maps import RectifierExport, export_onnx, rectification_maps
from mirrorstereo.rectify.module import Rectifier, ViewRectifier

__all__ = [
    "OUTSIDE_PX",
    "Rectifier",
    "RectifierExport",
    "ViewRectifier",
    "draw_guide_lines",
    "export_onnx",
    "mask_grid",
    "pixel_grid",
    "rectification_grid",
    "rectification_maps",
    "rectification_valid",
    "rectified_to_raw",
    "rectify_grid",
    "sample_view",
    "view_tensors",
    "write_rectified",
]
