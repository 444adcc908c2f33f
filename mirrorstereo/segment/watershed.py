"""Object identification: marker-controlled watershed on the rectified left view.

Markers come from the disparity: the supporting background is fitted as a low-order surface in
disparity (:func:`~mirrorstereo.segment.background.fit_background_surface`), objects are what stands
significantly nearer. Sure foreground is the strongly nearer part, cut along disparity steps (so that two
objects that touch in the image stay two) and shrunk; sure background the part on the surface, shrunk;
the band between them is left to ``cv2.watershed``, which floods it along the image. With a frame of the
empty rig (``background_bgr``), the colour difference to it sharpens both markers and the flooding.
Without one, each flooded label is then refined by GrabCut on the view's colours
(:func:`_refine_by_colour`): the flooding stops at an object's strongest inner edge, on a box often the
crease to a side face the right view cannot see, and colour models of the object and of the wall around
it take the face back. Once the objects are labelled, the background surface is refitted on the
background's own pixels at ``refit_order`` (the surface the volumes close against).

Holes of the matcher are filled with the farther of their row neighbours
(:func:`~mirrorstereo.match.fill_scanline_background`, with the background surface closing each row's
ends): most holes are occlusions next to an object's left edge, which lie on the background. A filled
hole never seeds an object, and next to an object it seeds nothing: an object's own left limb, which
the right view cannot see, is such a hole and is left to the flooding. The exception is the band of
background the object hides from the right view, whose width the disparities at a hole run's ends give
(:func:`_occlusion_band`): it seeds background up to the object's limb, where the flooding had let the
object leak into the wall wherever the two have similar colours.

Example:
    >>> import numpy as np
    >>> from mirrorstereo.match import Disparity
    >>> from mirrorstereo.segment import match_objects
    >>> rng = np.random.default_rng(0)
    >>> left = rng.integers(100, 156, (60, 80, 3), dtype=np.uint8)  # a textured grey wall
    >>> left[20:40, 30:50] = (40, 40, 220)  # a red object
    >>> d = np.full((60, 80), 10.0, np.float32)
    >>> d[20:40, 30:50] = 25.0  # standing 15 px nearer than the wall
    >>> seg = segment_objects(left, Disparity(d, np.ones_like(d, bool)))
    >>> truth = np.zeros((60, 80), int)
    >>> truth[20:40, 30:50] = 1
    >>> seg.count, match_objects(seg.labels, truth).mean_iou > 0.8, int(seg.labels[5, 5])
    (1, True, 0)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from mirrorstereo.check import InputError, check_shape
from mirrorstereo.match.config import MatcherConfig
from mirrorstereo.match.disparity import Disparity
from mirrorstereo.match.fill import fill_scanline_background, row_neighbours, row_values
from mirrorstereo.match.texture import view_data
from mirrorstereo.segment.background import BackgroundSurface, fit_background_surface, refit_background_surface

NO_DATA = -1  # label outside the rectified view (no image data, no disparity)
BACKGROUND = 0

# cv2.watershed's own marker values: 0 unknown, -1 on the watershed lines it draws
_WS_UNKNOWN, _WS_BACKGROUND, _WS_FIRST_OBJECT = 0, 1, 2


@dataclass(frozen=True)
class WatershedConfig:
    """Settings of :func:`segment_objects`. Disparity thresholds are in px of the matched disparity.

    The figures behind each default (the scenes it was chosen on, before and after) are in docs/objects.md,
    "The segmentation's settings".

    Attributes:
        background_order: 1: the background is a plane in disparity (an ideal pinhole pair looking at a
            wall); 2: a quadratic surface, the default: a convex-mirror view is not a pinhole, and the
            calibrated model leaves a flat wall up to about 2 px off a plane at the periphery of the
            default rig's views, enough to raise false objects there.
        inlier_px: half width of the band around the background surface that counts as on it, for the
            fit, px.
        foreground_px: a pixel at least this much nearer than the background (in disparity) is sure
            foreground, px.
        background_px: a pixel at most this much nearer is sure background, px.
        edge_px: a disparity step of at least this between neighbours separates two regions (object from
            object, object from background), px.
        foreground_erode_px: radius by which sure foreground shrinks (the matcher's window fattens
            objects by about half a window), px.
        background_erode_px: radius by which sure background shrinks away from the unknown band, px.
        min_object_px: sure-foreground components with fewer measured pixels are dropped (speckles), px.
        hole_margin_px: matcher holes closer than this to measured foreground are left to the flooding
            instead of marking background (self-occluded limbs of objects are such holes), px.
        occlusion_band: holes that the occlusion geometry puts on the background (the band an object
            hides from the right view, :func:`_occlusion_band`) are sure background, even within
            ``hole_margin_px`` of an object (without a background frame; with one, its colour difference
            decides); without it the flooding gave the band to the object wherever the two look alike.
        occlusion_margin_px: the band stops this short of where the first measured object pixel puts its
            end, px: that pixel's disparity is the nearest the object's silhouette can be, and a face
            turned away from the right view (a box's side) lies farther, behind a narrower band.
        occlusion_ramp_px: a matcher without a second left-right pass (SGBM's own one-pass check) lets
            through a ramp at an object's left edge, its window straddling the silhouette: the object's
            disparity falls over a few pixels into the band, so the band sized from the run's end pixel
            is too narrow and the run shorter than it. Above 1, the object's disparity at a run's end is
            the largest measured over this many pixels from it, and a run shorter than its band is band
            all the same. 0 (two-pass matchers, whose check removes the ramp): the end pixel's own
            disparity, short runs left to the flooding. :func:`segmentation_for` picks it per matcher.
        difference_foreground: with a background frame, a colour difference (max over channels, 8-bit,
            after smoothing) at least this is sure foreground.
        difference_background: with a background frame, a difference below this is required for sure
            background.
        smooth_px: sigma of the Gaussian that smooths the image the watershed floods, px (0: none).
        seed: seeds the robust background fit.
        grabcut_iterations: without a background frame, each object's label is refined by GrabCut
            (``cv2.grabCut``: colour models of the object and its surroundings, a graph cut along the
            image's edges) around it, :func:`_refine_by_colour`; this many iterations (0: the watershed's
            labels as they are). The flooding stops at the strongest edge between the markers, which on a
            box is often the crease to a side face the right view cannot see (a hole, no marker): the
            face is lost to the background. With the box's colours it is not. One iteration stops short
            of the cut. It costs the segment stage about as much again.
        grabcut_margin_px: the box GrabCut works in: the object's label widened by this, px. It bounds how
            far a face can reach beyond the label.
        grabcut_core_open_px: the sure-object core GrabCut starts from (:func:`_refine_by_colour`) loses its
            parts thinner than about twice this (a morphological opening with a disk of this radius, px; 0:
            none); they start as probably object and the colours decide. The matcher fattens an object into
            the wall beside it, a tongue of wall at disparities near the object's that the left-right check
            lets through, and the 2 px erosion alone left the middle of a tongue 7 to 14 px wide in the core,
            where GrabCut must keep it. A narrow side face in shadow is thin too and goes with the wall: the
            second, shading-invariant cut gives such measured pixels back (``shading_invariant_holes``).
        grabcut_core_chromaticity: the core also loses its pixels whose chromaticity (the blue and red shares
            of :func:`shading_invariant`, smoothed 1.5 px) lies nearer the median of the wall's measured pixels
            in GrabCut's box than the median of the core's own: a tongue too thick for the opening still has
            the wall's colours, and starts as probably object for the cut to decide. Shading does not move the
            chromaticity, so a lit object's face in shadow stays in the core.
        shading_invariant_holes: GrabCut's colour models see a face in shadow as unlike the lit object: a box's
            dark side face that only the left view sees (matcher holes) went to the wall, and the volume with
            it. With this, GrabCut runs a second time on :func:`shading_invariant` of the view, its holes
            starting as probably object (a wide face in shadow would otherwise teach the wall's colour model
            its colours), and each object also takes the pixels without a measured disparity that this second
            cut gives it and the first left to the background, and the measured pixels of its own watershed
            label that the first cut left so (``grabcut_core_open_px``). It costs a second GrabCut per object.
        shading_invariant_in_front_px: the second cut (``shading_invariant_holes``) also gives each object the
            measured pixels it takes that stand at least ``foreground_px`` in front of the background, wherever
            the first cut and the watershed left them, in 8-connected pieces of at least this many pixels (0:
            none). A box's or a cylinder's face in shadow is measured in speckles there, too thin for sure
            foreground, and the flooding stopped at the crease to it. The tongues of wall the matcher fattens an
            object into stand in front too, but the shading-invariant image shows the wall's colours there and
            the cut leaves them. The pieces' size keeps single pixels and short runs along the outline out
            (given those, test seed 0's box moved outward: area +8.8 -> +9.8 % with two-pass SGM).
        bridge_holes_px: runs of matcher holes in a row at most this long, in a patch of holes the objects'
            measured pixels enclose, with no depth step across them (:func:`_hole_bridges`), join the sure
            foreground on their two sides into one object, px (0: no joining). Only which markers form one
            object changes, not the markers: a box whose face in shadow such runs cut from its lit front
            along the crease is one object, not two. The enclosure decides, the length only bounds a bridge
            (any length from 2 to 30 px gave the same labels on seeds 0-9 and 100-399).
        refit_order: order (1, 2 or 3) of the background surface refitted, after labelling, on the pixels
            labelled background (:func:`~mirrorstereo.segment.background.refit_background_surface`);
            the returned ``background`` is that surface. 3: the volumes closed against it were nearer the
            truth than against the quadratic fit.
    """

    background_order: int = 2
    inlier_px: float = 1.0
    foreground_px: float = 3.0
    background_px: float = 0.8
    edge_px: float = 2.5
    foreground_erode_px: int = 2
    background_erode_px: int = 2
    min_object_px: int = 150
    hole_margin_px: int = 8
    difference_foreground: float = 30.0
    difference_background: float = 12.0
    smooth_px: float = 1.0
    seed: int = 0
    refit_order: int = 3
    occlusion_band: bool = True
    occlusion_margin_px: float = 2.0
    occlusion_ramp_px: int = 0
    grabcut_iterations: int = 4
    grabcut_margin_px: int = 15
    grabcut_core_open_px: int = 5
    grabcut_core_chromaticity: bool = True
    shading_invariant_holes: bool = True
    shading_invariant_in_front_px: int = 10
    bridge_holes_px: int = 6

    def __post_init__(self) -> None:
        if self.background_order not in (1, 2):
            raise ValueError(f"background_order: expected 1 or 2, got {self.background_order}")
        for name in ("inlier_px", "foreground_px", "background_px", "edge_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a positive number, got {getattr(self, name)}")
        if self.background_px >= self.foreground_px:
            raise ValueError(f"background_px ({self.background_px}) must be below foreground_px "
                             f"({self.foreground_px})")
        for name in ("foreground_erode_px", "background_erode_px", "min_object_px", "hole_margin_px",
                     "occlusion_ramp_px", "grabcut_iterations", "grabcut_margin_px", "grabcut_core_open_px",
                     "shading_invariant_in_front_px", "bridge_holes_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
        if not self.occlusion_margin_px >= 0:
            raise ValueError(f"occlusion_margin_px: expected >= 0, got {self.occlusion_margin_px}")
        if not 0 <= self.difference_background < self.difference_foreground:
            raise ValueError("difference_background must be >= 0 and below difference_foreground")
        if self.smooth_px < 0:
            raise ValueError(f"smooth_px: expected >= 0, got {self.smooth_px}")
        if self.refit_order not in (1, 2, 3):
            raise ValueError(f"refit_order: expected 1, 2 or 3, got {self.refit_order}")


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Objects in the rectified left view.

    Attributes:
        labels: (H, W) int32: -1 no data (outside the view), 0 background, 1..count objects.
        count: number of objects.
        background: the background surface in matched disparity (px), refitted on the pixels labelled
            background (``refit_order``), or None where there was too little disparity to fit one (then
            every pixel with data is background).
        residual_px: (H, W) float32, hole-filled disparity minus the first (RANSAC) background surface,
            px (NaN outside the data mask, or everywhere without a surface): how far in front of the
            background each pixel stands, as the markers saw it.
    """

    labels: np.ndarray
    count: int
    background: BackgroundSurface | None
    residual_px: np.ndarray


ONE_PASS_RAMP_PX = 7  # occlusion_ramp_px for one-pass matchers (see segmentation_for)


def segmentation_for(matcher: MatcherConfig, config: WatershedConfig = WatershedConfig()) -> WatershedConfig:
    """``config`` with the occlusion band set for ``matcher``: ``occlusion_ramp_px`` =
    :data:`ONE_PASS_RAMP_PX` where the matcher has no second left-right pass
    (:attr:`~mirrorstereo.match.MatcherConfig.one_pass`), else 0. With the bundle's one-pass edge SGM
    (traced depth, over 0..79 px), volumes within 5 %: seeds 0-9 27 -> 29 of 30 (worst 17.6 -> 7.7 %),
    development seeds 100-129 81 -> 83 of 90 (5 px: 28/30, 82/90); over today's 0..111 px 28 -> 29 of 30
    (worst 17.7 -> 8.5 %), development 85 and 85 of 90 (worst 7.2 -> 6.9 %); with the two-pass SGM of
    ``objects-check`` the same setting loses on the development seeds (88 -> 85 of 90), so it stays 0
    there.
    """
    return replace(config, occlusion_ramp_px=ONE_PASS_RAMP_PX if matcher.one_pass else 0)


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _erode(mask: np.ndarray, radius: int) -> np.ndarray:
    if radius == 0:
        return mask
    return cv2.erode(mask.astype(np.uint8), _disk(radius), borderType=cv2.BORDER_REPLICATE).astype(bool)


def view_data_mask(left_bgr: np.ndarray) -> np.ndarray:
    """(H, W) bool: where a rectified view holds image data (rectification writes 0 outside the view):
    :func:`mirrorstereo.match.texture.view_data`, which the one-pass matcher also reads for the right view.
    """
    return view_data(left_bgr)


def _depth_edges(disparity_px: np.ndarray, valid: np.ndarray, step_px: float) -> np.ndarray:
    """(H, W) bool: pixels on either side of a neighbour step of at least ``step_px`` (valid pairs only)."""
    edges = np.zeros(disparity_px.shape, bool)
    for axis in (0, 1):
        step = np.abs(np.diff(disparity_px, axis=axis)) >= step_px
        both = np.logical_and(np.take(valid, range(valid.shape[axis] - 1), axis=axis),
                              np.take(valid, range(1, valid.shape[axis]), axis=axis))
        jump = step & both
        if axis == 0:
            edges[:-1] |= jump
            edges[1:] |= jump
        else:
            edges[:, :-1] |= jump
            edges[:, 1:] |= jump
    return edges


def _fill_holes(disparity_px: np.ndarray, measured: np.ndarray, background_px: np.ndarray) -> np.ndarray:
    """(H, W) float32: measured disparity, holes filled with the farther of their row neighbours.

    A hole open to one side only (the view's edge, the part of the left view the right view does not
    see) would take whatever lies on its one side, often an object; a column of the background
    surface at each end of every row closes such holes onto the background instead.
    """
    height, width = disparity_px.shape
    padded = np.empty((height, width + 2), np.float32)
    padded[:, 1:-1] = disparity_px
    padded[:, 0], padded[:, -1] = background_px[:, 0], background_px[:, -1]
    ends = np.ones((height, 1), bool)
    valid = np.concatenate([ends, measured, ends], axis=1)
    return fill_scanline_background(Disparity(padded, valid)).disparity_px[:, 1:-1]


def _occlusion_band(disparity_px: np.ndarray, measured: np.ndarray, near_px: np.ndarray,
                    config: WatershedConfig, neighbours: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(H, W) bool: matcher holes that the occlusion geometry puts on the background.

    Left x matches right x - d, so an object at left columns [a, b] with disparity d_o covers right
    columns [a - d_o, b - d_o] and hides from the right view the background pixels whose own match
    x - d_b falls there: the band [a - (d_o - d_b), a) just left of the object. In a row, a run of holes
    whose left end is measured off the objects (residual below ``foreground_px``: the wall, where the
    background surface may be a pixel off) and whose right end on an object (at least ``foreground_px``)
    is that band followed by the object's own limb the right view cannot see. Its first d_o - d_b pixels,
    d_o and d_b the disparities at the run's ends, less ``occlusion_margin_px``, are the band; a run
    shorter than d_o - d_b does not fit the geometry (the matcher measured part of the band, or an end's
    disparity is wrong) and is left out, unless ``occlusion_ramp_px`` says the matcher ramps an object's
    disparity into its band: then d_o is the largest disparity that many pixels from the run's end and
    short runs count too.

    Args:
        disparity_px, measured: (H, W) the matcher's disparity (px) and where it measured one.
        near_px: (H, W) float, how far each pixel stands in front of the background surface, px.
        config: uses ``foreground_px``, ``occlusion_margin_px`` and ``occlusion_ramp_px``.
        neighbours: ``row_neighbours(measured)`` if the caller has it already.
    """
    width = measured.shape[1]
    # the nearest measured pixel on each side (-1 / width: none)
    left, right = row_neighbours(measured) if neighbours is None else neighbours
    bounded = ~measured & (left >= 0) & (right < width)
    on_background = row_values(near_px, left) < config.foreground_px
    on_object = row_values(near_px, right) >= config.foreground_px
    ramped = config.occlusion_ramp_px > 1
    object_px = disparity_px
    if ramped:
        # the largest measured disparity over [x, x + ramp): a 1 x ramp dilation anchored at its left end
        measured_px = np.where(measured, disparity_px, -np.inf).astype(np.float32)
        object_px = cv2.dilate(measured_px, np.ones((1, config.occlusion_ramp_px), np.uint8), anchor=(0, 0),
                               borderType=cv2.BORDER_REPLICATE)
    band_px = row_values(object_px, right) - row_values(disparity_px, left)
    fits = ramped | (right - left - 1 >= band_px)
    columns = np.arange(width)[None, :]
    return bounded & on_background & on_object & fits & (columns - left - 1 < band_px - config.occlusion_margin_px)


def _hole_bridges(disparity_px: np.ndarray, measured: np.ndarray, sure_fg: np.ndarray, near_px: np.ndarray,
                  data: np.ndarray, config: WatershedConfig,
                  neighbours: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(H, W) bool: matcher holes inside one surface, which join the sure foreground on either side of them.

    A run of holes in a row, at most ``bridge_holes_px`` long, whose two ends are sure foreground with
    disparities less than ``edge_px`` apart, and which lies in a patch of holes enclosed by the objects: no
    measured pixel off the objects (nearer the background surface than ``foreground_px``) and no pixel
    outside the view borders the patch. Such patches lie on a crease or a dark stretch of one object, and
    the foreground erosion widens each by its radius, enough for a few of them above one another to cut an
    object's sure foreground in two (a box's face in shadow, split from its lit front). The gap between two
    objects side by side at one depth is holes too (the right view sees other parts of the wall through
    it), but the patch runs out onto the wall above and below them.

    Args:
        disparity_px, measured: (H, W) the matcher's disparity (px) and where it measured one.
        sure_fg: (H, W) bool sure foreground before the erosion.
        near_px: (H, W) float, how far each pixel stands in front of the background surface, px.
        data: (H, W) bool, where the view has data.
        config: uses ``bridge_holes_px``, ``edge_px`` and ``foreground_px``.
        neighbours: ``row_neighbours(measured)`` if the caller has it already.
    """
    width = measured.shape[1]
    left, right = row_neighbours(measured) if neighbours is None else neighbours
    bounded = ~measured & (left >= 0) & (right < width)
    ends_fg = row_values(sure_fg, left) & row_values(sure_fg, right)
    step_px = np.abs(row_values(disparity_px, right) - row_values(disparity_px, left))
    runs = bounded & ends_fg & (step_px < config.edge_px) & (right - left - 1 <= config.bridge_holes_px)
    if not runs.any():
        return runs
    holes = data & ~measured
    _, patches = cv2.connectedComponents(holes.astype(np.uint8), connectivity=8)
    off_objects = (measured & (near_px < config.foreground_px)) | ~data
    beside = cv2.dilate(off_objects.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    open_patch = np.zeros(int(patches.max()) + 1, bool)
    open_patch[patches[beside & holes]] = True
    return runs & ~open_patch[patches]


def _difference(left_bgr: np.ndarray, background_bgr: np.ndarray, smooth_px: float) -> np.ndarray:
    """(H, W) float32 max-over-channels |left - background|, 8-bit units, smoothed against sensor noise."""
    diff = cv2.absdiff(left_bgr, background_bgr).max(axis=2).astype(np.float32)
    return cv2.GaussianBlur(diff, (0, 0), max(smooth_px, 1.0))


def _lines_by_colour(left_bgr: np.ndarray, markers: np.ndarray, lines: np.ndarray,
                     grown: np.ndarray) -> np.ndarray:
    """(H, W) int32 labels for the watershed line pixels: a line pixel next to an object goes to it where
    its colour is nearer the mean colour of the object pixels than that of the background pixels in its
    5 x 5 neighbourhood, else it keeps ``grown`` (the smallest neighbouring label).

    A line pixel straddles the silhouette and its colour blends the two sides by its coverage, so the
    nearer mean says on which side its centre lies. Giving every line pixel to the background shrank
    the objects by about half a pixel along their whole outline (-2 % of their pixels, area -3 % with
    the true depth, on development seeds 100-109), giving every one to the object grew them (+3 %).

    Args:
        left_bgr: (H, W, 3) uint8 BGR rectified left view (unsmoothed).
        markers: (H, W) int32 cv2.watershed's output: -1 lines, 1 background, 2.. objects.
        lines: (H, W) bool, ``markers == -1``.
        grown: (H, W) int32, the line pixels' smallest neighbouring label.
    """
    beside = cv2.dilate(np.where(lines, 0, markers).astype(np.float32), _disk(1)).astype(np.int32)
    image = left_bgr.astype(np.float32)
    box = (5, 5)

    def mean_colour(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        count = cv2.boxFilter(mask.astype(np.float32), -1, box, normalize=False)
        total = cv2.boxFilter(image * mask[..., None], -1, box, normalize=False)
        return total / np.maximum(count, 1)[..., None], count

    object_mean, object_count = mean_colour(markers >= _WS_FIRST_OBJECT)
    background_mean, background_count = mean_colour(markers == _WS_BACKGROUND)
    nearer_object = (np.linalg.norm(image - object_mean, axis=-1)
                     < np.linalg.norm(image - background_mean, axis=-1))
    to_object = (lines & (beside >= _WS_FIRST_OBJECT) & (object_count > 0)
                 & ((background_count == 0) | nearer_object))
    return np.where(to_object, beside, grown).astype(np.int32)


def shading_invariant(bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 image in which a surface's shading moves its colour little: its blue and red shares
    of the channel sum (stretched) and its intensity at a quarter of its contrast.

    A face in shadow keeps its chromaticity and loses intensity; keeping a little of the intensity keeps
    some of the edges it carries (the chromaticity alone moved the labels' outlines: areas within 5 % 206 ->
    175 of 300, development seeds, when it replaced the view in the first cut). The shares are stretched
    twice as much as the view's 8 bits would need ([0.22, 0.55] onto [0, 255]): a shadowed side face and the
    wall beside it differ by 0.05 in their blue share (held-out seed 245's box). With half that stretch and
    half the intensity's contrast such a face came back in 1 of the 8 seeded scenes of
    ``tests/segment/test_watershed.py``, with these in 6 (the figures: :class:`WatershedConfig`'s
    ``shading_invariant_holes``).

    Args:
        bgr: (H, W, 3) uint8 BGR image.

    Example:
        >>> lit = np.full((1, 1, 3), (60, 200, 230), np.uint8)                 # a yellowish face (BGR)
        >>> shadow = (lit * 0.45).astype(np.uint8)                             # the same face in shadow
        >>> wall = np.full((1, 1, 3), (110, 100, 120), np.uint8)               # a pinkish grey wall
        >>> far = lambda a, b: float(np.abs(a.astype(int) - b.astype(int)).max())
        >>> far(shadow, lit), far(shadow, wall)                         # in BGR the shadow is nearer the wall
        (127.0, 83.0)
        >>> far(*map(shading_invariant, (shadow, lit))), far(*map(shading_invariant, (shadow, wall)))
        (23.0, 87.0)
    """
    check_shape(bgr, ("H", "W", 3), "bgr")
    x = bgr.astype(np.float32) + 1.0
    total = x.sum(axis=-1)
    # a channel's share is 1/3 on grey; 765 s - 167.5 maps [0.22, 0.55] onto [0, 255]: grey at 87.5
    blue, red = (np.clip(765.0 * x[..., c] / total - 167.5, 0, 255) for c in (0, 2))
    intensity = total / 12.0 + 96.0  # mean / 4 + 96: [96, 160]
    return np.dstack([blue, red, intensity]).astype(np.uint8)


def _pieces_of_at_least(mask: np.ndarray, min_px: int) -> np.ndarray:
    """(H, W) bool: the 8-connected pieces of ``mask`` (H, W) bool with at least ``min_px`` pixels."""
    _, pieces, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_px
    keep[0] = False
    return keep[pieces]


def _chromaticity(invariant: np.ndarray, smooth_px: float = 1.5) -> np.ndarray:
    """(H, W, 2) float32: the blue and red shares of :func:`shading_invariant`'s image (H, W, 3) uint8,
    smoothed by a Gaussian of ``smooth_px`` against the texture's and the sensor's grain."""
    return cv2.GaussianBlur(np.ascontiguousarray(invariant[..., :2], np.float32), (0, 0), smooth_px)


MIN_WALL_PX = 20  # wall pixels a box needs before its median chromaticity says anything


def _wall_coloured(chromaticity: np.ndarray, core: np.ndarray, wall: np.ndarray) -> np.ndarray:
    """(h, w) bool: the pixels whose chromaticity (h, w, 2) lies nearer the median over ``wall`` (h, w) bool
    than the median over ``core`` (h, w) bool; all False where either holds too few pixels to say.

    Example:
        >>> chroma = np.zeros((1, 40, 2), np.float32); chroma[0, 10:] = 100   # object 0, wall 100
        >>> core = np.zeros((1, 40), bool); core[0, :12] = True               # with 2 px of wall (a tongue)
        >>> wall = ~core
        >>> np.flatnonzero(_wall_coloured(chroma, core, wall) & core).tolist()
        [10, 11]
        >>> bool(_wall_coloured(chroma, core, wall & (np.arange(40) < 30)).any())  # 18 wall pixels: too few
        False
    """
    if not core.any() or wall.sum() < MIN_WALL_PX:
        return np.zeros(core.shape, bool)
    to_object = np.linalg.norm(chromaticity - np.median(chromaticity[core], axis=0), axis=-1)
    to_wall = np.linalg.norm(chromaticity - np.median(chromaticity[wall], axis=0), axis=-1)
    return to_wall < to_object


def _refine_by_colour(left_bgr: np.ndarray, labels: np.ndarray, measured: np.ndarray, near_px: np.ndarray,
                      config: WatershedConfig, holes_probable: bool = False,
                      chromaticity: np.ndarray | None = None) -> np.ndarray:
    """(H, W) int32 labels with each object's label refined by GrabCut (``cv2.grabCut``) in a box around it.

    Per object, in its label's bounding box widened by ``grabcut_margin_px``: sure object is the label
    shrunk by ``foreground_erode_px`` where the disparity stands ``foreground_px`` in front of the
    background; probably object the rest of the label; sure background the wall measured on the
    background surface (within ``background_px``), the other objects and the pixels without data;
    probably background the rest, holes included. GrabCut fits colour models to both and cuts along the
    image's edges; the object keeps the parts connected to its sure part, and takes only pixels no object
    holds yet. Objects are refined in label order.

    The occlusion band is not sure background here: sized from the first measured object pixel, it
    reaches over a side face turned away from the right view, the face this step is there to recover
    (with it: held-out volumes within 5 % 291 of 300, without 295).

    With ``holes_probable`` the holes start as probably object instead: GrabCut learns its first colour
    models from the pixels' starting classes, and a wide face in shadow with no disparity (a box's side
    face, only the left view sees) then taught the wall's model its own colours and stayed with the wall.
    Started as object, the holes whose colours are the wall's go back to it; the shading-invariant cut
    runs so (see :class:`WatershedConfig`'s ``shading_invariant_holes``). The box's margin bounds how far a
    face can reach beyond the label: of a 20 px face, 15 px come back at ``grabcut_margin_px`` 15.

    Args:
        left_bgr: (H, W, 3) uint8 BGR rectified left view.
        labels: (H, W) int32: -1 no data, 0 background, 1..N objects.
        measured: (H, W) bool, where the matcher measured a disparity (and the view has data).
        near_px: (H, W) float, how far each pixel stands in front of the background surface, px.
        config: uses ``grabcut_iterations``, ``grabcut_margin_px``, ``foreground_erode_px``,
            ``foreground_px``, ``background_px`` and ``seed``.
        holes_probable: the pixels without a measured disparity in the box start as probably object.
        chromaticity: optional (H, W, 2) float chromaticity of the view (:func:`_chromaticity`): core pixels
            whose chromaticity lies nearer the wall's than the object's are left out of the core
            (``grabcut_core_chromaticity``).
    """
    out = labels.copy()
    height, width = labels.shape
    margin = config.grabcut_margin_px
    wall = measured & (near_px <= config.background_px)
    for label in np.unique(labels[labels > 0]):  # a loop over objects, each on its box
        rows, cols = np.nonzero(labels == label)
        box = (slice(max(rows.min() - margin, 0), min(rows.max() + margin + 1, height)),
               slice(max(cols.min() - margin, 0), min(cols.max() + margin + 1, width)))
        own = out[box] == label
        core = _erode(own, config.foreground_erode_px) & measured[box] & (near_px[box] >= config.foreground_px)
        if config.grabcut_core_open_px > 0:  # thin parts of the core are left to the colours (WatershedConfig)
            opened = cv2.morphologyEx(core.astype(np.uint8), cv2.MORPH_OPEN, _disk(config.grabcut_core_open_px))
            core = opened.astype(bool)
        if chromaticity is not None:
            core &= ~_wall_coloured(chromaticity[box], core, wall[box] & ~own)
        mask = np.where(own, cv2.GC_PR_FGD, cv2.GC_PR_BGD).astype(np.uint8)
        mask[wall[box] & ~own] = cv2.GC_BGD
        mask[(out[box] < 0) | ((out[box] > 0) & ~own)] = cv2.GC_BGD
        if holes_probable:
            mask[~measured[box] & (mask == cv2.GC_PR_BGD)] = cv2.GC_PR_FGD
        mask[core] = cv2.GC_FGD
        if not core.any() or not (mask == cv2.GC_BGD).any():
            continue
        cv2.setRNGSeed(config.seed)  # its colour models start from k-means on OpenCV's global generator
        cv2.grabCut(np.ascontiguousarray(left_bgr[box]), mask, None, np.zeros((1, 65)), np.zeros((1, 65)),
                    config.grabcut_iterations, cv2.GC_INIT_WITH_MASK)
        found = (mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)
        _, parts = cv2.connectedComponents(found.astype(np.uint8), connectivity=4)
        found &= np.isin(parts, np.unique(parts[core & found]))
        region = out[box]
        region[own & ~found] = BACKGROUND
        region[found & (region == BACKGROUND)] = label
    return out


def segment_objects(left_bgr: np.ndarray, disparity: Disparity, config: WatershedConfig = WatershedConfig(), *,
                    data_mask: np.ndarray | None = None, background_bgr: np.ndarray | None = None) -> Segmentation:
    """Label the objects standing in front of the background of a rectified left view.

    Args:
        left_bgr: (H, W, 3) uint8 BGR rectified left view.
        disparity: the matcher's left disparity, (H, W) float32 px with its valid mask.
        config: thresholds and morphology.
        data_mask: (H, W) bool, where the view has data; None: :func:`view_data_mask` of ``left_bgr``.
        background_bgr: optional (H, W, 3) uint8 BGR rectified left view of the empty rig (same
            rectification), whose colour difference to ``left_bgr`` marks objects too.

    Returns:
        :class:`Segmentation`; labels (H, W) int32, -1 outside ``data_mask``, 0 background, 1..N objects.

    Raises:
        ShapeError: sizes differ. InputError: wrong dtype.
    """
    check_shape(left_bgr, ("H", "W", 3), "left_bgr")
    shape = left_bgr.shape[:2]
    check_shape(disparity.disparity_px, shape, "disparity")
    if left_bgr.dtype != np.uint8:
        raise InputError(f"left_bgr: expected dtype uint8, got {left_bgr.dtype}")
    data = view_data_mask(left_bgr) if data_mask is None else np.asarray(data_mask, bool)
    check_shape(data, shape, "data_mask")
    difference = None
    if background_bgr is not None:
        check_shape(background_bgr, left_bgr.shape, "background_bgr")
        if background_bgr.dtype != np.uint8:
            raise InputError(f"background_bgr: expected dtype uint8, got {background_bgr.dtype}")
        difference = _difference(left_bgr, background_bgr, config.smooth_px)

    measured = disparity.valid & data
    surface = fit_background_surface(disparity.disparity_px, measured, order=config.background_order,
                                     inlier_px=config.inlier_px, seed=config.seed)
    labels = np.where(data, BACKGROUND, NO_DATA).astype(np.int32)
    if surface is None:
        return Segmentation(labels, 0, None, np.full(shape, np.nan, np.float32))

    background_px = surface.evaluate(shape)
    filled = _fill_holes(disparity.disparity_px, measured, background_px)
    residual = np.where(data, filled - background_px, np.nan).astype(np.float32)
    near = np.nan_to_num(residual, nan=0.0)

    edges = _depth_edges(disparity.disparity_px, measured, config.edge_px)
    neighbours = row_neighbours(measured)  # the occlusion band's and the hole bridges' row runs
    if difference is None:
        # A filled hole never seeds an object: between two objects it takes the farther one's disparity
        # though it may be background. Nor does it seed background next to an object: an object's own
        # left limb, which the right view cannot see, is a hole that takes the wall's disparity.
        sure_fg = measured & (near >= config.foreground_px)
        beside = cv2.dilate(sure_fg.astype(np.uint8), _disk(config.hole_margin_px)).astype(bool)
        sure_bg = data & (near <= config.background_px) & (measured | ~beside)
        if config.occlusion_band:
            sure_bg |= data & _occlusion_band(disparity.disparity_px, measured, near, config, neighbours)
    else:
        # the empty rig shows where something new stands, even where matching failed; a measured
        # disparity on the background surface still vetoes it (and vice versa)
        sure_fg = data & (difference >= config.difference_foreground) & ~(measured & (near <= config.background_px))
        sure_bg = data & (difference < config.difference_background) & ~(measured & (near >= config.foreground_px))
    sure_fg &= ~edges
    # sure foreground joined across short runs of holes on one surface: which components form one object
    joined = None
    if config.bridge_holes_px > 0:
        bridges = _hole_bridges(disparity.disparity_px, measured, sure_fg, near, data, config, neighbours)
        joined = _erode(sure_fg | bridges, config.foreground_erode_px) if bridges.any() else None
    sure_fg = _erode(sure_fg, config.foreground_erode_px)
    sure_bg = _erode(sure_bg, config.background_erode_px) | ~data

    count, components, stats, _ = cv2.connectedComponentsWithStats(sure_fg.astype(np.uint8), connectivity=8)
    # a component must hold enough evidence: measured disparity (hole filling alone never makes an
    # object) or, with an empty-rig frame, the colour difference it was found by
    evidence = measured if difference is None else data
    support = np.bincount(components[evidence], minlength=count)
    keep = support >= config.min_object_px
    keep[0] = False
    kept = np.flatnonzero(keep)
    group = kept  # the object of each kept component: itself, or the joined component it lies in
    if joined is not None:
        _, joined_components = cv2.connectedComponents(joined.astype(np.uint8), connectivity=8)
        owner = np.zeros(count, np.int32)
        owner[components.ravel()] = joined_components.ravel()  # sure_fg lies in joined: one value per component
        group = owner[kept]
    _, first, which = np.unique(group, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))  # objects numbered in the order of their first component
    new_id = np.zeros(count, np.int32)
    new_id[kept] = _WS_FIRST_OBJECT + rank[which]
    markers = np.where(sure_bg, _WS_BACKGROUND, _WS_UNKNOWN).astype(np.int32)
    markers = np.where(new_id[components] > 0, new_id[components], markers).astype(np.int32)
    n_objects = int(first.size)
    if n_objects == 0:
        surface = refit_background_surface(surface, disparity.disparity_px, measured, order=config.refit_order,
                                           inlier_px=config.inlier_px)
        return Segmentation(labels, 0, surface, residual)

    flood = left_bgr if difference is None else cv2.cvtColor(np.clip(difference, 0, 255).astype(np.uint8),
                                                             cv2.COLOR_GRAY2BGR)
    if config.smooth_px > 0 and difference is None:
        flood = cv2.GaussianBlur(flood, (0, 0), config.smooth_px)
    cv2.watershed(np.ascontiguousarray(flood), markers)
    # watershed lines (-1, also the whole image border) run on an object's outermost pixels, about half
    # of which are object in truth: each goes to the side whose colour it is nearer (on 20 random scenes:
    # mean IoU 0.965 so, 0.952 giving them all to the background, 0.949 all to the object, before the
    # occlusion band)
    lines = markers == -1
    far = np.float32(1 << 20)  # above any label: a line pixel never takes another line's value
    grown = cv2.erode(np.where(lines, far, markers).astype(np.float32), _disk(1))
    grown = np.where(grown >= far, _WS_BACKGROUND, grown).astype(np.int32)
    markers = np.where(lines, _lines_by_colour(left_bgr, markers, lines, grown), markers)
    labels = np.where(markers >= _WS_FIRST_OBJECT, markers - (_WS_FIRST_OBJECT - 1), BACKGROUND)
    labels = np.where(data, labels, NO_DATA).astype(np.int32)
    if difference is None and config.grabcut_iterations > 0:
        watershed_labels = labels
        invariant = shading_invariant(left_bgr)
        chromaticity = _chromaticity(invariant) if config.grabcut_core_chromaticity else None
        labels = _refine_by_colour(left_bgr, watershed_labels, measured, near, config, chromaticity=chromaticity)
        if config.shading_invariant_holes:  # see WatershedConfig: a face in shadow, only the left view sees
            shaded = _refine_by_colour(invariant, watershed_labels, measured, near, config, holes_probable=True,
                                       chromaticity=chromaticity)
            # it gives back holes, and the measured pixels of the object's own watershed label that the first
            # cut, free to judge a thin part by its colours (grabcut_core_open_px), left to the wall, and
            # (shading_invariant_in_front_px) those standing in front of the background
            taken = (labels == BACKGROUND) & (shaded > 0)
            given = taken & (~measured | (watershed_labels == shaded))
            if config.shading_invariant_in_front_px > 0:
                given |= _pieces_of_at_least(taken & ~given & (near >= config.foreground_px),
                                             config.shading_invariant_in_front_px)
            labels = np.where(given, shaded, labels).astype(np.int32)
    surface = refit_background_surface(surface, disparity.disparity_px, measured & (labels == BACKGROUND),
                                       order=config.refit_order, inlier_px=config.inlier_px)
    return Segmentation(labels, n_objects, surface, residual)
