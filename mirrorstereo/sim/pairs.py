"""A fast generator of rectified stereo pairs with exact left disparity, for training and testing RefineNet.

Each pair is a random layered scene drawn from one seed: a slanted background plane and several
foreground layers (slanted planes, domed blobs, thin bars, frames with holes) in front of it, textured
with seeded noise, stripes, checkers or nothing at all (deliberately textureless and repetitive regions,
where matchers fail).

Geometry: every layer is a surface described in the *left* image's coordinates by a support (which left
pixels it would cover) and a smooth disparity field ``d(x, y)`` px (a plane plus an optional Gaussian
dome), with its texture glued to the same coordinates. The left view shows, at each pixel, the covering
layer of largest disparity (the closest). The right pixel ``x_r`` sees a layer at the left coordinate
``x_l`` solving ``x_l - d(x_l, y) = x_r`` (Newton; the fields keep ``dd/dx < 0.5`` so the solution is
unique), again the closest one wins. A left pixel is occluded when the right view's winner at
``x - d`` is another layer, or ``x - d < 0`` (outside the right image). All of it is vectorised over
pixels; the only Python loop is over the ~10 layers.

Photometric variety, drawn per pair: exposure gain (slightly different per view), gamma, vignetting,
Gaussian blur and independent sensor noise per view. ``photometric=False`` renders the ideal pair.

Example:
    >>> pair = make_pair(7, size=(64, 48), max_disparity_px=16)
    >>> pair.left_bgr.shape, pair.left_bgr.dtype, pair.disparity_px.dtype
    ((48, 64, 3), dtype('uint8'), dtype('float32'))
    >>> bool(0 <= pair.disparity_px.min() and pair.disparity_px.max() <= 16), pair.occluded.dtype
    (True, dtype('bool'))
    >>> bool(np.array_equal(make_pair(7, size=(64, 48), max_disparity_px=16).right_bgr, pair.right_bgr))
    True
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from mirrorstereo.check import InputError, ValueRangeError, check_positive, check_shape

# Largest |dd/dx| a layer's disparity field may have. Below 1 the map x_l -> x_l - d(x_l) is monotonic
# (no surface folds over itself in the right view); 0.5 keeps Newton's step well conditioned.
_MAX_SLOPE = 0.5
_NEWTON_STEPS = 4  # a plane is exact after 1 step; a dome converges to ~1e-6 px in 3-4
# Probabilities of noise, stripes, checker and flat (textureless) textures.
_BACKGROUND_ODDS = (0.8, 0.08, 0.06, 0.06)
_LAYER_ODDS = (0.55, 0.17, 0.13, 0.15)


@dataclass(frozen=True, eq=False)
class Pair:
    """A rectified stereo pair with exact ground truth.

    Attributes:
        left_bgr: (H, W, 3) uint8 BGR rectified left view, the reference.
        right_bgr: (H, W, 3) uint8 BGR rectified right view (left x matches right x - d).
        disparity_px: (H, W) float32 px, positive, left reference, exact at every pixel centre
            (occluded pixels included: it is the disparity of the surface the left pixel sees).
        occluded: (H, W) bool, True where the left pixel's surface point is hidden in the right view or
            falls outside it.
    """

    left_bgr: np.ndarray
    right_bgr: np.ndarray
    disparity_px: np.ndarray
    occluded: np.ndarray

    def __post_init__(self) -> None:
        check_shape(self.left_bgr, ("H", "W", 3), "left_bgr")
        size = self.left_bgr.shape[:2]
        check_shape(self.right_bgr, size + (3,), "right_bgr")
        check_shape(self.disparity_px, size, "disparity_px")
        check_shape(self.occluded, size, "occluded")

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the views."""
        return tuple(self.disparity_px.shape)  # type: ignore[return-value]


# ----------------------------------------------------------------------------------------------- layers


@dataclass(frozen=True, eq=False)
class _Texture:
    """How a layer looks at left coordinates (x, y): ``colour * shading * (1 + contrast * (p - 0.5))``
    where ``p`` in [0, 1] is the pattern (a noise canvas, stripes, a checker, or 0.5 for flat)."""

    kind: str  # noise | stripes | checker | flat
    colour: np.ndarray  # (3,) BGR in [0, 1]
    contrast: float
    shading: tuple[float, float, float, float]  # gx, gy, cx, cy: 1 + gx (x - cx) + gy (y - cy)
    frequency: tuple[float, float] = (0.0, 0.0)  # stripes/checker: cycles per px along x and y
    phase: float = 0.0
    canvas: np.ndarray | None = None  # noise: (h, w) float32 pattern over the layer's box
    origin: tuple[int, int] = (0, 0)  # (x, y) of canvas[0, 0]

    def sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Colour (N, 3) float32 at left coordinates ``x`` (N,) float32 px and ``y`` (N,) int rows."""
        if self.kind == "noise":
            # Rows are integers in both rectified views, so linear interpolation along x is all it takes.
            canvas = self.canvas
            cx = np.clip(x - self.origin[0], 0.0, canvas.shape[1] - 1.001)
            column = cx.astype(np.int32)
            frac = cx - column
            flat = np.clip(y - self.origin[1], 0, canvas.shape[0] - 1) * canvas.shape[1] + column
            p = canvas.ravel()[flat] * (1 - frac) + canvas.ravel()[flat + 1] * frac
        elif self.kind in ("stripes", "checker"):
            fx, fy = self.frequency
            wave = np.sin((2 * np.pi) * (fx * x + fy * y) + self.phase)
            if self.kind == "checker":
                wave *= np.sin((2 * np.pi) * (fx * y - fy * x) + 0.5 * self.phase)
            # A gently clipped sine: crisp-looking bars whose edges stay smooth enough over one pixel for
            # point sampling at sub-pixel positions (the right view) to agree with the left view.
            p = np.clip(0.5 + 0.7 * wave, 0.0, 1.0)
        else:
            p = np.float32(0.5)
        gx, gy, sx, sy = self.shading
        value = (1.0 + gx * (x - sx) + gy * (y - sy)) * (1.0 + self.contrast * (p - 0.5))
        return value.astype(np.float32)[:, None] * self.colour[None, :]


@dataclass(frozen=True, eq=False)
class _Layer:
    """One surface: support, disparity field and texture, all in left-image coordinates (px).

    Disparity: ``d = a + bx (x - cx) + by (y - cy) + h exp(-((x - cx)^2 / sx^2 + (y - cy)^2 / sy^2) / 2)``.
    Support: everything (``full``), a rotated ellipse with a wobbly rim (``blob``), a rotated rectangle
    (``box``, thin ones are poles and wires) or a rotated rectangle with a rectangular hole (``frame``).
    """

    shape: str
    centre: tuple[float, float]  # (cx, cy) px
    half_size: tuple[float, float]  # half extents along the rotated axes, px
    angle: float  # rad
    plane: tuple[float, float, float]  # a px, bx, by px/px
    dome: tuple[float, float, float]  # h px, sx px, sy px
    rows: tuple[int, int]  # [y0, y1) rows the support can touch
    columns: tuple[int, int]  # [x0, x1) left columns the support can touch (may pass the view's width)
    disparity_range: tuple[float, float]  # bounds of d over the support, px
    texture: _Texture
    wobble: tuple[float, ...] = ()  # blob rim: amplitude, phase pairs per harmonic 2, 3, ...
    hole: float = 0.0  # frame: the hole's half extents as a fraction of the outer ones

    def disparity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """d (broadcast of x, y) px at left coordinates x, y px."""
        return self.disparity_and_slope(x, y)[0]

    def disparity_and_slope(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray | float]:
        """d px and dd/dx at left coordinates x, y (the dome's exponential is shared by both)."""
        cx, cy = self.centre
        a, bx, by = self.plane
        d = a + bx * (x - cx) + by * (y - cy)
        h, sx, sy = self.dome
        if h == 0.0:
            return d, bx
        bump = h * np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))
        return d + bump, bx - (x - cx) * (1.0 / sx**2) * bump

    def solve_left_x(self, x_right: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The left coordinate x_l with ``x_l - d(x_l, y) = x_right``: where the right pixel hits this layer."""
        cx, cy = self.centre
        a, bx, by = self.plane
        if self.dome[0] == 0.0:  # a plane: x_l (1 - bx) = x_r + a - bx cx + by (y - cy)
            return (x_right + (a - bx * cx) + by * (y - cy)) * (1.0 / (1.0 - bx))
        x = x_right + self.disparity(x_right, y)
        for _ in range(_NEWTON_STEPS):
            d, slope = self.disparity_and_slope(x, y)
            x = x - (x - d - x_right) / (1.0 - slope)
        return x

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(broadcast of x, y) bool: does the support cover left coordinates x, y px."""
        if self.shape == "full":
            return np.ones(np.broadcast(x, y).shape, bool)
        cx, cy = self.centre
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx, dy = x - cx, y - cy
        u = dx * c + dy * s
        v = dy * c - dx * s
        hu, hv = self.half_size
        if self.shape == "blob":
            z = u * (1.0 / hu) + 1j * (v * (1.0 / hv))
            radius = np.abs(z)
            if not self.wobble:
                return radius <= 1.0
            # rim(phi) = 1 + sum_k amp_k cos(k phi + phase_k), with cos(k phi + p) = Re(e^{ik phi} e^{ip})
            # from powers of z / |z|: cheaper than arctan2 and cos per pixel.
            unit = z / np.maximum(radius, 1e-6)
            power = unit
            rim = np.ones(radius.shape, np.float32)
            for amp, phase in zip(self.wobble[::2], self.wobble[1::2]):
                power = power * unit
                rim += amp * (power * complex(math.cos(phase), math.sin(phase))).real
            return radius <= rim
        inside = (np.abs(u) <= hu) & (np.abs(v) <= hv)
        if self.shape == "frame":
            inside &= (np.abs(u) > self.hole * hu) | (np.abs(v) > self.hole * hv)
        return inside


def _noise_canvas(rng: np.random.Generator, height: int, width: int, cell_px: float) -> np.ndarray:
    """Multi-octave value noise (h, w) float32 in [0, 1]: random grids resized bicubically, finest cell
    >= 2 px so that the right view's sub-pixel samples stay close to what a camera would see."""
    total = np.zeros((height, width), np.float32)
    weight_sum = 0.0
    cell, weight = cell_px, 1.0
    while cell >= 2.0 and weight > 0.1:
        grid = rng.random((int(height / cell) + 2, int(width / cell) + 2), dtype=np.float32)
        big = cv2.resize(grid, (int(grid.shape[1] * cell), int(grid.shape[0] * cell)),
                         interpolation=cv2.INTER_CUBIC)
        total += weight * big[:height, :width]
        weight_sum += weight
        cell, weight = cell / 2.0, weight * 0.6
    if weight_sum == 0.0:  # a cell under 2 px: plain smoothed noise
        return cv2.GaussianBlur(rng.random((height, width), dtype=np.float32), (0, 0), 0.8)
    noise = total / weight_sum
    low, high = float(noise.min()), float(noise.max())
    return (noise - low) / max(high - low, 1e-6)  # stretch so contrast means the same for every layer


def _random_texture(rng: np.random.Generator, box: tuple[int, int, int, int], width: int, height: int,
                    odds: tuple[float, float, float, float]) -> _Texture:
    """A random texture for a layer covering ``box`` (x0, x1, y0, y1) px; ``odds``: probabilities of
    noise, stripes, checker, flat."""
    x0, x1, y0, y1 = box
    colour = rng.uniform(0.15, 0.85, 3).astype(np.float32)
    shading = (rng.uniform(-0.6, 0.6) / width, rng.uniform(-0.6, 0.6) / height,
               0.5 * (x0 + x1), 0.5 * (y0 + y1))
    kind = rng.choice(["noise", "stripes", "checker", "flat"], p=list(odds))
    if kind == "flat":
        return _Texture("flat", colour, 0.0, shading)
    if kind == "noise":
        # Low contrast now and then: weakly textured surfaces where matching is noisy but not hopeless.
        contrast = float(rng.choice([rng.uniform(0.08, 0.25), rng.uniform(0.4, 1.2)], p=[0.25, 0.75]))
        canvas = _noise_canvas(rng, y1 - y0, x1 - x0 + 2, float(rng.uniform(3.0, 24.0)))
        return _Texture("noise", colour, contrast, shading, canvas=canvas, origin=(x0, y0))
    # Repetitive: a period inside the search range aliases matches. A checker (a product of two sines)
    # holds frequencies up to sqrt(2) / period, so it gets longer periods to stay smooth at pixel scale.
    period = float(rng.uniform(5.0, 16.0) if kind == "stripes" else rng.uniform(8.0, 20.0))
    theta = float(rng.uniform(-0.5, 0.5) if rng.random() < 0.7 else rng.uniform(0, np.pi))
    frequency = (math.cos(theta) / period, math.sin(theta) / period)
    return _Texture(str(kind), colour, float(rng.uniform(0.4, 1.0)), shading, frequency,
                    float(rng.uniform(0, 2 * np.pi)))


def _fit_plane(rng: np.random.Generator, centre: tuple[float, float], extent: tuple[float, float],
               low: float, high: float, max_slope: float) -> tuple[tuple[float, float, float], float]:
    """A random plane (a, bx, by) whose value over the box ``centre +- extent`` stays in [low, high],
    and its swing ``|bx| ex + |by| ey`` (the plane spans ``a +- swing`` over the box)."""
    a = float(rng.uniform(low, high))
    bx, by = rng.uniform(-max_slope, max_slope, 2)
    swing = abs(bx) * extent[0] + abs(by) * extent[1]
    room = max(min(a - low, high - a), 0.0)
    if swing > room:  # flatten the plane until its corners stay in range
        scale = room / swing
        bx, by, swing = bx * scale, by * scale, room
    return (a, float(bx), float(by)), float(swing)


def _random_layers(rng: np.random.Generator, width: int, height: int, max_disparity_px: float
                   ) -> list[_Layer]:
    # Textures cover left x up to width + max disparity: the right view's last column sees that far.
    canvas_width = width + int(math.ceil(max_disparity_px)) + 2
    max_d = float(max_disparity_px)
    back_high = float(rng.uniform(0.05, 0.45)) * max_d
    centre = (0.5 * canvas_width, 0.5 * height)
    back_plane, swing = _fit_plane(rng, centre, (0.5 * canvas_width, 0.5 * height), 0.0, back_high, 0.08)
    # Mostly a matchable background: textureless and repetitive stretches should be regions of the
    # view, where a refinement can borrow from their surroundings, not the whole of it.
    back_texture = _random_texture(rng, (0, canvas_width, 0, height), width, height, _BACKGROUND_ODDS)
    layers = [_Layer("full", centre, centre, 0.0, back_plane, (0.0, 1.0, 1.0), (0, height), (0, canvas_width),
                     (back_plane[0] - swing, back_plane[0] + swing), back_texture)]
    scale = math.sqrt(width * height)
    for _ in range(int(rng.integers(4, 11))):
        shape = str(rng.choice(["box", "blob", "thin", "frame"], p=[0.3, 0.35, 0.2, 0.15]))
        cx, cy = float(rng.uniform(-0.1, 1.1) * width), float(rng.uniform(0.0, 1.0) * height)
        angle = float(rng.uniform(-np.pi, np.pi))
        wobble: tuple[float, ...] = ()
        hole = 0.0
        if shape == "thin":
            # Poles and wires: 1-3 px half-thickness, mostly near vertical (the hard case for a
            # horizontal search, since the whole structure shifts as one).
            half = (float(rng.uniform(0.8, 3.0)), float(rng.uniform(0.3, 1.2) * scale))
            angle = float(rng.normal(0.0, 0.3)) if rng.random() < 0.6 else angle
        else:
            half = tuple(float(v) for v in rng.uniform(0.05, 0.3, 2) * scale)
        if shape == "blob":
            harmonics = int(rng.integers(0, 4))
            wobble = tuple(float(v) for pair in zip(rng.uniform(0.0, 0.12, harmonics),
                                                    rng.uniform(0, 2 * np.pi, harmonics)) for v in pair)
        if shape == "frame":
            hole = float(rng.uniform(0.4, 0.8))
        reach = math.hypot(*half) * (1.0 + sum(abs(a) for a in wobble[::2])) + 1.0
        rows = (max(0, int(cy - reach)), min(height, int(math.ceil(cy + reach)) + 1))
        columns = (max(0, int(cx - reach)), min(canvas_width, int(math.ceil(cx + reach)) + 1))
        if rows[0] >= rows[1] or columns[0] >= columns[1] - 1:
            continue  # entirely outside the views
        # A foreground layer lies in front of most of the background; it may still cut through other
        # foreground layers (the z-buffer decides per pixel).
        low = min(back_high + 1.0, max_d)
        dome = (0.0, 1.0, 1.0)
        if shape == "blob" and rng.random() < 0.7:
            sx, sy = (float(v) for v in rng.uniform(0.5, 1.0, 2) * max(half))
            # Height bound: the dome's steepest slope, 0.61 h / sx, stays well under _MAX_SLOPE.
            height_px = float(rng.uniform(-0.5, 1.0)) * min(_MAX_SLOPE * 0.6 * sx, 0.3 * (max_d - low))
            dome = (height_px, sx, sy)
        dome_low, dome_high = min(dome[0], 0.0), max(dome[0], 0.0)
        plane, swing = _fit_plane(rng, (cx, cy), (reach, reach), low - dome_low, max_d - dome_high,
                                  0.25 if shape != "thin" else 0.05)
        texture = _random_texture(rng, (columns[0], columns[1], rows[0], rows[1]), width, height, _LAYER_ODDS)
        layers.append(_Layer(shape, (cx, cy), half, angle, plane, dome, rows, columns,
                             (plane[0] - swing + dome_low, plane[0] + swing + dome_high), texture, wobble, hole))
    return layers


# -------------------------------------------------------------------------------------------- rendering


def _view_window(layer: _Layer, view: str, width: int, max_disparity_px: float) -> tuple[int, int]:
    """Columns [c0, c1) of a view's sample array where ``layer`` can be the one seen.

    ``left``: the layer's own columns. ``right``: shifted by its disparity range (x_r = x_l - d).
    ``match``: samples at left column x looking up x - d(x) in the right view, so the right window
    widened by the largest disparity any left pixel can have.
    """
    c0, c1 = layer.columns
    if view != "left":
        low, high = layer.disparity_range
        c0, c1 = int(math.floor(c0 - high)) - 1, int(math.ceil(c1 - low)) + 1
        if view == "match":
            c1 += int(math.ceil(max_disparity_px)) + 1
    return max(c0, 0), min(c1, width)


def _zbuffer(layers: list[_Layer], x_view: np.ndarray, view: str, max_disparity_px: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closest layer at each sample of a view.

    Args:
        x_view: (H, W) float32 column of each sample in the view (row i of the array is image row i).
        view: ``left`` (``x_view`` are left coordinates), ``right`` (right coordinates, solved per
            layer) or ``match`` (right coordinates ``x - d`` of the left pixels, see :func:`_view_window`).
        max_disparity_px: the pair's disparity bound, px.

    Returns:
        layer index (H, W) int16 (0 is the background, which covers everything), disparity (H, W)
        float32 px, left coordinate (H, W) float32 px of the surface point seen.
    """
    height, width = x_view.shape
    all_rows = np.arange(height, dtype=np.float32)[:, None]
    background = layers[0]
    x_left = background.solve_left_x(x_view, all_rows) if view != "left" else x_view.copy()
    depth = background.disparity(x_left, all_rows).astype(np.float32)
    index = np.zeros(x_view.shape, np.int16)
    for k, layer in enumerate(layers[1:], start=1):
        (y0, y1), (c0, c1) = layer.rows, _view_window(layer, view, width, max_disparity_px)
        if c0 >= c1:
            continue
        x = x_view[y0:y1, c0:c1]
        y = all_rows[y0:y1]
        xl = layer.solve_left_x(x, y) if view != "left" else x
        d = layer.disparity(xl, y)
        wins = layer.contains(xl, y) & (d > depth[y0:y1, c0:c1])
        index[y0:y1, c0:c1][wins] = k
        depth[y0:y1, c0:c1][wins] = d[wins]
        x_left[y0:y1, c0:c1][wins] = xl[wins]
    return index, depth, x_left


def _radiance(layers: list[_Layer], index: np.ndarray, x_left: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 colour of the surface points ``x_left`` on layers ``index``."""
    image = np.empty(index.shape + (3,), np.float32)
    # Group pixels by layer with one stable sort instead of a full-image mask per layer.
    flat = index.ravel()
    order = np.argsort(flat, kind="stable")
    bounds = np.searchsorted(flat[order], np.arange(len(layers) + 1))
    rows = (order // index.shape[1]).astype(np.float32)
    xs = x_left.ravel()[order]
    out = image.reshape(-1, 3)
    for k, layer in enumerate(layers):
        part = slice(bounds[k], bounds[k + 1])
        if part.start < part.stop:
            out[order[part]] = layer.texture.sample(xs[part], rows[part].astype(np.int64))
    return image


def _camera(rng: np.random.Generator, radiance: list[np.ndarray], photometric: bool) -> list[np.ndarray]:
    """Expose both views: gain, vignetting, gamma, blur and noise, then (H, W, 3) uint8 BGR."""
    if not photometric:
        return [np.clip(np.rint(r * 255.0), 0, 255).astype(np.uint8) for r in radiance]
    height, width = radiance[0].shape[:2]
    gain = float(rng.uniform(0.6, 1.3))
    gamma = float(rng.uniform(0.75, 1.35))
    blur = float(rng.uniform(0.3, 1.2)) if rng.random() < 0.4 else 0.0
    vignette = float(rng.uniform(0.0, 0.4))
    noise = float(rng.uniform(0.0, 4.0))  # 8-bit levels
    y = np.arange(height, dtype=np.float32)[:, None]
    x = np.arange(width, dtype=np.float32)[None, :]
    views = []
    for image in radiance:
        # The two views differ a little in exposure and in where their lens darkens.
        view_gain = gain * float(rng.uniform(0.93, 1.07))
        cx, cy = width * float(rng.uniform(0.4, 0.6)), height * float(rng.uniform(0.4, 0.6))
        falloff = view_gain * (1.0 - vignette * ((x - cx) ** 2 + (y - cy) ** 2) / (0.25 * (width**2 + height**2)))
        out = np.clip(image * falloff[:, :, None], 0.0, 1.0) ** gamma * 255.0
        if blur > 0:
            out = cv2.GaussianBlur(out, (0, 0), blur)
        if noise > 0:
            out += noise * _sensor_noise(rng, out.shape)
        views.append(np.clip(np.rint(out), 0, 255).astype(np.uint8))
    return views


@functools.lru_cache(maxsize=1)
def _noise_table() -> np.ndarray:
    return np.random.default_rng(20240611).standard_normal(1 << 22, dtype=np.float32)


def _sensor_noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Unit Gaussian noise of ``shape``: a random window of one fixed table (drawing 230k normals per
    view cost more than rendering the scene); windows of different pairs and views rarely overlap."""
    table = _noise_table()
    size = int(np.prod(shape))
    if size > len(table):
        return rng.standard_normal(shape, dtype=np.float32)
    start = int(rng.integers(0, len(table) - size + 1))
    return table[start:start + size].reshape(shape)


def make_pair(seed: int, size: tuple[int, int] = (320, 240), max_disparity_px: float = 48.0, *,
              photometric: bool = True) -> Pair:
    """Draw one random layered scene and render its rectified stereo pair with exact left disparity.

    Args:
        seed: non-negative int; the same seed (and arguments) gives byte-identical arrays.
        size: (w, h) of both views, px.
        max_disparity_px: every ground-truth disparity lies in [0, max_disparity_px], px.
        photometric: True: random gain, gamma, vignetting, blur and noise (different per view where a
            real camera pair would differ); False: the ideal rendering, quantised to uint8 only.

    Returns:
        :class:`Pair` with (H, W, 3) uint8 BGR views, (H, W) float32 disparity px and (H, W) bool
        occlusion mask.

    Raises:
        ValueRangeError: negative seed, non-positive disparity range, or a view under 8 x 8 px.
        InputError: ``size`` is not (w, h).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueRangeError(f"seed: expected a non-negative integer, got {seed!r}")
    if len(size) != 2:
        raise InputError(f"size: expected (w, h), got {size!r}")
    width, height = (int(v) for v in size)
    if width < 8 or height < 8:
        raise ValueRangeError(f"size: expected at least 8 x 8 px, got {width} x {height}")
    check_positive(max_disparity_px, "max_disparity_px")
    max_d = float(max_disparity_px)
    rng = np.random.default_rng(int(seed))
    layers = _random_layers(rng, width, height, max_d)
    columns = np.broadcast_to(np.arange(width, dtype=np.float32), (height, width))

    left_index, left_d, left_x = _zbuffer(layers, columns, "left", max_d)
    right_index, _, right_x = _zbuffer(layers, columns, "right", max_d)
    # Where does each left pixel land in the right view, and is its own layer the one seen there?
    x_match = columns - left_d
    seen_index, _, _ = _zbuffer(layers, x_match, "match", max_d)
    occluded = (seen_index != left_index) | (x_match < 0.0)

    left, right = _camera(rng, [_radiance(layers, left_index, left_x), _radiance(layers, right_index, right_x)],
                          photometric)
    # The background plane touches 0 px up to float rounding; the range is documented as [0, max].
    disparity = np.clip(left_d, 0.0, max_d).astype(np.float32)
    return Pair(left, right, disparity, occluded)
