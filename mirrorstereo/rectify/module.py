"""The differentiable Rectifier: undistort + rectify both views of a raw frame in one sampling pass each.

The distortion coefficients and the rectifying rotations (axis-angle, radians) are ``nn.Parameter``s, so a
photometric or epipolar loss downstream can refine them; ``K`` and ``P_rect`` are fixed buffers. The
sampling grid is rebuilt on every call while autograd tracks the parameters (so it always follows them) and
cached otherwise (then a call is one grid_sample per view).
"""

from __future__ import annotations

import math

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix, rotation_matrix_to_axis_angle
from torch import nn

from mirrorstereo.check import InputError, check_shape
from mirrorstereo.rectify.grid import mask_grid, rectify_grid, sample_view
from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration


class ViewRectifier(nn.Module):
    """Undistort + rectify one view.

    Args:
        view: the calibrated view.
        frame_size: (w, h) of the raw frame, px.
        rectified_size: (w, h) of the rectified view, px.
        flip: the view is the raw frame flipped about its centre (the mirror rig's convention).

    Attributes:
        dist: (N,) float64 parameter, OpenCV distortion coefficients.
        rotation: (3,) float64 parameter, axis-angle of ``R_rect`` (view frame -> rectified frame), rad.
        K: (3, 3) float64 buffer, px. P_rect: (3, 4) float64 buffer, px.
    """

    def __init__(self, view: ViewCalibration, frame_size: tuple[int, int], rectified_size: tuple[int, int],
                 flip: bool = True, raw_columns: tuple[float, float] = (-math.inf, math.inf)) -> None:
        super().__init__()
        self.raw_columns = tuple(float(c) for c in raw_columns)
        self.frame_size = tuple(int(s) for s in frame_size)
        self.rectified_size = tuple(int(s) for s in rectified_size)
        self.flip = bool(flip)
        self.valid_radius = float(view.valid_radius)
        self.register_buffer("K", torch.as_tensor(view.K, dtype=torch.float64))
        self.register_buffer("P_rect", torch.as_tensor(view.P_rect, dtype=torch.float64))
        self.dist = nn.Parameter(torch.as_tensor(view.dist, dtype=torch.float64).clone())
        rotation = rotation_matrix_to_axis_angle(torch.as_tensor(view.R_rect, dtype=torch.float64))
        self.rotation = nn.Parameter(rotation)
        self._cache: tuple | None = None  # (parameter versions, (grid, valid)), see grid()

    def R_rect(self) -> torch.Tensor:
        """(3, 3) rectifying rotation from the axis-angle parameter."""
        return axis_angle_to_rotation_matrix(self.rotation)

    def grid(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(grid (1, h, w, 2) float px in raw-frame pixels, valid (1, 1, h, w) bool); see :func:`rectify_grid`.

        Without autograd (inference, or frozen parameters) the grid is cached until a parameter or buffer
        changes (in place, as an optimiser step or ``load_state_dict`` does, or by moving the module).
        """
        tensors = (self.K, self.dist, self.rotation, self.P_rect)
        tracked = torch.is_grad_enabled() and any(t.requires_grad for t in tensors)
        if tracked:
            return self._build_grid()
        key = tuple((t.data_ptr(), t._version, t.dtype, t.device) for t in tensors)
        if self._cache is None or self._cache[0] != key:
            with torch.no_grad():
                self._cache = (key, self._build_grid())
        return self._cache[1]

    def _build_grid(self) -> tuple[torch.Tensor, torch.Tensor]:
        return rectify_grid(self.K, self.dist, self.R_rect(), self.P_rect, self.frame_size,
                            self.rectified_size, self.flip, self.valid_radius, self.raw_columns)

    def forward(self, frame: torch.Tensor) -> torch.Tensor:
        """Rectify one view.

        Args:
            frame: (B, C, H, W) float raw frame, (W, H) = ``frame_size``.

        Returns:
            (B, C, h, w) float rectified view, 0 where invalid.
        """
        grid, valid = self.grid()
        return sample_view(frame, mask_grid(grid, valid))


class Rectifier(nn.Module):
    """Undistort + rectify a raw mirror-rig frame into the stereo-left and stereo-right views.

    Channels are sampled independently, so the channel order (RGB or BGR) passes through unchanged.

    Args:
        calib: the rig calibration (sizes, both views, rectification).
        flip: the views are the raw frame flipped about its centre (True for the mirror rig).
        own_half: mask out, in each view, the raw pixels that belong to the other mirror (columns on the
            other side of ``calib.split_px``). False keeps the whole frame (a conventional camera pair).

    Example:
        >>> import numpy as np
        >>> from mirrorstereo.rig.calibration import RigCalibration, ViewCalibration
        >>> K = np.array([[60.0, 0, 31.5], [0, 60, 23.5], [0, 0, 1]])
        >>> P = np.hstack([K, [[0.0], [0], [0]]])
        >>> view = ViewCalibration(mirror=0, K=K, dist=np.zeros(5), R_rect=np.eye(3), P_rect=P)
        >>> calib = RigCalibration((64, 48), (64, 48), view, view, np.eye(3), [-100.0, 0, 0], np.eye(4))
        >>> frame = torch.rand(2, 3, 48, 64)
        >>> left, right = Rectifier(calib, own_half=False)(frame)
        >>> left.shape, bool(torch.allclose(left, frame.flip(-1), atol=1e-5))  # no distortion: just the flip
        (torch.Size([2, 3, 48, 64]), True)
    """

    def __init__(self, calib: RigCalibration, flip: bool = True, own_half: bool = True) -> None:
        super().__init__()
        self.frame_size = calib.frame_size
        self.rectified_size = calib.rectified_size
        everything = (-math.inf, math.inf)
        self.left = ViewRectifier(calib.left, calib.frame_size, calib.rectified_size, flip,
                                  calib.raw_columns(calib.left) if own_half else everything)
        self.right = ViewRectifier(calib.right, calib.frame_size, calib.rectified_size, flip,
                                   calib.raw_columns(calib.right) if own_half else everything)

    def check_frame(self, frame: torch.Tensor) -> None:
        """Raise :class:`~mirrorstereo.check.InputError` unless ``frame`` is (B, 3, H, W) float of the frame size."""
        if not isinstance(frame, torch.Tensor):
            raise InputError(f"frame: expected a torch.Tensor, got {type(frame).__name__}")
        w, h = self.frame_size
        check_shape(frame, ("B", 3, h, w), "frame")
        if not frame.is_floating_point():
            raise InputError(f"frame: expected a float tensor in [0, 1], got dtype {frame.dtype}")

    def forward(self, frame: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rectify both views.

        Args:
            frame: (B, 3, H, W) float in [0, 1], the raw frame, (W, H) = ``calib.frame_size``.

        Returns:
            left, right: (B, 3, h, w) float in [0, 1], (w, h) = ``calib.rectified_size``; 0 where invalid
            (see :meth:`valid_masks`).
        """
        self.check_frame(frame)
        return self.left(frame), self.right(frame)

    def valid_masks(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(left_valid, right_valid): (1, 1, h, w) bool, True where the rectified pixel has real data."""
        with torch.no_grad():
            return self.left.grid()[1], self.right.grid()[1]

    def grids(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(left, right) sampling grids (1, h, w, 2) float64, raw-frame px, :data:`OUTSIDE_PX` where invalid."""
        return mask_grid(*self.left.grid()), mask_grid(*self.right.grid())

