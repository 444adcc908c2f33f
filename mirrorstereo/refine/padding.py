"""Pad images to a multiple of the network's stride and crop the result back exactly.

Padding replicates the last row and column (no new edges for the convolutions to react to) and is
added at the bottom and right only, so pixel (x, y) keeps its coordinates and the crop is a plain slice.
The sizes may be Python ints or, while ``torch.onnx.export`` traces, 0-dim tensors: the arithmetic is
then recorded and the exported graph pads any input size.

Example:
    >>> import torch
    >>> image = torch.arange(2 * 3 * 5, dtype=torch.float32).reshape(1, 2, 3, 5)
    >>> padder = InputPadder(3, 5, multiple=4)
    >>> padder.padding
    (0, 3, 0, 1)
    >>> padded = padder.pad(image)
    >>> tuple(padded.shape), bool(torch.equal(padder.unpad(padded), image))
    ((1, 2, 4, 8), True)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from mirrorstereo.check import ValueRangeError, check_shape


@dataclass(frozen=True)
class InputPadder:
    """Pads (B, C, H, W) tensors to (B, C, H', W') with H', W' the next multiples of ``multiple``.

    Attributes:
        height: H of the unpadded input, px (an int, or a traced size).
        width: W of the unpadded input, px.
        multiple: the required divisor of the padded size (the network's total stride), >= 1.
    """

    height: Any
    width: Any
    multiple: int = 8

    def __post_init__(self) -> None:
        if isinstance(self.multiple, bool) or not isinstance(self.multiple, int) or self.multiple < 1:
            raise ValueRangeError(f"multiple: expected an integer >= 1, got {self.multiple!r}")

    @classmethod
    def like(cls, tensor: torch.Tensor, multiple: int = 8) -> InputPadder:
        """The padder for ``tensor`` (B, C, H, W)."""
        return cls(tensor.shape[-2], tensor.shape[-1], multiple)

    @property
    def padding(self) -> tuple[Any, Any, Any, Any]:
        """(left, right, top, bottom) px, in ``F.pad``'s order for the last two axes."""
        return (0, (-self.width) % self.multiple, 0, (-self.height) % self.multiple)

    def pad(self, tensor: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H', W'), the new rows and columns copies of the last ones."""
        if not torch.jit.is_tracing():  # traced sizes are tensors; the trace itself fixes the layout
            check_shape(tensor, ("B", "C", self.height, self.width), "tensor")
        return F.pad(tensor, self.padding, mode="replicate")

    def unpad(self, tensor: torch.Tensor) -> torch.Tensor:
        """(..., H', W') -> (..., H, W): the exact inverse of :meth:`pad`."""
        return tensor[..., : self.height, : self.width]
