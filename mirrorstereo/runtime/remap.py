"""Edge rectification with ``cv2.remap`` over precomputed maps (numpy + OpenCV only, no torch).

The maps come from :func:`mirrorstereo.rectify.rectification_maps` (the torch model, evaluated once) and
carry its conventions: raw-frame pixel centres, bilinear, 0 outside the frame; invalid rectified pixels hold
a source far outside the frame, so they come out 0 and ``valid_masks`` is simply "source inside the frame".
OpenCV samples float maps with exact bilinear weights (no 1/32 px fixed-point table), so at pixel centres
the result equals the torch Rectifier's, and elsewhere it differs only by float rounding.

Example:
    >>> import numpy as np
    >>> v, u = np.mgrid[0:4, 0:6].astype(np.float32)
    >>> rectifier = RemapRectifier((u, v), (5 - u, v), frame_size=(6, 4))  # identity and a flip
    >>> frame = np.arange(72, dtype=np.uint8).reshape(4, 6, 3)
    >>> left, right = rectifier(frame)
    >>> bool(np.array_equal(left, frame)), bool(np.array_equal(right, frame[:, ::-1]))
    (True, True)
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from mirrorstereo.check import InputError, check_shape
from mirrorstereo.io.formats import read_npz, write_npz

FORMAT_KEY = "mirrorstereo_remap"
FORMAT_VERSION = 1
_MAP_KEYS = ("left_map_x", "left_map_y", "right_map_x", "right_map_y")


class RemapRectifier:
    """Rectify raw frames into the stereo-left and stereo-right views with ``cv2.remap``.

    Args:
        left: (map_x, map_y) of the left view, each (h, w) float32, raw-frame px.
        right: (map_x, map_y) of the right view, same shape as ``left``'s.
        frame_size: (w, h) of the raw frame the maps sample, px.
    """

    def __init__(self, left: tuple[np.ndarray, np.ndarray], right: tuple[np.ndarray, np.ndarray],
                 frame_size: tuple[int, int]) -> None:
        size = tuple(int(s) for s in frame_size)
        if len(size) != 2 or min(size) < 1:
            raise InputError(f"frame_size: expected (w, h) with positive entries, got {tuple(frame_size)}")
        self.frame_size = size
        self.left = _check_maps(left, "left")
        self.right = _check_maps(right, "right")
        if self.left[0].shape != self.right[0].shape:
            raise InputError(f"right maps: expected shape {self.left[0].shape} (as the left maps), "
                             f"got {self.right[0].shape}")
        self._valid: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def rectified_size(self) -> tuple[int, int]:
        """(w, h) of each rectified view, px."""
        h, w = self.left[0].shape
        return w, h

    def valid_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """(left_valid, right_valid): (h, w) bool, True where the source lies inside the frame (read-only
        arrays, computed once: the pipeline asks for them every frame)."""
        if self._valid is None:
            w, h = self.frame_size
            masks = tuple((mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1) for mx, my in (self.left, self.right))
            for mask in masks:
                mask.flags.writeable = False
            self._valid = masks
        return self._valid

    def __call__(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectify one raw frame.

        Args:
            frame_bgr: (H, W, 3) uint8 BGR raw frame, (W, H) = ``frame_size``; float32 in [0, 1] is also
                accepted (OpenCV then interpolates in float, without the final rounding to uint8).

        Returns:
            left, right: (h, w, 3) of the input dtype, 0 where invalid.
        """
        w, h = self.frame_size
        if not isinstance(frame_bgr, np.ndarray):
            raise InputError(f"frame_bgr: expected a numpy array, got {type(frame_bgr).__name__}")
        check_shape(frame_bgr, (h, w, 3), "frame_bgr")
        if frame_bgr.dtype not in (np.uint8, np.float32):
            raise InputError(f"frame_bgr: expected dtype uint8 (or float32), got {frame_bgr.dtype}")
        return tuple(cv2.remap(frame_bgr, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                               borderValue=0) for mx, my in (self.left, self.right))

    def save(self, path: str | os.PathLike) -> None:
        """Write the maps and the frame size to an ``.npz`` file, atomically."""
        arrays = dict(zip(_MAP_KEYS, (*self.left, *self.right)))
        write_npz(path, {**arrays, "frame_size": np.asarray(self.frame_size, np.int64),
                         FORMAT_KEY: np.asarray(FORMAT_VERSION)})

    @classmethod
    def load(cls, path: str | os.PathLike, frame_size: tuple[int, int] | None = None,
             rectified_size: tuple[int, int] | None = None) -> RemapRectifier:
        """Read maps written by :meth:`save`.

        Args:
            path: the ``.npz`` file.
            frame_size, rectified_size: (w, h) the caller expects, px; None skips that check.

        Raises:
            InputError: naming the file, if it is missing, not an npz, lacks a field, holds malformed maps, or
                its sizes differ from the expected ones.
        """
        path = Path(path)
        arrays = read_npz(path)
        if arrays.get(FORMAT_KEY, np.asarray(-1)).tolist() != FORMAT_VERSION:
            raise InputError(f"{path}: not a mirrorstereo remap file (no '{FORMAT_KEY}: {FORMAT_VERSION}')")
        missing = [key for key in (*_MAP_KEYS, "frame_size") if key not in arrays]
        if missing:
            raise InputError(f"{path}: {missing[0]}: missing")
        size = arrays["frame_size"]
        if size.shape != (2,) or size.dtype.kind not in "iu":
            raise InputError(f"{path}: frame_size: expected 2 integers, got {size.dtype} {size.shape}")
        try:
            rectifier = cls(tuple(arrays[k] for k in _MAP_KEYS[:2]), tuple(arrays[k] for k in _MAP_KEYS[2:]),
                            tuple(size.tolist()))
        except InputError as err:
            raise InputError(f"{path}: {err}") from None
        for name, want, got in (("frame_size", frame_size, rectifier.frame_size),
                                ("rectified_size", rectified_size, rectifier.rectified_size)):
            if want is not None and tuple(int(s) for s in want) != got:
                raise InputError(f"{path}: {name}: expected {tuple(want)}, got {got}")
        return rectifier


def _check_maps(maps: tuple[np.ndarray, np.ndarray], name: str) -> tuple[np.ndarray, np.ndarray]:
    if len(maps) != 2:
        raise InputError(f"{name} maps: expected (map_x, map_y), got {len(maps)} arrays")
    out = []
    for axis, array in zip("xy", maps):
        array = np.asarray(array)
        label = f"{name} map_{axis}"
        check_shape(array, ("h", "w"), label)
        if array.dtype != np.float32:
            raise InputError(f"{label}: expected dtype float32, got {array.dtype}")
        if array.size == 0 or not np.all(np.isfinite(array)):
            raise InputError(f"{label}: expected a non-empty map of finite values")
        out.append(np.ascontiguousarray(array))
    if out[0].shape != out[1].shape:
        raise InputError(f"{name} map_y: expected shape {out[0].shape} (as map_x), got {out[1].shape}")
    return out[0], out[1]
