"""Procedural textures, evaluated on 3D points in an object's own frame (mm), so no surface needs a
parameterisation: noise (multi-octave value noise), stripes, checker, and flat (deliberately textureless).

Example:
    >>> import numpy as np
    >>> spec = TextureSpec(kind="checker", scale_mm=10.0)
    >>> albedo(spec, np.array([[1.0, 1.0, 0.0], [11.0, 1.0, 0.0]])).round(2)[:, 0]
    array([0.9 , 0.05])
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class TextureSpec:
    """How a surface looks.

    Attributes:
        kind: noise | stripes | checker | flat.
        colour: (r, g, b) in [0, 1], the mean albedo.
        contrast: in [0, 1], how far the pattern swings around ``colour``.
        scale_mm: the pattern's feature size (noise cell, stripe period / 2, checker square), mm.
        seed: seeds the noise lattice.
        octaves: noise octaves (each halves the scale).
    """

    kind: Literal["noise", "stripes", "checker", "flat"] = "noise"
    colour: tuple[float, float, float] = (0.6, 0.6, 0.6)
    contrast: float = 0.8
    scale_mm: float = 6.0
    seed: int = 0
    octaves: int = 3

    def __post_init__(self) -> None:
        if not all(0.0 <= c <= 1.0 for c in self.colour):
            raise ValueError(f"texture.colour: expected values in [0, 1], got {self.colour}")
        if not 0.0 <= self.contrast <= 1.0:
            raise ValueError(f"texture.contrast: expected a value in [0, 1], got {self.contrast}")
        if not self.scale_mm > 0:
            raise ValueError(f"texture.scale_mm: expected a positive number, got {self.scale_mm}")
        if not 1 <= self.octaves <= 8:
            raise ValueError(f"texture.octaves: expected 1..8, got {self.octaves}")


_LATTICE = 64  # noise lattice cells per axis before it repeats (64 cells: far beyond any object's size)


@functools.lru_cache(maxsize=64)
def _lattice(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((_LATTICE,) * 3)


def value_noise(points: np.ndarray, scale_mm: float, seed: int, octaves: int = 3) -> np.ndarray:
    """Multi-octave 3D value noise in [0, 1] (trilinear on a seeded periodic lattice).

    points: (N, 3) mm. Returns (N,) float64.
    """
    lattice = _lattice(seed)
    total = np.zeros(len(points))
    weight_sum = 0.0
    for octave in range(octaves):
        coords = (points / (scale_mm / 2**octave) + 17.31 * octave).T
        weight = 0.5**octave
        total += weight * ndimage.map_coordinates(lattice, coords, order=1, mode="grid-wrap")
        weight_sum += weight
    return total / weight_sum


def pattern(spec: TextureSpec, points: np.ndarray) -> np.ndarray:
    """The texture's scalar pattern in [0, 1] at ``points`` (N, 3) mm (object frame)."""
    if spec.kind == "flat":
        return np.full(len(points), 0.5)
    if spec.kind == "checker":
        cells = np.floor(points / spec.scale_mm).astype(np.int64)
        return (cells.sum(axis=1) % 2 == 0).astype(np.float64)
    if spec.kind == "stripes":
        return 0.5 + 0.5 * np.sin(np.pi * points[:, 0] / spec.scale_mm)
    noise = value_noise(points, spec.scale_mm, spec.seed, spec.octaves)
    # Stretch the noise's narrow central histogram so the matcher sees real contrast.
    return np.clip(0.5 + 1.8 * (noise - 0.5), 0.0, 1.0)


def albedo(spec: TextureSpec, points: np.ndarray) -> np.ndarray:
    """(N, 3) RGB albedo in [0, 1] at ``points`` (N, 3) mm in the object's frame."""
    if spec.kind == "checker":
        # A calibration-style checker: near-black and near-white squares regardless of colour.
        level = 0.05 + 0.85 * pattern(spec, points)
        return np.repeat(level[:, None], 3, axis=1)
    swing = spec.contrast * (pattern(spec, points) - 0.5)
    colour = np.asarray(spec.colour)
    return np.clip(colour[None, :] * (1.0 + 1.6 * swing[:, None]), 0.0, 1.0)
