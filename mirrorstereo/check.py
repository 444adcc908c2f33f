"""Central input validation.

Every stage checks its inputs through these functions so that a bad input surfaces as one of the
project's own exception types with a message of the form "what: expected X, got Y". The CLI turns a
:class:`MirrorStereoError` into a single line on stderr and exit code 2. Never use ``assert`` for input
validation: it vanishes under ``python -O``.

Example:
    >>> import numpy as np
    >>> check_shape(np.zeros((4, 5, 3)), ("H", "W", 3), "frame")
    >>> check_shape(np.zeros((4, 5)), ("H", "W", 3), "frame")
    Traceback (most recent call last):
    ...
    mirrorstereo.check.ShapeError: frame: expected shape (H, W, 3), got (4, 5)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


class MirrorStereoError(Exception):
    """Base class of every error the project raises on purpose (bad input, bad config, bad file)."""


class ConfigError(MirrorStereoError):
    """A config, rig or calibration file is malformed: missing field, unknown key, wrong type or value."""


class InputError(MirrorStereoError):
    """An input file or array cannot be used: unreadable, wrong size, wrong channels, wrong dtype."""


class ShapeError(InputError):
    """An array has the wrong shape."""


class ValueRangeError(InputError):
    """An array or number is NaN, infinite or outside its allowed range."""


def check_shape(array: Any, expected: Sequence[int | str | None], name: str) -> None:
    """Raise :class:`ShapeError` unless ``array.shape`` matches ``expected``.

    Args:
        array: anything with a ``.shape`` (numpy array or torch tensor).
        expected: one entry per axis: an int that must match exactly, or a str / None that matches any
            size (a str names the axis in the message, e.g. ``("B", 3, "H", "W")``).
        name: what the array is, for the message.
    """
    shape = tuple(int(s) for s in array.shape)
    ok = len(shape) == len(expected) and all(
        not isinstance(e, int) or e == s for e, s in zip(expected, shape)
    )
    if not ok:
        want = ", ".join("?" if e is None else str(e) for e in expected)
        raise ShapeError(f"{name}: expected shape ({want}), got {shape}")


def check_finite(array: Any, name: str) -> None:
    """Raise :class:`ValueRangeError` if ``array`` (numpy, torch or a number) holds NaN or inf."""
    if isinstance(array, (int, float)):
        if not math.isfinite(array):
            raise ValueRangeError(f"{name}: expected a finite number, got {array}")
        return
    values = array.detach().cpu().numpy() if hasattr(array, "detach") else np.asarray(array)
    if not np.all(np.isfinite(values)):
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
        raise ValueRangeError(f"{name}: expected finite values, got {bad} NaN/inf of {np.size(values)}")


def check_positive(value: float, name: str, *, allow_inf: bool = False) -> None:
    """Raise :class:`ValueRangeError` unless ``value`` is a positive number (``inf`` only if allowed)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueRangeError(f"{name}: expected a positive number, got {value!r}")
    if math.isnan(value) or value <= 0 or (math.isinf(value) and not allow_inf):
        raise ValueRangeError(f"{name}: expected a positive {'' if allow_inf else 'finite '}number, got {value}")


def check_range(value: float, low: float, high: float, name: str) -> None:
    """Raise :class:`ValueRangeError` unless ``low <= value <= high`` (NaN fails)."""
    if not (low <= value <= high):
        raise ValueRangeError(f"{name}: expected a value in [{low}, {high}], got {value}")
