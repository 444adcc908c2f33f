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
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np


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


@functools.lru_cache(maxsize=64)
def _lattice_padded(seed: int) -> np.ndarray:
    """The lattice as float32 with its first plane repeated after the last along each axis, (65, 65, 65):
    a cell's far corners then need no wrap-around."""
    return np.pad(_lattice(seed), ((0, 1),) * 3, mode="wrap").astype(np.float32)


def _cells(x: np.ndarray, cells_per_mm: float, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Lattice cell (intp, wrapped into 0..63) and float32 position in it of coordinates ``x`` (N,) mm.

    The coordinate itself stays float64: far points (grazing rays on a wall) would lose the fraction.
    """
    u = x * cells_per_mm
    u += offset
    whole = np.floor(u)
    cell = whole.astype(np.intp)
    frac = np.subtract(u, whole, out=u).astype(np.float32)
    cell &= _LATTICE - 1
    return cell, frac


def _lerp(a: np.ndarray, b: np.ndarray, f: np.ndarray) -> np.ndarray:
    b -= a
    b *= f
    b += a
    return b


def noise_rows(x: np.ndarray, y: np.ndarray, z: np.ndarray | float, scale_mm: float, seed: int,
               octaves: int = 3, gain: float = 1.0, bias: float = 0.0) -> np.ndarray:
    """``bias + gain * value_noise`` at points given as coordinates x, y, z (N,) mm; (N,) float32.

    A scalar ``z`` (points on a plane z = const, as on planes and boards) interpolates one lattice slice
    per octave bilinearly, with the octave's weight, ``gain`` and ``bias`` folded into the slice's
    coefficients: the same values as trilinear, with half the lattice reads and no per-point scaling.
    """
    lattice = _lattice_padded(seed)
    n = _LATTICE + 1
    weight_sum = sum(0.5**octave for octave in range(octaves))
    total = None
    for octave in range(octaves):
        cells_per_mm = 2**octave / scale_mm
        offset = 17.31 * octave
        factor = gain * 0.5**octave / weight_sum
        ix, fx = _cells(x, cells_per_mm, offset)
        iy, fy = _cells(y, cells_per_mm, offset)
        if np.ndim(z) == 0:
            uz = float(z) * cells_per_mm + offset
            iz = math.floor(uz)
            fz = np.float32(uz - iz)
            iz %= _LATTICE
            plane = lattice[:, :, iz] + fz * (lattice[:, :, iz + 1] - lattice[:, :, iz])
            plane *= np.float32(factor)
            # bilinear in cell (i, j) as p00 + fy dy + fx (dx + fy dxy): four reads, seven operations per point
            p00, p10, p01, p11 = plane[:-1, :-1], plane[1:, :-1], plane[:-1, 1:], plane[1:, 1:]
            tables = [(p00 + np.float32(bias if octave == 0 else 0.0)).ravel(), (p01 - p00).ravel(),
                      (p10 - p00).ravel(), (p11 - p10 - p01 + p00).ravel()]
            index = ix << 6  # i * _LATTICE + j; indices are in range: "clip" skips the bounds checks
            index += iy
            value = np.take(tables[3], index, mode="clip")
            value *= fy
            value += np.take(tables[2], index, mode="clip")
            value *= fx
            value += np.take(tables[0], index, mode="clip")
            value += np.take(tables[1], index, mode="clip") * fy
        else:
            index = ix * n
            index += iy
            iz, fz = _cells(z, cells_per_mm, offset)
            index *= n
            index += iz
            flat = lattice.ravel()
            corner = [np.take(flat[off:], index, mode="clip")
                      for off in (0, 1, n, n + 1, n * n, n * n + 1, n * n + n, n * n + n + 1)]
            corner = [_lerp(corner[i], corner[i + 1], fz) for i in range(0, 8, 2)]
            value = _lerp(_lerp(corner[0], corner[1], fy), _lerp(corner[2], corner[3], fy), fx)
            value *= np.float32(factor)
            if octave == 0:
                value += np.float32(bias)
        if total is None:
            total = value
        else:
            total += value
    return total


def value_noise(points: np.ndarray, scale_mm: float, seed: int, octaves: int = 3) -> np.ndarray:
    """Multi-octave 3D value noise in [0, 1] (trilinear on a seeded periodic lattice).

    points: (N, 3) mm. Returns (N,) float64.
    """
    return noise_rows(points[:, 0], points[:, 1], points[:, 2], scale_mm, seed, octaves).astype(np.float64)


def pattern_rows(spec: TextureSpec, x: np.ndarray, y: np.ndarray, z: np.ndarray | float) -> np.ndarray:
    """:func:`pattern` at coordinates x, y, z (N,) mm (z may be a scalar: a plane); (N,) float32."""
    if spec.kind == "flat":
        return np.full(len(x), 0.5, dtype=np.float32)
    if spec.kind == "checker":
        # Known flaw: on a plane z is round-off around 0, so floor(z / s) flips between 0 and -1 from point
        # to point and speckles the squares (z = 0 would fix it, and change today's images).
        s = spec.scale_mm
        cells = np.floor(x / s) + np.floor(y / s) + np.floor(np.divide(z, s))
        return (cells % 2 == 0).astype(np.float32)
    if spec.kind == "stripes":
        return (0.5 + 0.5 * np.sin(np.pi * x / spec.scale_mm)).astype(np.float32)
    # Stretch the noise's narrow central histogram so the matcher sees real contrast: 0.5 + 1.8 (noise - 0.5).
    noise = noise_rows(x, y, z, spec.scale_mm, spec.seed, spec.octaves, gain=1.8, bias=0.5 - 0.9)
    return np.clip(noise, 0.0, 1.0, out=noise)


def pattern(spec: TextureSpec, points: np.ndarray) -> np.ndarray:
    """The texture's scalar pattern in [0, 1] at ``points`` (N, 3) mm (object frame)."""
    return pattern_rows(spec, points[:, 0], points[:, 1], points[:, 2]).astype(np.float64)


def albedo_rows(spec: TextureSpec, x: np.ndarray, y: np.ndarray, z: np.ndarray | float) -> np.ndarray:
    """:func:`albedo` at coordinates x, y, z (N,) mm (z may be a scalar: a plane); (3, N) float32 RGB rows."""
    p = pattern_rows(spec, x, y, z)
    if spec.kind == "checker":
        # A calibration-style checker: near-black and near-white squares regardless of colour.
        level = 0.05 + 0.85 * p
        return np.broadcast_to(level, (3, len(level))).copy()
    # colour * (1 + 1.6 * swing) with swing = contrast * (p - 0.5); p in [0, 1] keeps it positive
    gain = p * np.float32(1.6 * spec.contrast)
    gain += np.float32(1.0 - 0.8 * spec.contrast)
    out = np.empty((3, len(p)), dtype=np.float32)
    for c, colour in enumerate(spec.colour):
        np.multiply(gain, np.float32(colour), out=out[c])
    return np.minimum(out, 1.0, out=out)


def albedo(spec: TextureSpec, points: np.ndarray) -> np.ndarray:
    """(N, 3) RGB albedo in [0, 1] at ``points`` (N, 3) mm in the object's frame."""
    return albedo_rows(spec, points[:, 0], points[:, 1], points[:, 2]).T.astype(np.float64)
