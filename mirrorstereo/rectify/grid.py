"""The rectification grid: for every rectified pixel, where to sample the raw camera frame.

The grid is built with the forward lens model only, so it is exact and differentiable (no iterative
undistortion):

1. rectified pixel ``(u_r, v_r)`` -> ray ``P_rect[:, :3]^-1 (u_r, v_r, 1)`` in the rectified frame;
2. ray -> view camera frame with ``R_rect^T`` (``R_rect`` rotates the view frame into the rectified frame);
3. normalise ``x = X / Z, y = Y / Z`` and distort with the view's OpenCV coefficients
   (:func:`kornia.geometry.calibration.distort_points`: k1..k6, p1, p2, s1..s4, tilt);
4. apply ``K`` -> pixel ``(u, v)`` of the flipped view;
5. flip back to the raw frame, ``u_raw = W - 1 - u`` (the view is the raw frame flipped about the whole
   frame's centre, see :mod:`mirrorstereo.rig.calibration`).

This is what ``cv2.initUndistortRectifyMap(K, dist, R_rect, P_rect[:, :3], ...)`` computes, plus the flip.
Pixel coordinates are pixel centres: ``(0, 0)`` is the centre of the top-left pixel, ``(W - 1, H - 1)`` of
the bottom-right one; :func:`sample_view` samples with that convention.

A rectified pixel is *valid* when its ray lies in front of the camera, its undistorted normalised radius
``sqrt(x^2 + y^2)`` is below the view's ``valid_radius`` (past it the distortion polynomial is extrapolated and
may fold back, giving ghost copies) and its source lies inside the frame, ``0 <= u_raw <= W - 1`` and
``0 <= v <= H - 1`` (so all four bilinear taps that carry weight are real pixels).
"""

from __future__ import annotations

import math

import torch
from kornia.geometry.calibration import distort_points
from kornia.geometry.transform import remap

from mirrorstereo.check import InputError, ShapeError, check_shape
from mirrorstereo.rig.calibration import DIST_LENGTHS, ViewCalibration

# Source coordinate given to invalid rectified pixels by the samplers (torch and cv2.remap alike): far
# enough outside the frame that every bilinear tap is a zero border pixel, so invalid pixels come out 0.
OUTSIDE_PX = -16.0

# Rays with Z below this (in the view camera frame, for a unit-depth rectified ray) are behind the camera.
_MIN_DEPTH = 1e-6


def rectified_to_raw(
    points: torch.Tensor,
    K: torch.Tensor,
    dist: torch.Tensor,
    R_rect: torch.Tensor,
    P_rect: torch.Tensor,
    frame_width: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Map rectified pixels to the (distorted) source pixels of a view.

    Args:
        points: (..., 2) float rectified pixel coordinates (u, v), px.
        K: (3, 3) float view intrinsics in flipped full-frame pixels (the skew entry is ignored, as OpenCV
            does when it builds rectification maps).
        dist: (N,) float OpenCV distortion coefficients, N in (4, 5, 8, 12, 14).
        R_rect: (3, 3) float rectifying rotation, view camera frame -> rectified frame.
        P_rect: (3, 4) or (3, 3) float rectified projection, px; only its left 3x3 block is used.
        frame_width: W of the raw frame, px. Given: the result is flipped back into raw-frame pixels,
            ``u_raw = W - 1 - u``; None: the result stays in the flipped view's pixels.

    Returns:
        source: (..., 2) float source pixel coordinates (u, v), px, differentiable w.r.t. every input.
        radius2: (...) float squared undistorted normalised radius ``x^2 + y^2`` (no gradient).
        in_front: (...) bool, the ray has positive depth in the view camera frame.

    Example:
        >>> K = torch.tensor([[100.0, 0, 20], [0, 100, 15], [0, 0, 1]])
        >>> src, r2, ok = rectified_to_raw(torch.tensor([[30.0, 15.0]]), K, torch.zeros(5), torch.eye(3), K,
        ...                                frame_width=40)  # principal row, 0.1 right of the axis, flipped
        >>> src.round(decimals=4), r2.round(decimals=4), ok
        (tensor([[ 9., 15.]]), tensor([0.0100]), tensor([True]))
    """
    if points.ndim < 1 or points.shape[-1] != 2:
        raise ShapeError(f"points: expected shape (..., 2), got {tuple(points.shape)}")
    check_shape(K, (3, 3), "K")
    check_shape(R_rect, (3, 3), "R_rect")
    if P_rect.shape not in ((3, 4), (3, 3)):
        raise InputError(f"P_rect: expected shape (3, 4) or (3, 3), got {tuple(P_rect.shape)}")
    if dist.ndim != 1 or dist.shape[0] not in DIST_LENGTHS:
        raise InputError(f"dist: expected shape (N,) with N in {DIST_LENGTHS}, got {tuple(dist.shape)}")

    ones = torch.ones_like(points[..., :1])
    pixels = torch.cat([points, ones], dim=-1)  # (..., 3) homogeneous rectified pixels
    # row-vector form: ray^T = p^T A^-T, camera^T = ray^T R_rect (i.e. camera = R_rect^T ray)
    to_camera = torch.linalg.inv(P_rect[:, :3]).transpose(0, 1) @ R_rect
    camera = pixels @ to_camera
    depth = camera[..., 2]
    in_front = depth > _MIN_DEPTH
    # rays behind the camera get a harmless depth so that neither the value nor the gradient is inf/NaN
    safe_depth = torch.where(in_front, depth, torch.ones_like(depth))
    normalised = camera[..., :2] / safe_depth[..., None]
    with torch.no_grad():
        radius2 = (normalised * normalised).sum(-1)
    # kornia maps pixels to the normalised plane with new_K; identity new_K feeds it normalised points
    eye = torch.eye(3, dtype=K.dtype, device=K.device)
    # flattened to (N, 2): kornia broadcasts its per-coefficient slices ~3x faster over one point axis
    source = distort_points(normalised.reshape(-1, 2), K, dist, new_K=eye).reshape(normalised.shape)
    if frame_width is not None:
        source = torch.stack([(frame_width - 1) - source[..., 0], source[..., 1]], dim=-1)
    return source, radius2, in_front


def pixel_grid(size: tuple[int, int], dtype: torch.dtype = torch.float64,
               device: torch.device | None = None) -> torch.Tensor:
    """Pixel-centre coordinates of an image.

    Args:
        size: (w, h) of the image, px.

    Returns:
        (1, h, w, 2) float, ``grid[0, v, u] = (u, v)``, px.

    Example:
        >>> pixel_grid((3, 2))[0, 1, 2]
        tensor([2., 1.], dtype=torch.float64)
    """
    w, h = (int(s) for s in size)
    v, u = torch.meshgrid(torch.arange(h, dtype=dtype, device=device),
                          torch.arange(w, dtype=dtype, device=device), indexing="ij")
    return torch.stack([u, v], dim=-1)[None]


def rectify_grid(
    K: torch.Tensor,
    dist: torch.Tensor,
    R_rect: torch.Tensor,
    P_rect: torch.Tensor,
    frame_size: tuple[int, int],
    rectified_size: tuple[int, int],
    flip: bool = True,
    valid_radius: float = math.inf,
    raw_columns: tuple[float, float] = (-math.inf, math.inf),
) -> tuple[torch.Tensor, torch.Tensor]:
    """Source pixel of every rectified pixel, and whether it is valid (the plain tensor function).

    Args:
        K, dist, R_rect, P_rect: as in :func:`rectified_to_raw`; the grid is differentiable w.r.t. each.
        frame_size: (w, h) of the raw frame, px.
        rectified_size: (w, h) of the rectified view, px.
        flip: True: coordinates are raw-frame pixels (``u_raw = W - 1 - u_view``); False: flipped-view pixels.
        valid_radius: largest valid undistorted normalised radius (unitless); past it pixels are invalid.
        raw_columns: (lo, hi) raw-frame columns the view's mirror owns; sources outside are invalid (they
            show the other mirror).

    Returns:
        grid: (1, h, w, 2) float source pixel coordinates (u, v), px, in ``K``'s dtype. Invalid pixels keep
            their (meaningless) model value here; the samplers replace it by :data:`OUTSIDE_PX`.
        valid: (1, 1, h, w) bool.

    Example:
        >>> K = torch.tensor([[100.0, 0, 20], [0, 100, 15], [0, 0, 1]], dtype=torch.float64)
        >>> grid, valid = rectify_grid(K, torch.zeros(5, dtype=torch.float64), torch.eye(3, dtype=torch.float64),
        ...                            K, (40, 30), (40, 30), flip=False)
        >>> bool(torch.allclose(grid, pixel_grid((40, 30)))), bool(valid.all())
        (True, True)
    """
    w, h = (int(s) for s in frame_size)
    if w < 2 or h < 2:
        raise InputError(f"frame_size: expected (w, h) of at least 2 px each, got {tuple(frame_size)}")
    points = pixel_grid(rectified_size, dtype=K.dtype, device=K.device)
    grid, radius2, in_front = rectified_to_raw(points, K, dist, R_rect, P_rect, w if flip else None)
    with torch.no_grad():
        inside = ((grid[..., 0] >= 0) & (grid[..., 0] <= w - 1)
                  & (grid[..., 1] >= 0) & (grid[..., 1] <= h - 1))
        raw_u = grid[..., 0] if flip else (w - 1) - grid[..., 0]
        own = (raw_u >= raw_columns[0]) & (raw_u <= raw_columns[1])
        valid = in_front & inside & own & (radius2 < valid_radius ** 2)
    return grid, valid[:, None]


def rectification_grid(
    view: ViewCalibration,
    frame_size: tuple[int, int],
    rectified_size: tuple[int, int],
    flip: bool = True,
    dtype: torch.dtype = torch.float64,
    raw_columns: tuple[float, float] = (-math.inf, math.inf),
) -> torch.Tensor:
    """Source pixel of every rectified pixel of one calibrated view (no gradient to the calibration).

    Args:
        view: the calibrated view (K in flipped full-frame pixels).
        frame_size: (w, h) of the raw frame, px.
        rectified_size: (w, h) of the rectified view, px.
        flip: True: raw-frame pixels; False: flipped-view pixels (as ``cv2.initUndistortRectifyMap``).
        dtype: float dtype of the result (the model is evaluated in it).

    Returns:
        (1, h, w, 2) float source pixel coordinates (u, v), px. See :func:`rectification_valid` for the mask.
    """
    return rectify_grid(*view_tensors(view, dtype), frame_size, rectified_size, flip, view.valid_radius,
                        raw_columns)[0]


def rectification_valid(
    view: ViewCalibration,
    frame_size: tuple[int, int],
    rectified_size: tuple[int, int],
    flip: bool = True,
    raw_columns: tuple[float, float] = (-math.inf, math.inf),
) -> torch.Tensor:
    """Valid mask of :func:`rectification_grid`: (1, 1, h, w) bool (see the module docstring).

    ``raw_columns``: the raw columns the view's mirror owns (``RigCalibration.raw_columns``).
    """
    return rectify_grid(*view_tensors(view, torch.float64), frame_size, rectified_size, flip,
                        view.valid_radius, raw_columns)[1]


def view_tensors(view: ViewCalibration, dtype: torch.dtype = torch.float64
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(K (3, 3), dist (N,), R_rect (3, 3), P_rect (3, 4)) of ``view`` as tensors of ``dtype``."""
    return tuple(torch.as_tensor(a, dtype=dtype) for a in (view.K, view.dist, view.R_rect, view.P_rect))


def mask_grid(grid: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Replace the source of invalid pixels by :data:`OUTSIDE_PX` so that sampling returns 0 there.

    Args:
        grid: (B, h, w, 2) float source pixels, px.
        valid: (B, 1, h, w) bool.

    Returns:
        (B, h, w, 2) float, differentiable w.r.t. ``grid`` at valid pixels.
    """
    return torch.where(valid[:, 0, :, :, None], grid, torch.full_like(grid, OUTSIDE_PX))


def sample_view(frame: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Sample ``frame`` bilinearly at pixel coordinates ``grid``; outside the frame counts as 0.

    Pixel centres are exact: a grid of integer coordinates returns those pixels unchanged.

    Args:
        frame: (B, C, H, W) float.
        grid: (B or 1, h, w, 2) float source pixel coordinates (u, v), px.

    Returns:
        (B, C, h, w) float, in ``frame``'s dtype.

    Example:
        >>> frame = torch.arange(12.0).reshape(1, 1, 3, 4)
        >>> bool(torch.equal(sample_view(frame, pixel_grid((4, 3), torch.float32)), frame))
        True
        >>> sample_view(frame, torch.tensor([[[[0.5, 0.0]]]]))
        tensor([[[[0.5000]]]])
    """
    check_shape(frame, ("B", "C", "H", "W"), "frame")
    check_shape(grid, ("B", "h", "w", 2), "grid")
    grid = grid.to(frame.dtype)
    # kornia normalises pixel maps with the align_corners=True convention (pixel 0 -> -1, W-1 -> +1); its
    # default align_corners=False would then resample even an identity map by half a pixel (kornia #4504)
    return remap(frame, grid[..., 0], grid[..., 1], mode="bilinear", padding_mode="zeros", align_corners=True)
