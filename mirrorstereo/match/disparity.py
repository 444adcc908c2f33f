"""The value every matcher returns: a disparity map and the mask of pixels that passed the checks.

Convention: disparity is positive, in px, with the left view as reference, so the left pixel (x, y)
matches the right pixel (x - disparity_px, y).

Example:
    >>> import numpy as np
    >>> d = Disparity(np.full((2, 3), 4.5, np.float32), np.array([[1, 1, 0], [1, 0, 1]], bool))
    >>> d.shape, d.density
    ((2, 3), 0.6666666666666666)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirrorstereo.check import InputError, check_shape


@dataclass(frozen=True, eq=False)
class Disparity:
    """A disparity map with its validity mask.

    Attributes:
        disparity_px: (H, W) float32, px, positive, left view as reference; finite everywhere. Where
            ``valid`` is False it holds the matcher's unchecked guess (0 where there is none): always
            read it together with ``valid``.
        valid: (H, W) bool, True where the pixel has an estimate that passed the matcher's checks
            (left-right consistency, uniqueness, speckles) or, after hole filling, has a filled value.
        cost: (H, W) float32 matching cost at the chosen disparity (lower is better, in the matcher's
            own units), or None where the matcher does not expose it (``sgm``).
    """

    disparity_px: np.ndarray
    valid: np.ndarray
    cost: np.ndarray | None = None

    def __post_init__(self) -> None:
        disparity = np.asarray(self.disparity_px)
        check_shape(disparity, ("H", "W"), "disparity_px")
        if disparity.dtype != np.float32:
            raise InputError(f"disparity_px: expected dtype float32, got {disparity.dtype}")
        if not np.all(np.isfinite(disparity)):
            raise InputError("disparity_px: expected finite values (mark missing pixels in valid instead)")
        valid = np.asarray(self.valid)
        check_shape(valid, disparity.shape, "valid")
        if valid.dtype != np.bool_:
            raise InputError(f"valid: expected dtype bool, got {valid.dtype}")
        object.__setattr__(self, "disparity_px", disparity)
        object.__setattr__(self, "valid", valid)
        if self.cost is not None:
            cost = np.asarray(self.cost, dtype=np.float32)
            check_shape(cost, disparity.shape, "cost")
            object.__setattr__(self, "cost", cost)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the map."""
        return tuple(self.disparity_px.shape)  # type: ignore[return-value]

    @property
    def density(self) -> float:
        """Fraction of valid pixels, in [0, 1]."""
        return float(np.count_nonzero(self.valid)) / self.valid.size
