"""Training pairs rendered through a configured rig: the second generator beside :mod:`mirrorstereo.sim.pairs`.

Each pair is one seeded random object scene (:func:`~mirrorstereo.sim.random_scene.random_object_scene`:
1-4 textured spheres, boxes and cylinders in front of a textured wall), ray traced through the rig into a
raw frame with per-pixel truth, rectified with the rig's calibration (the maps of a
:class:`~mirrorstereo.runtime.remap.RemapRectifier`, passed in: ``sim`` does not import ``runtime``), and its
truth carried into the rectified views (:func:`~mirrorstereo.sim.truth.rectified_truth`, the one formula
``eval`` uses too). So the pairs carry what the real chain carries: the convex mirrors' distortion left
over after calibration, resampling blur, the views' own valid regions, and disparity in the *matched*
convention (true f B / Z minus ``calib.disparity_offset_px``).

How true the truth is: it is exactly what the chain's calibration implies (the formula ``eval`` uses), and
the pinhole-plus-distortion model of a convex view is only an approximation. On the default rig, in the
lower half of the rectified view the right view at ``x - d`` matches the left to ~3.5 grey levels, but in
its top ~3/8 (the periphery, the wall past the 300-800 mm the boards covered) the rectified rows are a pixel
or more apart and f B / Z falls ~2 px short of the images' correspondence.

Occlusion: a left pixel is occluded when its surface point lands, at ``x - d`` on the same row of the right
view, outside that view (beyond its columns, or where it has no data) or where the right view sees a
nearer surface (its own truth, carried the same way with the right maps, has a larger disparity).

Photometric variety, drawn per seed, in the raw frame where the camera makes it: exposure gain, vignetting
and optical blur (by :class:`~mirrorstereo.sim.render.RenderOptions`) and sensor noise; then, on the
rectified views, a small gain per view (the two mirrors reflect a little differently) and one response
gamma, as a lookup table.
``photometric=False`` renders the ideal frame.

Example (skipped by the test run: the first calibration renders and calibrates boards, ~30 s):
    >>> from mirrorstereo.config import resolve_config
    >>> from mirrorstereo.calib.simulated import simulated_calibration
    >>> from mirrorstereo.rectify import rectification_maps
    >>> from mirrorstereo.rig.spec import load_rig
    >>> from mirrorstereo.runtime.remap import RemapRectifier
    >>> rig = load_rig(resolve_config("default", "rig"))
    >>> sim = simulated_calibration(rig)  # doctest: +SKIP
    >>> rectifier = RemapRectifier(*rectification_maps(sim.calib), frame_size=sim.calib.frame_size)  # doctest: +SKIP
    >>> pair = make_rig_pair(3, rig, sim.calib, rectifier, sim.pose)  # doctest: +SKIP
    >>> pair.shape == sim.calib.rectified_size[::-1]  # doctest: +SKIP
    True
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from mirrorstereo.check import ValueRangeError, check_shape
from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.sim.pairs import _sensor_noise
from mirrorstereo.sim.random_scene import random_object_scene
from mirrorstereo.sim.render import RenderOptions, render
from mirrorstereo.sim.scene import SceneSpec
from mirrorstereo.sim.truth import rectified_truth

# A right pixel hides the left pixel's point when it sees a surface at least this much nearer, in
# disparity px. Both truths are nearest-neighbour samples (up to half a pixel off x - d), and the calibrated
# pinhole model of a convex view is a few tenths of a pixel off the ray tracer: a surface's own disparity
# slope over half a pixel plus that error stays well below 1 px, while the objects stand 5+ px in front of
# the wall.
OCCLUSION_TOLERANCE_PX = 1.0
# Both truths are nearest-neighbour samples of the raw frame (each up to ~0.7 rectified px off where the
# rectification magnifies) and x - d is rounded (0.5 px): a consistent chain lands within ~1.2 px. Measured
# on the default rig, 1.5 px keeps 93 % of the pixels in the middle of the view, where the calibration
# holds, and drops most of the periphery, where the rows are 1-3 px apart.
TRUST_TOLERANCE_PX = 1.5

Maps = tuple[np.ndarray, np.ndarray]


class MapRectifier(Protocol):
    """What :func:`make_rig_pair` needs of a rectifier (:class:`~mirrorstereo.runtime.remap.RemapRectifier`
    has it): the left and right (map_x, map_y) (h, w) float32 raw-frame px, and a call that rectifies a raw
    (H, W, 3) uint8 frame into (left, right)."""

    left: Maps
    right: Maps

    def __call__(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True, eq=False)
class RigPair:
    """A rectified pair rendered through a rig, with its truth; (h, w) = the calibration's rectified size.

    Attributes:
        left_bgr: (h, w, 3) uint8 BGR rectified left view, the reference; 0 outside the view.
        right_bgr: (h, w, 3) uint8 BGR rectified right view (left x matches right x - d); 0 outside.
        disparity_px: (h, w) float32 px, what a perfect matcher measures on the pair: true f B / Z minus
            ``calib.disparity_offset_px`` (the matched convention); NaN where there is no truth (outside
            the left view, or no surface). Occluded pixels keep the disparity of the surface they see.
        occluded: (h, w) bool, left pixels with truth whose surface point is hidden in the right view or
            falls outside it.
        object_id: (h, w) int16, -1 nothing, 0 background (the wall), 1.. the objects in scene order.
        depth_mm: (h, w) float32 Z in the rectified left camera frame, mm; NaN where no truth.
        trusted: (h, w) bool, pixels with truth where the calibration's correspondence is the images' own:
            the point the right view really sees at ``x - d`` projects back into the left view within
            :data:`TRUST_TOLERANCE_PX` of the pixel (occluded pixels with truth cannot be checked and
            count as trusted). False where the pinhole model of the convex view is off (its periphery,
            beyond the boards' depth): a matcher cannot find f B / Z there, so training leaves it out.
        points_mm: (h, w, 3) float32 true points in the rectified left camera frame, mm, NaN where no truth
            (what evaluation measures objects on); None when made without them.
    """

    left_bgr: np.ndarray
    right_bgr: np.ndarray
    disparity_px: np.ndarray
    occluded: np.ndarray
    object_id: np.ndarray
    depth_mm: np.ndarray
    trusted: np.ndarray
    points_mm: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_shape(self.left_bgr, ("h", "w", 3), "left_bgr")
        size = self.left_bgr.shape[:2]
        check_shape(self.right_bgr, size + (3,), "right_bgr")
        for name in ("disparity_px", "occluded", "object_id", "depth_mm", "trusted"):
            check_shape(getattr(self, name), size, name)
        if self.points_mm is not None:
            check_shape(self.points_mm, size + (3,), "points_mm")

    @property
    def shape(self) -> tuple[int, int]:
        """(h, w) of the views."""
        return tuple(self.disparity_px.shape)  # type: ignore[return-value]

    @property
    def valid(self) -> np.ndarray:
        """(h, w) bool, where the disparity has truth."""
        return np.isfinite(self.disparity_px)


def _camera(rng: np.random.Generator, photometric: bool, supersample: int, threads: int
            ) -> tuple[RenderOptions, float]:
    """The raw camera's effects for one pair: (render options with exposure gain, vignetting and blur;
    sensor noise sigma, 8-bit levels). The ranges are the fast generator's (``mirrorstereo.sim.pairs``)."""
    if not photometric:
        return RenderOptions(supersample=supersample, threads=threads), 0.0
    gain = float(rng.uniform(0.6, 1.3))
    vignetting = float(rng.uniform(0.0, 0.4))
    blur = float(rng.uniform(0.3, 1.2)) if rng.random() < 0.4 else 0.0
    noise = float(rng.uniform(0.0, 4.0))
    return RenderOptions(supersample=supersample, blur_sigma_px=blur, vignetting=vignetting, gain=gain,
                         threads=threads), noise


def _add_noise(rng: np.random.Generator, frame_bgr: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian sensor noise on the raw (H, W, 3) uint8 frame, before rectification (which resamples it as
    a real rig's would be). From the fast generator's table of normals: drawing 920k fresh ones, as
    ``RenderOptions.noise_sigma`` does, costs about 25 ms a frame, against 2 ms."""
    if sigma <= 0:
        return frame_bgr
    noisy = frame_bgr + np.float32(sigma) * _sensor_noise(rng, frame_bgr.shape)
    return np.clip(np.rint(noisy, out=noisy), 0, 255, out=noisy).astype(np.uint8)


def _response(rng: np.random.Generator) -> list[np.ndarray]:
    """Per view a (256,) uint8 lookup table: a small gain per mirror, then the sensor's response gamma."""
    gamma = float(rng.uniform(0.75, 1.35))
    levels = np.arange(256, dtype=np.float64) / 255.0
    tables = []
    for _ in range(2):
        view_gain = float(rng.uniform(0.93, 1.07))
        tables.append(np.clip(np.rint(255.0 * np.clip(levels * view_gain, 0.0, 1.0) ** gamma), 0, 255)
                      .astype(np.uint8))
    return tables


def occluded_in_right(disparity_px: np.ndarray, right_disparity_px: np.ndarray,
                      tolerance_px: float = OCCLUSION_TOLERANCE_PX) -> np.ndarray:
    """Left pixels whose point is outside the right view or hidden there by a nearer surface.

    Args:
        disparity_px: (h, w) float left truth, px, NaN where none.
        right_disparity_px: (h, w) float truth of the right view's own pixels (right x sees left x + d), px,
            NaN where the right view has no data.
        tolerance_px: how much larger the right pixel's disparity must be to hide the point, px.

    Returns:
        (h, w) bool, False where the left pixel has no truth.

    Example:
        >>> d = np.array([[1.0, 1, 1, 1, 3, 3, 1, 1]])  # a near bar (3 px) over a far wall (1 px)
        >>> right = np.array([[1.0, 3, 3, 1, 1, 1, 1, 1]])  # the right view sees the bar at x - 3
        >>> occluded_in_right(d, right).astype(int)  # outside the right view, then hidden left of the bar
        array([[1, 0, 1, 1, 0, 0, 0, 0]])
    """
    height, width = disparity_px.shape
    has = np.isfinite(disparity_px)
    column = np.rint(np.arange(width)[None, :] - np.where(has, disparity_px, 0.0)).astype(np.int64)
    inside = (column >= 0) & (column <= width - 1)
    seen = right_disparity_px[np.arange(height)[:, None], np.clip(column, 0, width - 1)]
    with np.errstate(invalid="ignore"):
        hidden = ~np.isfinite(seen) | (seen > disparity_px + tolerance_px)
    return has & (~inside | hidden)


def make_rig_pair(seed: int, rig: RigSpec, calib: RigCalibration, rectifier: MapRectifier,
                  pose: tuple[np.ndarray, np.ndarray], *, photometric: bool = True, objects: tuple[int, int] = (1, 4),
                  allow_occlusion: bool = True, supersample: int = 1, threads: int = 2) -> RigPair:
    """Render one seeded random object scene through ``rig`` and rectify it, with its truth.

    Args:
        seed: non-negative int; the same seed and arguments give byte-identical arrays.
        rig: the rig the scene is rendered through (the one ``calib`` calibrates).
        calib: its calibration; its rectified size is the pair's.
        rectifier: rectifies raw frames with ``calib``'s maps (a ``RemapRectifier``).
        pose: (R (3, 3), t (3,)) X_left = R X_world + t, mm (``SimulatedCalibration.pose``): carries the
            simulator's truth into the calibrated left camera.
        photometric: True: exposure gain, vignetting, blur, noise, per-view gain and gamma drawn from the
            seed; False: the ideal frame, quantised to uint8 only.
        objects: (fewest, most) objects in the scene, within 1..4.
        allow_occlusion: let objects hide parts of one another (False: each is seen whole).
        supersample: rays per pixel along each axis (anti-aliasing), 1..8; the truth is the centre ray's.
        threads: ray-tracing threads (the result does not depend on it).

    Returns:
        :class:`RigPair`.

    Raises:
        ValueRangeError: a negative seed, or ``objects`` outside 1..4.
        ValueError: the scene could not place its objects in both views (a rig with narrow views).
    """
    rng = _pair_rng(seed)
    scene = _scene(rng, seed, rig, objects, allow_occlusion)
    options, noise_sigma = _camera(rng, photometric, supersample, threads)
    frame = render(rig, scene, options)

    left, right = rectifier(_add_noise(rng, frame.image, noise_sigma))
    if photometric:
        left, right = (cv2.LUT(view, table) for view, table in zip((left, right), _response(rng)))
    truth = rectified_truth(frame.points_mm, frame.object_id, calib, rectifier.left, pose)
    right_truth = rectified_truth(frame.points_mm, frame.object_id, calib, rectifier.right, pose)
    occluded = occluded_in_right(truth.disparity_px, right_truth.disparity_px)
    trusted = _trusted(truth.disparity_px, right_truth.points_mm, occluded, calib)
    return RigPair(left, right, truth.disparity_px, occluded, truth.object_id, truth.depth_mm, trusted,
                   truth.points_mm)


def _pair_rng(seed: int) -> np.random.Generator:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueRangeError(f"seed: expected a non-negative integer, got {seed!r}")
    # The scene draws from default_rng(seed); the object count and the camera from this stream of the seed.
    return np.random.default_rng([int(seed), 0x52494750])


def _scene(rng: np.random.Generator, seed: int, rig: RigSpec, objects: tuple[int, int], allow_occlusion: bool
           ) -> SceneSpec:
    fewest, most = (int(n) for n in objects)
    if not 1 <= fewest <= most <= 4:
        raise ValueRangeError(f"objects: expected (fewest, most) within 1..4, got {tuple(objects)}")
    count = int(rng.integers(fewest, most + 1))
    return random_object_scene(int(seed), rig, count=count, allow_occlusion=allow_occlusion)


def rig_pair_scene(seed: int, rig: RigSpec, *, objects: tuple[int, int] = (1, 4), allow_occlusion: bool = True
                   ) -> SceneSpec:
    """The scene :func:`make_rig_pair` renders for ``seed`` with the same ``rig``, ``objects`` and
    ``allow_occlusion`` (what evaluation needs beyond the pair: e.g. the wall alone, for true volumes).

    Raises:
        ValueRangeError: a negative seed, or ``objects`` outside 1..4.
    """
    return _scene(_pair_rng(seed), seed, rig, objects, allow_occlusion)


def _trusted(disparity_px: np.ndarray, right_points_mm: np.ndarray, occluded: np.ndarray,
             calib: RigCalibration) -> np.ndarray:
    # The point the right view sees at (rint(x - d), y), in the rectified left frame, projected back with
    # the left view's P: it should land on the left pixel itself (see RigPair.trusted).
    height, width = disparity_px.shape
    has_truth = np.isfinite(disparity_px)
    y, x = np.mgrid[0:height, 0:width]
    x_right = np.rint(x - np.nan_to_num(disparity_px, nan=0.0)).astype(np.int64)
    inside = has_truth & (x_right >= 0) & (x_right < width)
    seen = right_points_mm[y, np.clip(x_right, 0, width - 1)].astype(np.float64)
    P = calib.left.P_rect
    with np.errstate(invalid="ignore", divide="ignore"):
        u = P[0, 0] * seen[..., 0] / seen[..., 2] + P[0, 2]
        v = P[1, 1] * seen[..., 1] / seen[..., 2] + P[1, 2]
        close = (np.abs(u - x) <= TRUST_TOLERANCE_PX) & (np.abs(v - y) <= TRUST_TOLERANCE_PX)
    return has_truth & (occluded | (inside & close))


def rig_pairs(seeds: Iterable[int], rig: RigSpec, calib: RigCalibration, rectifier: MapRectifier,
              pose: tuple[np.ndarray, np.ndarray], *, progress: bool = False, **options) -> Iterator[RigPair]:
    """:func:`make_rig_pair` for each seed, in order (``options``: its keyword arguments).

    progress: show a tqdm bar on stderr.
    """
    seeds = list(seeds)
    if progress:
        from tqdm import tqdm

        seeds = tqdm(seeds, desc=f"rig pairs ({rig.name})", unit="pair")
    for seed in seeds:
        yield make_rig_pair(seed, rig, calib, rectifier, pose, **options)


__all__ = ["OCCLUSION_TOLERANCE_PX", "TRUST_TOLERANCE_PX", "MapRectifier", "RigPair", "make_rig_pair",
           "occluded_in_right", "rig_pair_scene", "rig_pairs"]
