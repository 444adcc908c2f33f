"""One raw frame to a reconstruction: rectify -> match [-> upside-down and left-right checks for the objects]
[-> hole fill -> refine] -> segment -> depth -> point cloud -> measurements.

The refinement is optional and injected: any callable ``(left, right, measured, filled) -> (h, w) float32 px``,
e.g. :class:`mirrorstereo.runtime.bundle.Refiner` (onnxruntime, no torch).

This is the library half of ``mirrorstereo reconstruct``: the command parses its arguments, calls
:func:`reconstruct_frame` and writes what comes back.

Example:
    >>> import warnings
    >>> import numpy as np
    >>> from mirrorstereo.match import MatcherConfig
    >>> from mirrorstereo.rig.calibration import ViewCalibration
    >>> P = np.array([[500.0, 0, 40, 0], [0, 500.0, 30, 0], [0, 0, 1, 0]])  # an ideal 80 x 60 px pair
    >>> P_right = P.copy(); P_right[0, 3] = -500.0 * 80
    >>> view = lambda m, P: ViewCalibration(m, np.eye(3), np.zeros(5), np.eye(3), P)
    >>> calib = RigCalibration((80, 60), (80, 60), view(1, P), view(0, P_right), np.eye(3),
    ...                        np.array([-80.0, 0, 0]), np.eye(4))
    >>> as_rectified = lambda frame: (frame, frame)  # a stand-in rectifier
    >>> black = np.zeros((60, 80, 3), np.uint8)
    >>> with warnings.catch_warnings(record=True):  # an all-black frame: a warning, not an error
    ...     result = reconstruct_frame(black, calib, MatcherConfig("sgm", 16), as_rectified)
    >>> len(result.cloud), result.objects, result.warnings[0][:19]
    (0, (), 'no valid disparity:')
"""

from __future__ import annotations

import functools
import time
import types
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from mirrorstereo.check import InputError, check_shape
from mirrorstereo.match import (Disparity, MatcherConfig, check_left_right, check_upside_down, correct_pixel_locking,
                                fill_holes, match)
from mirrorstereo.match.texture import textured, view_data, window_inside
from mirrorstereo.recon.cloud import DepthModel, PointCloud, depth_from_disparity, point_cloud, points_from_depth
from mirrorstereo.recon.measure import (MeasureConfig, ObjectMeasurement, area_points, measure_objects,
                                        planar_wall_depth)
from mirrorstereo.recon.traced import check_fit
from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.segment import WatershedConfig, segment_objects, segmentation_for

Rectifier = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
# (left_bgr, right_bgr, measured, filled) -> (h, w) float32 refined disparity, px (matched convention)
Refine = Callable[[np.ndarray, np.ndarray, Disparity, Disparity], np.ndarray]
# The objects' left-right check with a one-pass matcher (reconstruct_frame's object_check_px): the bundles'
# edge SGM lets through what SGBM's own check misses, wall it fattens an object into beside its left edge
# and part of the band the object hides from the right view, which the labels took and measured at the
# object's depth. `objects-check --depth-model traced --bundle mirrorstereo/models/default`, without ->
# with: volumes within 5 % on seeds 0-9 29 -> 30 of 30 (seed 5's box +5.1 %), 100-129 89 -> 88 of 90,
# 200-299 287 -> 297 of 300; distance worst 1.3 / 1.9 / 2.1 % -> 0.6 / 1.2 / 0.9 %; areas 18 -> 19,
# 46 -> 50, 161 -> 153. The same tolerance as a two-pass MatcherConfig's default.
OBJECT_CHECK_PX = 1.0
# The objects' upside-down check with an SGM whose paths all come from above (every mode but hh;
# reconstruct_frame's object_flip_px, match.check_upside_down): SGBM drags the wall above an object into its
# top rows, so its labels came out short there and its rim's depth mixed with the wall's. Same command as
# above, without -> with: areas within 5 % 24 -> 24/30, 58 -> 57/90, 215 -> 228/300; mean IoU 0.975 -> 0.976,
# 0.974 -> 0.975, 0.973 -> 0.974; volumes 30/30, 88 -> 89/90, 297 -> 296/300.
OBJECT_FLIP_PX = 1.0


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """Everything :func:`reconstruct_frame` computed for one frame; (h, w) is the rectified size.

    Attributes:
        left_bgr, right_bgr: (h, w, 3) uint8 BGR rectified views.
        disparity: the left disparity the depth comes from (matched convention: true = matched + offset):
            the refined one, dense over the view's data, when ``refined``, else the matcher's.
        labels: (h, w) int32: -1 no data, 0 background, 1..N objects.
        depth_mm: (h, w) float32 Z in the rectified left camera frame, mm; NaN where no valid disparity.
        background_depth_mm: (h, w) float32 depth of the fitted background, mm (with objects, the plane in 3D
            where the wall is one, :func:`~mirrorstereo.recon.planar_wall_depth`; else the segmentation's
            surface in disparity), or None where none could be fitted.
        cloud: every point with a depth, coloured from the left view, with its label.
        objects: one measurement per object, in label order, from the matcher's measured pixels
            (``object_depth_mm``; also when refined: the network's values in an object's holes are no
            measurement of it); areas on their surface (``measure.surface``).
        depth_model: ``pinhole``, ``mirror`` or ``traced``.
        timings_s: seconds per stage (rectify, match, [flip, check, fill, refine,] segment, depth, measure),
            read-only.
        warnings: messages about the result (also issued through :func:`warnings.warn`).
        refined: whether the learned refinement was applied.
        measured: the matcher's own disparity (before hole filling and refinement).
        object_depth_mm: (h, w) float32 depth the objects were measured on, mm, NaN where none: the
            matcher's measured pixels (with a one-pass matcher those that pass the objects' left-right
            check, ``object_check_px``), pixel-locking corrected (``measure.pixel_locking``); ``depth_mm``
            itself when neither refined, checked nor corrected; None without ``objects``. The watershed
            segments on the same pixels before the correction.
        segmented: the disparity the watershed segmented (those pixels, before the correction); None
            without ``objects``.
    """

    left_bgr: np.ndarray
    right_bgr: np.ndarray
    disparity: Disparity
    labels: np.ndarray
    depth_mm: np.ndarray
    background_depth_mm: np.ndarray | None
    cloud: PointCloud
    objects: tuple[ObjectMeasurement, ...]
    depth_model: DepthModel
    timings_s: Mapping[str, float]
    warnings: tuple[str, ...] = ()
    refined: bool = False
    measured: Disparity | None = None
    object_depth_mm: np.ndarray | None = None
    segmented: Disparity | None = None


@functools.lru_cache(maxsize=2)
def _default_rectifier(calib: RigCalibration):
    # the maps come from the torch model (evaluated once per calibration); imported here so that
    # recon itself needs no torch when a rectifier is given
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.runtime.remap import RemapRectifier

    return RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)


def _check_frame(frame_bgr: np.ndarray, calib: RigCalibration, name: str) -> None:
    if not isinstance(frame_bgr, np.ndarray):
        raise InputError(f"{name}: expected a numpy array, got {type(frame_bgr).__name__}")
    w, h = calib.frame_size
    check_shape(frame_bgr, (h, w, 3), f"{name} (the calibration's frame size)")
    if frame_bgr.dtype != np.uint8:
        raise InputError(f"{name}: expected dtype uint8, got {frame_bgr.dtype}")


def reconstruct_frame(frame_bgr: np.ndarray, calib: RigCalibration, matcher: MatcherConfig,
                      rectifier: Rectifier | None = None, rig: RigSpec | None = None, *,
                      depth_model: DepthModel = "pinhole", segmentation: WatershedConfig | None = None,
                      measure: MeasureConfig = MeasureConfig(),
                      background_frame_bgr: np.ndarray | None = None, refine: Refine | None = None,
                      fill: str = "scanline", objects: bool = True,
                      object_check_px: float | None = OBJECT_CHECK_PX,
                      object_flip_px: float | None = OBJECT_FLIP_PX) -> Reconstruction:
    """Reconstruct one raw frame of the rig.

    Args:
        frame_bgr: (H, W, 3) uint8 BGR raw camera frame, (W, H) = ``calib.frame_size``.
        calib: the rig's calibration.
        matcher: matcher settings (``max_disparity_px``: e.g. :func:`~mirrorstereo.recon.max_disparity_px`).
        rectifier: callable raw frame -> (left, right) rectified uint8 views, e.g. a
            :class:`~mirrorstereo.runtime.remap.RemapRectifier` (its ``valid_masks`` then bound the views'
            data); None builds one from ``calib`` (needs torch, once per calibration).
        rig: the physical rig; needed by ``depth_model="mirror"``.
        depth_model: ``pinhole`` (calibrated, the default), ``mirror`` (the paper's formula) or ``traced``
            (the rig fit's own rays, ``calib.traced``: right away from the calibration boards' depths).
        segmentation: watershed settings.
        measure: measurement settings.
        background_frame_bgr: optional raw frame of the empty rig (same size), which helps segmentation.
        refine: optional learned refinement (see :data:`Refine`); None keeps the classical disparity.
        fill: hole filling before ``refine`` (``scanline``, ``wls``, ``none``: the one the model was trained
            with); unused without ``refine``.
        objects: False: stop at the dense disparity and the point cloud (no segmentation, no
            measurements; ``labels`` is 0 wherever the view has data): the edge runtime's fast path.
        object_check_px: with a one-pass matcher (:attr:`~mirrorstereo.match.MatcherConfig.one_pass`, the
            bundles' edge SGM), the objects are segmented and measured on the pixels that also pass a
            right-reference left-right check within this many px
            (:func:`~mirrorstereo.match.check_left_right`, one more run of the matcher; the stage
            ``check``); the refinement and the dense depth keep the matcher's own output. None: the
            matcher's pixels as they are. Unused without ``objects`` or with a two-pass matcher.
        object_flip_px: with SGM in a mode whose paths all come from above (all but ``hh``), the objects are
            segmented and measured on the pixels where the matcher on both views turned upside down agrees
            within this many px, at the mean of the two (:func:`~mirrorstereo.match.check_upside_down`, one
            more run of the matcher, before the left-right check; the stage ``flip``); the refinement and the
            dense depth keep the matcher's own output. None: no such check. Unused without ``objects``.

    Returns:
        :class:`Reconstruction`. A frame without any valid disparity (all black, textureless) gives an
        empty cloud, no objects and a warning, not an error.

    Raises:
        ShapeError: the frame's size differs from the calibration's. InputError: not uint8.
        ConfigError: ``mirror`` without a convex rig, ``traced`` without a rig fit.
    """
    _check_frame(frame_bgr, calib, "frame_bgr")
    if depth_model == "traced":
        check_fit(calib)  # before any work, not after the matching
    if background_frame_bgr is not None:
        _check_frame(background_frame_bgr, calib, "background_frame_bgr")
    timings: dict[str, float] = {}
    messages: list[str] = []
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[stage] = now - clock
        clock = now

    rectifier = _default_rectifier(calib) if rectifier is None else rectifier
    left, right = rectifier(frame_bgr)
    background_left = None if background_frame_bgr is None else rectifier(background_frame_bgr)[0]
    data = view_data(left)
    if hasattr(rectifier, "valid_masks"):
        data &= rectifier.valid_masks()[0]
    # a matching window that reaches past the view's data edge sees the edge as texture: keep only pixels
    # whose whole window lies inside the data (tests/robustness/test_edge_cases.py)
    data = window_inside(data, matcher.window_size_px)
    lap("rectify")

    measured = match(left, right, matcher)
    lap("match")
    # a flat window (saturated or textureless) matches every disparity equally well; SGM's paths still give
    # it one, so it is no measurement
    flat = ~textured(left, matcher.window_size_px)
    disparity = Disparity(measured.disparity_px, measured.valid & ~flat)
    # the watershed's markers come from measured disparities: it was built and measured (IoU 0.95) on the
    # matcher's holes-and-all output, and a dense refined map blurs its "unknown" band (on the default scene
    # it split 3 objects into 7); the refined disparity gives the depth and the cloud, the measurements stay
    # on the measured pixels (below)
    classical = disparity
    object_matcher = matcher
    object_measured = measured
    if objects and object_flip_px is not None and matcher.name == "sgm" and matcher.sgm.mode != "hh":
        object_measured = check_upside_down(left, right, measured, matcher, object_flip_px)
        classical = Disparity(object_measured.disparity_px, object_measured.valid & ~flat)
        lap("flip")
    if objects and matcher.one_pass and object_check_px is not None:
        checked = check_left_right(left, right, object_measured, matcher, object_check_px)
        classical = Disparity(checked.disparity_px, checked.valid & ~flat)
        object_matcher = replace(matcher, lr_tolerance_px=object_check_px)
        lap("check")
    if refine is not None:
        filled = fill_holes(measured, left, fill)
        lap("fill")
        refined_px = np.asarray(refine(left, right, measured, filled), dtype=np.float32)
        check_shape(refined_px, measured.shape, "refined disparity")
        # dense wherever the view has data (outside it the network saw only zeros) and the value lies in the
        # matcher's search range (a network's extrapolation beyond it is no measurement)
        in_range = (np.isfinite(refined_px) & (refined_px >= matcher.min_disparity_px)
                    & (refined_px <= matcher.max_disparity_px))
        disparity = Disparity(np.where(in_range, refined_px, 0.0).astype(np.float32), in_range & data)
        lap("refine")

    if objects:
        if segmentation is None:
            segmentation = segmentation_for(object_matcher)
        segmented = classical
        seg = segment_objects(left, segmented, segmentation, data_mask=data, background_bgr=background_left)
        labels, background = seg.labels, seg.background
        lap("segment")
    else:
        labels, background, segmented = np.where(data, 0, -1).astype(np.int32), None, None

    valid = disparity.valid & data
    depth = depth_from_disparity(disparity.disparity_px, valid, calib, depth_model, rig)
    background_depth = None
    if background is not None:
        surface = background.evaluate(depth.shape)
        background_depth = depth_from_disparity(surface, np.ones(depth.shape, bool), calib, depth_model, rig)
    points = points_from_depth(depth, calib, depth_model)
    cloud = point_cloud(points, left, labels)
    lap("depth")

    measurements: tuple = ()
    if objects:
        P = calib.left.P_rect
        # objects are measured on the matcher's own pixels, refined or not: at an object's rim the network's
        # hole values often take the wall behind it, which pulls the centroid back (rendered scenes, seeds
        # 0-9, the default bundle: distance error median 1.9 %, worst 7.4 %, against 0.5 % and 2.6 % from
        # the measured pixels); the refined map gives the dense depth and the cloud
        if measure.pixel_locking:  # after the watershed: its markers were tuned on the matcher's own values
            classical = correct_pixel_locking(classical)
        object_depth = depth
        if classical is not disparity:  # refined, checked both ways, or pixel-locking corrected
            object_depth = depth_from_disparity(classical.disparity_px, classical.valid & data, calib, depth_model,
                                                rig)
        object_points = points if object_depth is depth else points_from_depth(object_depth, calib, depth_model)
        if background_depth is not None:  # a flat wall is a plane in 3D, not the surface in disparity
            wall = planar_wall_depth(object_depth, labels == 0, calib, depth_model, measure.wall_plane_band,
                                     measure.wall_plane_share, start_mm=background_depth, points_mm=object_points)
            background_depth = background_depth if wall is None else wall
        measurements = measure_objects(object_points, labels, (P[0, 0], P[1, 1]), background_depth, measure,
                                       area_points(object_depth, labels, calib, measure, depth_model))
        lap("measure")
    else:
        object_depth = None

    if not np.any(valid):
        messages.append("no valid disparity: an all-black or textureless frame, or a disparity range that "
                        "misses the scene; the point cloud is empty")
    elif len(cloud) == 0:
        messages.append("no pixel has a positive true disparity: the point cloud is empty")
    for message in messages:
        warnings.warn(message, RuntimeWarning, stacklevel=2)
    return Reconstruction(left, right, disparity, labels, depth, background_depth, cloud, measurements,
                          depth_model, types.MappingProxyType(timings), tuple(messages), refine is not None,
                          measured, object_depth, segmented)
