"""The calibrated rig: what `mirrorstereo calibrate` writes and every later stage reads.

Conventions (see the README's conventions page):

* A *view* is the raw frame flipped about the whole frame's centre, ``u' = W - 1 - u`` (each mirror view
  is mirror-reversed). Both views therefore have the raw frame's size; each holds data in about one half.
  Each view's ``K`` is expressed in these flipped full-frame pixel coordinates.
* ``left`` and ``right`` are the stereo-left and stereo-right cameras, decided from the calibrated
  baseline (the left camera is the one for which the other lies along +x), never from the mirror name.
  ``mirror`` says which physical mirror each came from (0: the mirror on the camera's -x side).
* Stereo extrinsics follow OpenCV's stereoCalibrate: ``X_right = R @ X_left + T``, lengths in mm.
* Rectification follows OpenCV's stereoRectify: ``R_rect`` rotates a view's camera frame into the
  rectified frame, ``P_rect`` (3, 4) projects rectified points to rectified pixels; ``Q`` (4, 4) maps
  (u, v, disparity_px, 1) of the rectified left view to homogeneous 3D points in mm. The right view's
  principal point may sit ``disparity_offset_px`` to the right of the left's, so that a matcher's
  disparities start near zero at the farthest depth: true disparity = matched + offset.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

import numpy as np

from mirrorstereo.check import ConfigError
from mirrorstereo.config import from_mapping, to_mapping
from mirrorstereo.io.yamlio import load_yaml, save_yaml
from mirrorstereo.rig.spec import RigSpec

# OpenCV accepts 4, 5, 8, 12 or 14 distortion coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]]).
DIST_LENGTHS = (4, 5, 8, 12, 14)

# Largest frame or rectified width / height a calibration may name, px.
MAX_SIZE_PX = 16384


@dataclass(frozen=True, eq=False)
class ViewCalibration:
    """One virtual camera (one mirror view), calibrated.

    Attributes:
        mirror: index of the physical mirror in the rig spec (0 on the camera's -x side, 1 on +x).
        K: (3, 3) float64 intrinsics in flipped full-frame pixels.
        dist: (N,) float64 OpenCV distortion coefficients, N in (4, 5, 8, 12, 14).
        R_rect: (3, 3) float64 rectifying rotation (view camera frame -> rectified frame).
        P_rect: (3, 4) float64 rectified projection matrix, px.
        rms_px: RMS reprojection error of the per-view calibration, px.
        valid_radius: largest normalised image radius (undistorted x/z) that the calibration data
            covered; past it the distortion polynomial is extrapolated (and may fold), so it is masked.
    """

    mirror: int
    K: np.ndarray
    dist: np.ndarray
    R_rect: np.ndarray
    P_rect: np.ndarray
    rms_px: float = float("nan")
    valid_radius: float = float("inf")

    def __post_init__(self) -> None:
        for name, shape in (("K", (3, 3)), ("R_rect", (3, 3)), ("P_rect", (3, 4))):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name}: expected finite values")
            object.__setattr__(self, name, value)
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if dist.size not in DIST_LENGTHS:
            raise ValueError(f"dist: expected {DIST_LENGTHS} coefficients, got {dist.size}")
        if not np.all(np.isfinite(dist)):
            raise ValueError("dist: expected finite values")
        object.__setattr__(self, "dist", dist)
        if self.mirror not in (0, 1):
            raise ValueError(f"mirror: expected 0 or 1, got {self.mirror}")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise ValueError(f"K: expected positive focal lengths, got fx={self.K[0, 0]}, fy={self.K[1, 1]}")


def _set_matrices(obj, shapes: dict[str, tuple[int, ...]]) -> None:
    """Store each named field of a frozen dataclass as a finite float64 array of its shape (any layout of the
    right number of values is reshaped), or raise ValueError naming the field."""
    for name, shape in shapes.items():
        value = np.asarray(getattr(obj, name), dtype=np.float64)
        if value.size != math.prod(shape):
            raise ValueError(f"{name}: expected {math.prod(shape)} values {shape}, got {value.size}")
        value = value.reshape(shape)
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{name}: expected finite values")
        object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class TracedRig:
    """The physical rig fitted to the calibration boards: the ``traced`` depth model's geometry.

    A convex mirror's view has no single centre of projection (its rays' origins move over the mirror), so
    a pinhole-plus-distortion model of it is only right near the boards' depths. The fitted rig traces each
    matched pixel's own ray off the mirror instead (:func:`mirrorstereo.recon.traced.traced_depth`).

    Attributes:
        rig: the fitted camera and mirrors (world = the real camera's frame, mm; the design's other fields).
        R: (3, 3) rotation, world -> the stereo-left view's camera frame.
        t: (3,) translation, mm (``X_left = R @ X_world + t``).
        rms_mrad: RMS angle between each board corner and its fitted ray, mrad.
    """

    rig: RigSpec
    R: np.ndarray
    t: np.ndarray
    rms_mrad: float = float("nan")

    def __post_init__(self) -> None:
        _set_matrices(self, {"R": (3, 3), "t": (3,)})


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """Both calibrated views, their stereo geometry and the rectification.

    Attributes:
        frame_size: (w, h) of the raw camera frame, px.
        rectified_size: (w, h) of each rectified view, px.
        left: the stereo-left view.
        right: the stereo-right view.
        R: (3, 3) rotation, left camera frame -> right camera frame.
        T: (3,) translation, mm (``X_right = R @ X_left + T``).
        Q: (4, 4) disparity-to-depth matrix of the rectified left view (OpenCV convention).
        rig: name of the rig spec the frames came from (informational).
        split_px: raw-frame column where the two mirrors meet; raw columns below it belong to mirror 0.
            NaN means the frame's centre, (w - 1) / 2.
        traced: the physical rig fitted to the same boards (``mirrorstereo calibrate --fit-rig``), or None.
    """

    frame_size: tuple[int, int]
    rectified_size: tuple[int, int]
    left: ViewCalibration
    right: ViewCalibration
    R: np.ndarray
    T: np.ndarray
    Q: np.ndarray
    rig: str = ""
    split_px: float = float("nan")
    traced: TracedRig | None = None

    def __post_init__(self) -> None:
        if math.isnan(self.split_px):
            object.__setattr__(self, "split_px", (int(self.frame_size[0]) - 1) / 2.0)
        _set_matrices(self, {"R": (3, 3), "T": (3,), "Q": (4, 4)})
        for name in ("frame_size", "rectified_size"):
            size = tuple(int(s) for s in getattr(self, name))
            if len(size) != 2 or min(size) <= 0:
                raise ValueError(f"{name}: expected (w, h) with positive entries, got {size}")
            if max(size) > MAX_SIZE_PX:  # the rectification maps of a larger size would not fit in memory
                raise ValueError(f"{name}: expected (w, h) of at most {MAX_SIZE_PX} px each, got {size}")
            object.__setattr__(self, name, size)

    @property
    def baseline_mm(self) -> float:
        """Distance between the two virtual camera centres, mm."""
        return float(np.linalg.norm(self.T))

    @property
    def disparity_offset_px(self) -> float:
        """cx_right - cx_left of the rectified views, px: true disparity = matched disparity + offset.

        A matcher compares the rectified images as they are, so it measures d - offset; depth is
        f B / (matched + offset) (this is what ``Q`` encodes).
        """
        return float(self.right.P_rect[0, 2] - self.left.P_rect[0, 2])

    @property
    def focal_px(self) -> float:
        """Focal length of the rectified views, px."""
        return float(self.left.P_rect[0, 0])

    def views(self) -> tuple[ViewCalibration, ViewCalibration]:
        return self.left, self.right

    def rescaled(self, scale: float) -> RigCalibration:
        """The same calibration with rectified views ``scale`` times the size (e.g. 0.5: half resolution,
        for a faster matcher); the raw frame, the distortion and the rotations are unchanged.

        A rectified pixel centre x maps to scale (x + 0.5) - 0.5 (pixel centres at integer coordinates),
        so the projection matrices gain that affine map; disparities and the disparity offset scale by
        ``scale`` and every depth f B / (d + offset) is unchanged.

        Example:
            >>> import numpy as np
            >>> P = np.array([[500.0, 0, 40, 0], [0, 500.0, 30, 0], [0, 0, 1, 0]])
            >>> P_right = P.copy(); P_right[0, 2] += 8; P_right[0, 3] = -500.0 * 80
            >>> view = lambda m, P: ViewCalibration(m, np.eye(3), np.zeros(5), np.eye(3), P)
            >>> calib = RigCalibration((80, 60), (80, 60), view(1, P), view(0, P_right), np.eye(3),
            ...                        np.array([-80.0, 0, 0]), np.eye(4))
            >>> half = calib.rescaled(0.5)
            >>> half.rectified_size, half.focal_px, half.disparity_offset_px
            ((40, 30), 250.0, 4.0)
        """
        if not (isinstance(scale, (int, float)) and math.isfinite(scale) and 0 < scale <= 4):
            raise ValueError(f"scale: expected a factor in (0, 4], got {scale!r}")
        shift = (scale - 1.0) / 2.0
        A = np.array([[scale, 0.0, shift], [0.0, scale, shift], [0.0, 0.0, 1.0]])
        views = [dataclasses.replace(view, P_rect=A @ view.P_rect) for view in (self.left, self.right)]
        P = views[0].P_rect
        f, cx, cy = P[0, 0], P[0, 2], P[1, 2]
        offset = views[1].P_rect[0, 2] - cx
        Q = np.array([[1.0, 0, 0, -cx], [0, 1.0, 0, -cy], [0, 0, 0, f],
                      [0, 0, 1.0 / self.baseline_mm, offset / self.baseline_mm]])
        size = tuple(max(1, int(round(n * scale))) for n in self.rectified_size)
        return dataclasses.replace(self, rectified_size=size, left=views[0], right=views[1], Q=Q)

    def raw_columns(self, view: ViewCalibration) -> tuple[float, float]:
        """(lo, hi) raw-frame columns that ``view``'s mirror owns: below ``split_px`` for mirror 0."""
        return (-math.inf, self.split_px) if view.mirror == 0 else (self.split_px, math.inf)


def save_calibration(path: str | os.PathLike, calib: RigCalibration) -> None:
    """Write ``calib`` as YAML (matrices as nested lists), atomically."""
    data = to_mapping(calib)
    if calib.traced is None:  # files without a rig fit stay as they were
        data.pop("traced")
    save_yaml(path, {"mirrorstereo_calibration": 1, **data})


def load_calibration(path: str | os.PathLike) -> RigCalibration:
    """Read a calibration YAML written by :func:`save_calibration`.

    Raises:
        ConfigError: naming the file and the first missing, unknown or malformed field.
    """
    data = load_yaml(path)
    if not isinstance(data, dict) or data.get("mirrorstereo_calibration") != 1:
        raise ConfigError(f"{path}: not a mirrorstereo calibration file (no 'mirrorstereo_calibration: 1')")
    data = dict(data)
    data.pop("mirrorstereo_calibration")
    if data.get("traced") is None:
        data.pop("traced", None)
    return _build(RigCalibration, data, str(path), "")


def _build(cls: type, data: dict, source: str, prefix: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {prefix or 'top level'}: expected a mapping")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ConfigError(f"{source}: {prefix}{sorted(unknown)[0]}: unknown key")
    kwargs = {}
    for name, field in fields.items():
        if name not in data:
            if field.default is dataclasses.MISSING:
                raise ConfigError(f"{source}: {prefix}{name}: missing required field")
            continue
        value = data[name]
        if name in ("left", "right"):
            kwargs[name] = _build(ViewCalibration, value, source, f"{prefix}{name}.")
            continue
        if name == "traced":
            kwargs[name] = _build(TracedRig, value, source, f"{prefix}{name}.")
            continue
        if name == "rig" and cls is TracedRig:
            kwargs[name] = from_mapping(RigSpec, value, source, f"{prefix}rig")
            continue
        try:
            if name in ("rig",):
                kwargs[name] = str(value)
            elif name == "mirror":
                if isinstance(value, bool) or not isinstance(value, int):
                    raise TypeError
                kwargs[name] = value
            elif name in ("rms_px", "valid_radius", "split_px", "rms_mrad"):
                kwargs[name] = float(value)
            else:
                kwargs[name] = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: {prefix}{name}: malformed value {value!r}") from None
    try:
        return cls(**kwargs)
    except ValueError as err:
        raise ConfigError(f"{source}: {prefix}{err}") from None
