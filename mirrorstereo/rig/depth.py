"""Depth models: the one place where disparity becomes depth (and back).

* Calibrated pinhole: Z = f B / d, with f in px, B in mm, d in px.
* The seed paper's mirror-rig formula:
  Z = k / (k + F) * ((k + 2F) + F δX λ / (2 (k + 2F) d)),
  k camera-to-mirror-edge distance, F mirror focal length, δX baseline, λ camera focal length (all mm),
  d the disparity measured on the sensor, mm (pixels times the pixel pitch).

Both work on numpy arrays of any shape; where there is no valid disparity (d <= 0 or NaN) the depth is
NaN.

Example:
    >>> import numpy as np
    >>> d = np.array([10.0, 20.0, 0.0])
    >>> depth_pinhole(d, focal_px=500.0, baseline_mm=100.0)
    array([5000., 2500.,   nan])
    >>> z = depth_mirror(np.array([0.1]), k_mm=150, mirror_focal_mm=500, camera_focal_mm=4, baseline_mm=80)
    >>> bool(np.allclose(disparity_mirror(z, 150, 500, 4, 80), 0.1))
    True
"""

from __future__ import annotations

import math

import numpy as np


def _safe_divide(numerator: float, disparity: np.ndarray) -> np.ndarray:
    disparity = np.asarray(disparity, dtype=np.float64)
    out = np.full(disparity.shape, np.nan)
    good = np.isfinite(disparity) & (disparity > 0)
    out[good] = numerator / disparity[good]
    return out


def depth_pinhole(disparity_px: np.ndarray, focal_px: float, baseline_mm: float) -> np.ndarray:
    """Z = f B / d, mm. disparity_px: any shape, px; NaN where d <= 0."""
    return _safe_divide(focal_px * baseline_mm, disparity_px)


def disparity_pinhole(depth_mm: np.ndarray, focal_px: float, baseline_mm: float) -> np.ndarray:
    """d = f B / Z, px; NaN where Z <= 0."""
    return _safe_divide(focal_px * baseline_mm, depth_mm)


def _check_mirror_focal(mirror_focal_mm: float) -> None:
    if not (0 < mirror_focal_mm < math.inf):
        # As F -> inf the formula tends to the constant 2k: it carries no depth for a planar mirror.
        raise ValueError(f"mirror formula needs a finite positive mirror focal length, got {mirror_focal_mm}")


def depth_mirror(disparity_mm: np.ndarray, k_mm: float, mirror_focal_mm: float, camera_focal_mm: float,
                 baseline_mm: float) -> np.ndarray:
    """The paper's mirror-rig depth, mm. disparity_mm: disparity on the sensor (any shape), mm."""
    _check_mirror_focal(mirror_focal_mm)
    k, F = float(k_mm), float(mirror_focal_mm)
    gain = F * baseline_mm * camera_focal_mm / (2.0 * (k + 2 * F))
    return k / (k + F) * ((k + 2 * F) + _safe_divide(gain, disparity_mm))


def disparity_mirror(depth_mm: np.ndarray, k_mm: float, mirror_focal_mm: float, camera_focal_mm: float,
                     baseline_mm: float) -> np.ndarray:
    """Inverse of :func:`depth_mirror`: sensor disparity, mm; NaN where no positive disparity fits."""
    _check_mirror_focal(mirror_focal_mm)
    k, F = float(k_mm), float(mirror_focal_mm)
    gain = F * baseline_mm * camera_focal_mm / (2.0 * (k + 2 * F))
    excess = np.asarray(depth_mm, dtype=np.float64) * (k + F) / k - (k + 2 * F)
    return _safe_divide(gain, excess)
