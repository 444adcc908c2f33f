"""Per-object measurements on rendered random scenes against the simulator's truth, and their error budget.

Each seeded scene (:func:`~mirrorstereo.sim.random_scene.random_object_scene`: a sphere, a box and a
cylinder 300-800 mm from the mirrors before a textured wall) is rendered through the rig, reconstructed
with the calibration from the calibrate stage, and each object's distance, area and volume is compared
with the same measurement on the truth: the scene ray-traced along the rig's own ray of each rectified left
pixel, what the pixel shows (:func:`~mirrorstereo.sim.truth.rig_rectified_truth`), the volume closed against
the true wall.

**The error budget** replaces one measured input of :func:`~mirrorstereo.recon.measure_objects` by its
truth at a time, so a row says how much of an object's error that input carries:

* ``measured``: the reconstruction as it is (its points placed by its depth model,
  :func:`~mirrorstereo.recon.points_from_depth`: with ``traced`` on the traced rays);
* ``true_depth``: the true depth on the pixels the matcher measured (its holes and labels kept), its points
  placed as the estimate's (by its depth model);
* ``true_labels``: the simulator's object ids instead of the watershed's labels;
* ``true_wall``: the true wall behind the objects instead of the fitted background surface (volume);
* ``all_true``: all of them and no holes, the true depth carried to points by the estimate's depth model
  (``points_from_depth``), its area on those points (not on :func:`~mirrorstereo.recon.object_surface`):
  every error is ~0 unless the model's rays and the rig's disagree (a check of the harness; on seeds 200-299
  the calibrated pinhole's rays put the areas 0.4 % off, median, the traced model's 0.1 %).

Every other row triangulates its area as the pipeline does (``MeasureConfig.surface``), on its own depth
and labels.

**The area by slope** splits the ``true_labels`` row's area error by the slope of the true surface under
each 2x2 pixel block (the angle between its normal and its line of sight, :data:`SLOPE_BINS_DEG`, and the
blocks the truth counts as depth jumps, ``cut``): how much of the true area each band holds, and how much
the estimate's blocks there (measured or made up) add to the object's error. The bands' errors sum to
the ``true_labels`` area error, so errors of opposite sign cancel: :func:`band_what_if` counts the
objects that would be within 5 % with one band exact, and with that band the only error. On seeds 0-9
and 100-129 (traced, two-pass SGM, the area on the measured points before :mod:`mirrorstereo.recon.surface`)
the 70-90 degree band alone would put every sphere outside 5 %
(0 of 40, all objects 37 of 120), while made exact it leaves 27 of 120 inside, fewer than the 68 with
every band in error: the faces' excess and the steep rims' deficit cancel.

**Offline area experiments**: ``objects-check --arrays DIR`` (``scene_object_errors(arrays=DIR)``) saves each
scene's estimate and truth as ``seed<N>.npz`` (:data:`ARRAY_FIELDS`, about 2 MB a scene; with the traced
model the left view's rays once per folder, :data:`RAYS_FILE`, about 8 MB), and
:func:`replay_areas` measures every saved object's area again with another surface
(:func:`~mirrorstereo.recon.object_surface` settings, or any function of the depth and labels), or on the
labels of other watershed settings, without rendering or matching again: a surface variant over 300 objects
in about 45 s, a segmentation variant in about a minute, against two to six minutes for the check itself
(machines differ).

``mirrorstereo objects-check --seeds 100-129`` prints the tables; the regression test of
``tests/recon/test_measure.py`` runs the same code on seeds 0 and 1.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from mirrorstereo.check import InputError, check_shape
from mirrorstereo.io import read_npz, write_image, write_npz
from mirrorstereo.match import Disparity, MatcherConfig, SgmConfig
from mirrorstereo.recon import (MeasureConfig, faces_surface, max_disparity_px, measure_objects, object_surface,
                               points_from_depth, points_from_pinhole, reconstruct_frame, triangle_areas)
from mirrorstereo.recon.cloud import pinhole_rays
from mirrorstereo.recon.measure import area_points, block_areas
from mirrorstereo.recon.traced import left_rays, points_on_rays
from mirrorstereo.rectify import rectification_maps
from mirrorstereo.rig.calibration import RigCalibration
from mirrorstereo.rig.spec import RigSpec
from mirrorstereo.runtime.remap import RemapRectifier
from mirrorstereo.segment import WatershedConfig, match_objects, segment_objects
from mirrorstereo.sim.random_scene import random_object_scene
from mirrorstereo.sim.render import RenderOptions, render
from mirrorstereo.sim.scene import SceneSpec
from mirrorstereo.sim.truth import rig_pixel_rays, rig_rectified_truth

KINDS = ("sphere", "box", "cylinder")
QUANTITIES = ("distance", "area", "volume")
VARIANTS = ("measured", "true_depth", "true_labels", "true_wall", "all_true")
SLOPE_BINS_DEG = (0.0, 40.0, 60.0, 70.0, 90.0)  # bands of the true surface's slope; then "cut"
TRUTH_CUTS_DEG = tuple(float(c) for c in range(75, 86))  # the true area measured again with these cuts, deg
JUMP_EDGES = (0.02, 0.05)  # bands of its largest jump between them that the conditioning table counts in
# what objects-check --arrays saves of each scene: the estimate's object depth, labels, rectified left view
# and fitted background; the truth's depth, object ids (-1 without data) and wall; the rectified view's
# (fx, fy, cx, cy) in px and the cut the truth was measured with; per true object found or not, in the
# scene's order, its id, the label assigned to it (0: not found), its kind and its true area; then the
# disparity (px) and its valid mask the watershed segmented, which replay_areas needs only to segment again;
# the depth model, and with ``traced`` the digest of the left view's rays saved once in the folder (RAYS_FILE),
# which place the estimate's points (older arrays have neither: pinhole)
SEGMENTATION_FIELDS = ("segmented_disparity_px", "segmented_valid")
RAYS_FILE = "left_rays.npz"
ARRAY_FIELDS = ("object_depth_mm", "labels", "left_bgr", "background_depth_mm", "true_depth_mm", "true_ids",
                "wall_depth_mm", "intrinsics_px", "max_slope_deg", "truth_ids", "assignment", "kinds",
                "true_area_mm2") + SEGMENTATION_FIELDS


def slope_bands() -> tuple[str, ...]:
    """Names of the area-by-slope bands: ``0-40`` ... ``70-90`` (degrees), then ``cut``."""
    edges = SLOPE_BINS_DEG
    return tuple(f"{a:.0f}-{b:.0f}" for a, b in zip(edges[:-1], edges[1:])) + ("cut",)


@dataclass(frozen=True, eq=False)
class ObjectErrors:
    """One true object of a rendered scene: relative errors (estimate / truth - 1).

    Attributes:
        seed: the scene's seed.
        kind: ``sphere``, ``box`` or ``cylinder``.
        distance_mm: true centroid distance, mm.
        depth: per depth model (``pinhole``, ``mirror``, ``traced``): median |Z / Z_true - 1| over the object's pixels
            with both depths.
        errors: per depth model: {quantity: error} for ``distance``, ``area``, ``volume``.
        budget: per variant of :data:`VARIANTS`: {quantity: error}, on the first depth model.
        iou: intersection over union of the watershed's label it was matched with and its true pixels.
        area_by_slope: per band of :func:`slope_bands`: {``share``: the band's part of the true area,
            ``error``: what the estimate's blocks there add to the ``true_labels`` area error}, fractions.
        area_truth_jump: how far the true area itself jumps when its depth-jump cut moves by a degree
            (:func:`area_truth_jump`), a fraction of the true area; NaN where not measured.
    """

    seed: int
    kind: str
    distance_mm: float
    depth: dict[str, float]
    errors: dict[str, dict[str, float]]
    budget: dict[str, dict[str, float]]
    iou: float
    area_by_slope: dict[str, dict[str, float]]
    area_truth_jump: float = math.nan


def objects_matcher(calib: RigCalibration, name: str = "sgm", sgm: SgmConfig = SgmConfig()) -> MatcherConfig:
    """The matcher the object figures are measured with: ``name`` over the range down to
    :data:`~mirrorstereo.recon.NEAR_MM`."""
    return MatcherConfig(name, max_disparity_px=max_disparity_px(calib), sgm=sgm)


def block_slope_deg(points_mm: np.ndarray) -> np.ndarray:
    """(H - 1, W - 1) float64 angle between each 2x2 block's surface normal (its two triangles' summed) and
    its line of sight, degrees (0: facing the camera; a block's area grows as 1 / cos of it); NaN where a
    corner has no point."""
    p = np.asarray(points_mm, np.float64)
    p00, p01, p10, p11 = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
    normal = np.cross(p10 - p00, p11 - p00) + np.cross(p11 - p00, p01 - p00)
    sight = p00 + p01 + p10 + p11
    with np.errstate(invalid="ignore", divide="ignore"):
        cosine = np.abs(np.sum(normal * sight, -1)) / (np.linalg.norm(normal, axis=-1) * np.linalg.norm(sight, axis=-1))
    return np.degrees(np.arccos(np.clip(cosine, 0.0, 1.0)))


def area_truth_jump(points_mm: np.ndarray, ids: np.ndarray, focal: tuple[float, float],
                    measure: MeasureConfig = MeasureConfig(), cuts_deg: tuple[float, ...] = TRUTH_CUTS_DEG
                    ) -> dict[int, float]:
    """How ill-posed each true object's area is: the largest change of its true area between neighbouring
    depth-jump cuts ``cuts_deg``, over its area at ``measure.max_slope_deg``.

    The truth's area drops every 2x2 block steeper than ``max_slope_deg`` as a depth jump. On a curved
    surface the blocks' slopes are spread, and moving the cut by a degree changes the area smoothly (spheres
    on the default rig: median 1.8 % per degree, none 5 %); a flat face has one slope for all its blocks, and a
    face near the cut counts several times its footprint on one side of it (4.8 at 78 degrees) and none on
    the other. Where an object's area jumps like that, an estimate of its depth cannot be expected to land
    within a few per cent of the truth: a slope error of a degree moves the face across the cut.

    Args:
        points_mm: (H, W, 3) true points, mm, NaN where none.
        ids: (H, W) int true object ids (0 background, negative none).
        focal: (fx, fy) of the view, px.
        measure: the measurement settings of the truth.
        cuts_deg: increasing cuts, degrees (each in (0, 90)); the default 75 to 85 in steps of 1.

    Returns:
        {id: jump, a fraction} for every id > 0 with an area at every cut.

    Example:
        >>> v, u = np.mgrid[0:40, 0:60].astype(np.float64)
        >>> f, z = 500.0, np.full((40, 60), 1000.0)       # a plate face-on, 20 px wide, 1000 mm away
        >>> z[:, 40:] = 1000 + np.tan(np.radians(78)) * 1000 / f * np.clip(u[:, 40:] - 40, 0, 4)
        >>> points = np.stack([(u - 30) * z / f, (v - 20) * z / f, z], axis=-1)
        >>> ids = np.zeros((40, 60), np.int32); ids[5:35, 20:44] = 1   # and beside it 4 px at 78 degrees
        >>> round(area_truth_jump(points, ids, (f, f))[1], 2)  # the steep face counts from a cut at 78 up
        0.42
        >>> ids[:, 40:] = 0; area_truth_jump(points, ids, (f, f))[1]
        0.0
    """
    labels = np.maximum(ids, 0)
    areas: dict[int, list[float]] = {}
    for cut in tuple(cuts_deg) + (measure.max_slope_deg,):
        for m in measure_objects(points_mm, labels, focal, None, replace(measure, max_slope_deg=float(cut))):
            areas.setdefault(m.label, []).append(m.area_mm2)
    out = {}
    for label, area in areas.items():
        area = np.asarray(area)
        if len(area) == len(cuts_deg) + 1 and np.all(np.isfinite(area)) and area[-1] > 0:
            out[label] = float(np.max(np.abs(np.diff(area[:-1]))) / area[-1]) if len(area) > 2 else 0.0
    return out


def _area_by_slope(true_points: np.ndarray, points: np.ndarray, labels: np.ndarray, focal: tuple[float, float],
                   measure: MeasureConfig, true_area_mm2: dict[int, float]) -> dict[int, dict[str, dict[str, float]]]:
    """{label: {band: {share, error}}}: the true and the estimated block areas on the same (true) labels,
    split by the true surface's slope (see the module docstring)."""
    truth, block = block_areas(true_points, labels, focal, measure)
    estimate, _ = block_areas(points, labels, focal, measure)
    slope = block_slope_deg(true_points)
    jump = ~np.isfinite(triangle_areas(true_points, focal, measure.max_slope_deg))
    band = np.searchsorted(np.asarray(SLOPE_BINS_DEG[1:-1]), np.nan_to_num(slope), side="right")
    band[jump] = len(SLOPE_BINS_DEG) - 1  # "cut"
    inside = np.isfinite(truth) & np.isfinite(estimate)
    names = slope_bands()
    n = int(block.max()) + 1
    key = block[inside] * len(names) + band[inside]
    true_sum = np.bincount(key, truth[inside], minlength=n * len(names)).reshape(n, len(names))
    est_sum = np.bincount(key, estimate[inside], minlength=n * len(names)).reshape(n, len(names))
    return {label: {name: {"share": float(true_sum[label, i] / total),
                           "error": float((est_sum[label, i] - true_sum[label, i]) / total)}
                    for i, name in enumerate(names)}
            for label, total in true_area_mm2.items() if 0 < label < n}


AREA_PICTURE_MAX = 4.0  # block area / footprint at the colour map's top: a block at 75 degrees


def _block_area_panel(area_mm2: np.ndarray, footprint_mm2: float) -> np.ndarray:
    """(H, W, 3) uint8 BGR: each 2x2 block's area over its footprint, viridis from 0 to AREA_PICTURE_MAX
    (drawn at the block's top-left pixel), red where the block counts no area (a depth jump), black outside."""
    padded = np.pad(np.asarray(area_mm2, np.float64), ((0, 1), (0, 1)), constant_values=np.nan)
    inside = np.isfinite(padded)
    level = np.clip(np.nan_to_num(padded) / footprint_mm2 / AREA_PICTURE_MAX * 255, 0, 255).astype(np.uint8)
    panel = cv2.applyColorMap(level, cv2.COLORMAP_VIRIDIS)
    panel[~inside] = 0
    panel[inside & (padded == 0)] = (0, 0, 255)
    return panel


def object_picture(left_bgr: np.ndarray, labels: np.ndarray, truth: np.ndarray, holes: np.ndarray,
                   margin_px: int = 20, zoom: int = 3,
                   block_areas_mm2: tuple[np.ndarray, np.ndarray, float] | None = None) -> np.ndarray:
    """(h, w, 3) uint8 BGR picture of one object's label against its truth: the rectified left view around
    both, darkened, with green where the label and the truth agree, red where the label took what is not
    the object, blue where it missed the object, and the matcher's holes tinted yellow; the plain view beside it.

    Args:
        left_bgr: (H, W, 3) uint8 rectified left view.
        labels, truth: (H, W) bool, the watershed's label of the object and the object's true pixels.
        holes: (H, W) bool, where the matcher has no disparity.
        margin_px: context around the two, px; zoom: nearest-neighbour enlargement.
        block_areas_mm2: optional (true, estimated, footprint): (H - 1, W - 1) float area of each of the
            object's 2x2 blocks in the truth and in the estimate, mm^2 (NaN outside it,
            :func:`~mirrorstereo.recon.block_areas`), and a pixel's footprint at the object, mm^2: two more
            panels, each block's area over the footprint (viridis, 0 to 4; red: a block that counts none).
    """
    rows, cols = np.nonzero(labels | truth)
    if rows.size == 0:
        return np.zeros((1, 1, 3), np.uint8)
    height, width = labels.shape
    box = (slice(max(rows.min() - margin_px, 0), min(rows.max() + margin_px + 1, height)),
           slice(max(cols.min() - margin_px, 0), min(cols.max() + margin_px + 1, width)))
    view = (left_bgr * 0.5).astype(np.uint8)
    view[labels & truth] = (0, 160, 0)
    view[labels & ~truth] = (0, 0, 255)
    view[truth & ~labels] = (255, 0, 0)
    view[holes] = (view[holes] * 0.6 + np.array([0, 200, 200]) * 0.4).astype(np.uint8)
    panels = [view[box], left_bgr[box]]
    if block_areas_mm2 is not None:
        true_mm2, estimate_mm2, footprint_mm2 = block_areas_mm2
        panels += [_block_area_panel(true_mm2, footprint_mm2)[box], _block_area_panel(estimate_mm2, footprint_mm2)[box]]
    return cv2.resize(np.hstack(panels), None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)


def _relative(estimate, truth) -> dict[str, float]:
    return {"distance": estimate.distance_mm / truth.distance_mm - 1, "area": estimate.area_mm2 / truth.area_mm2 - 1,
            "volume": estimate.volume_mm3 / truth.volume_mm3 - 1}


def true_objects(rig: RigSpec, scene, calib: RigCalibration, pose: tuple[np.ndarray, np.ndarray],
                 data_mask: np.ndarray, measure: MeasureConfig = MeasureConfig(),
                 left_maps: tuple[np.ndarray, np.ndarray] | None = None):
    """The truth of a scene in the rectified left view and the measurements of its objects.

    Args:
        rig, scene: the physical rig and the scene.
        calib, pose: the calibration and the left camera's pose in the world.
        data_mask: (h, w) bool, where the rectified view has data (outside it the ids are -1).
        measure: the measurement settings (those of the estimate).
        left_maps: the left view's rectification maps (raw-frame px, ``RemapRectifier.left``); None: those of
            ``calib`` (:func:`~mirrorstereo.rectify.rectification_maps`).

    Returns:
        (truth, ids, wall, objects): the :class:`~mirrorstereo.sim.truth.RectifiedTruth` traced along the rig's
        ray of each rectified pixel (:func:`~mirrorstereo.sim.truth.rig_rectified_truth`); (h, w) int32 object
        ids (-1 outside ``data_mask`` or where nothing is hit, 0 the background); (h, w) float32 depth of the
        background alone (the wall, the scene without its objects), mm; {id:
        :class:`~mirrorstereo.recon.ObjectMeasurement`} of every object, its volume closed against that wall.
    """
    if left_maps is None:
        left_maps = rectification_maps(calib)[0]
    rays = rig_pixel_rays(rig, left_maps)  # the scene and its wall alone along the same rays
    truth = rig_rectified_truth(rig, scene, calib, pose, left_maps, rays)
    check_shape(truth.depth_mm, data_mask.shape, "data_mask (the rectified view)")
    ids = np.where(data_mask, truth.object_id, -1).astype(np.int32)
    wall = rig_rectified_truth(rig, replace(scene, objects=tuple(o for o in scene.objects if o.background)),
                               calib, pose, left_maps, rays).depth_mm
    P = calib.left.P_rect
    objects = {m.label: m for m in measure_objects(truth.points_mm, np.maximum(ids, 0), (P[0, 0], P[1, 1]), wall,
                                                   measure)}
    return truth, ids, wall, objects


def scene_object_errors(seed: int | SceneSpec, rig: RigSpec, calib: RigCalibration, pose: tuple[np.ndarray, np.ndarray],
                        rectifier: RemapRectifier, matcher: MatcherConfig, *,
                        depth_models: tuple[str, ...] = ("pinhole",), measure: MeasureConfig = MeasureConfig(),
                        segmentation: WatershedConfig | None = None,
                        kinds: tuple[str, ...] = KINDS, pictures: str | os.PathLike | None = None,
                        within: float = 0.05, arrays: str | os.PathLike | None = None,
                        noise_sigma: float = 1.0) -> list[ObjectErrors]:
    """Render a scene, reconstruct it, and compare every true object that the watershed found.

    Args:
        seed: seeds the scene (:func:`~mirrorstereo.sim.random_scene.random_object_scene`, these ``kinds``),
            or the scene itself (its rows get seed -1).
        rig: the physical rig; calib, pose: its calibration and the left camera's pose in the world
            (:class:`~mirrorstereo.calib.simulated.SimulatedCalibration`); rectifier: its rectification.
        matcher: the matcher configuration.
        depth_models: ``pinhole``, ``mirror`` and/or ``traced``; the budget is computed on the first.
        measure: measurement settings, the same for the estimate and the truth.
        segmentation: watershed settings; None: the defaults for ``matcher``.
        pictures: a folder: each object whose area or volume (first depth model) is more than ``within``
            off gets ``seed<seed>-<kind>.png`` there (:func:`object_picture`).
        arrays: a folder: the scene's estimate (first depth model) and truth go to ``seed<seed>.npz`` there
            (:data:`ARRAY_FIELDS`), for :func:`replay_areas`.
        noise_sigma: the rendered frame's sensor noise, grey levels (:class:`~mirrorstereo.sim.render.RenderOptions`).

    Returns:
        One :class:`ObjectErrors` per true object, in the scene's object order.
    """
    if isinstance(seed, SceneSpec):
        scene, seed = seed, -1
    else:
        scene = random_object_scene(seed, rig, kinds=kinds)
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=noise_sigma))
    results = {model: reconstruct_frame(frame.image, calib, matcher, rectifier, rig, depth_model=model,
                                        segmentation=segmentation, measure=measure) for model in depth_models}
    first = results[depth_models[0]]
    truth, ids, wall, true = true_objects(rig, scene, calib, pose, first.labels >= 0, measure, rectifier.left)
    true_labels = np.maximum(ids, 0)
    P = calib.left.P_rect
    focal = (P[0, 0], P[1, 1])

    def by_label(points, labels, background, area):  # area: the points the pipeline triangulates it on
        return {m.label: m for m in measure_objects(points, labels, focal, background, measure,
                                                    points if area is None else area)}

    depth = first.object_depth_mm  # the objects' own depth (no refinement here; checked both ways)
    model = first.depth_model  # places the estimate's points (and the true depth of the budget's rows)
    points = points_from_depth(depth, calib, model)
    true_on_measured = np.where(np.isfinite(depth), truth.depth_mm, np.nan).astype(np.float32)
    # each surface once: the measured and true-wall rows share one, the slope table the true-labels row's
    surfaces = {"measured": area_points(depth, first.labels, calib, measure, model),
                "true_labels": area_points(depth, true_labels, calib, measure, model)}
    background = first.background_depth_mm
    variants = {  # (measurements, labelled by the truth's ids)
        "measured": (by_label(points, first.labels, background, surfaces["measured"]), False),
        "true_depth": (by_label(points_from_depth(true_on_measured, calib, model), first.labels, background,
                                area_points(true_on_measured, first.labels, calib, measure, model)), False),
        "true_labels": (by_label(points, true_labels, background, surfaces["true_labels"]), True),
        "true_wall": (by_label(points, first.labels, wall, surfaces["measured"]), False),
        # the true depth through the estimate's own path (points_from_depth; the area on the points
        # themselves, not on a surface): 0 unless the model's rays and the rig's disagree
        "all_true": (by_label(points_from_depth(truth.depth_mm, calib, model), true_labels, wall, None), True),
    }
    by_slope = _area_by_slope(truth.points_mm, points if surfaces["true_labels"] is None else surfaces["true_labels"],
                              true_labels, focal, measure, {tid: t.area_mm2 for tid, t in true.items()})
    jump = area_truth_jump(truth.points_mm, true_labels, focal, measure)
    score = match_objects(first.labels, ids)
    if arrays is not None:
        Path(arrays).mkdir(parents=True, exist_ok=True)
        saved = dict(
            object_depth_mm=first.object_depth_mm, labels=first.labels, left_bgr=first.left_bgr,
            background_depth_mm=first.background_depth_mm, true_depth_mm=truth.depth_mm, true_ids=ids,
            wall_depth_mm=wall, intrinsics_px=np.array([P[0, 0], P[1, 1], P[0, 2], P[1, 2]], np.float64),
            max_slope_deg=np.asarray(float(measure.max_slope_deg)), truth_ids=np.array(score.truth_ids, np.int64),
            assignment=np.array(score.assignment, np.int64),
            kinds=np.array([scene.objects[t].kind for t in score.truth_ids], str),
            true_area_mm2=np.array([true[t].area_mm2 for t in score.truth_ids], np.float64),
            segmented_disparity_px=first.segmented.disparity_px, segmented_valid=first.segmented.valid,
            depth_model=np.asarray(model), rays_sha256=np.asarray(_save_rays(Path(arrays), calib) if model == "traced"
                                                                    else ""))
        write_npz(Path(arrays) / f"seed{seed}.npz", saved, compressed=True)
    pictured_blocks = None
    out = []
    missed = dict.fromkeys(QUANTITIES, np.nan)  # an object the watershed did not find has no measurement
    for tid, pid, iou in zip(score.truth_ids, score.assignment, score.iou):
        t = true[tid]
        own = (ids == tid) & np.isfinite(truth.depth_mm)
        errors, depth_error = {}, {}
        for model, result in results.items():
            m = {o.label: o for o in result.objects}.get(pid)
            mask = own & np.isfinite(result.object_depth_mm)
            depth_error[model] = float(np.median(np.abs(result.object_depth_mm[mask] / truth.depth_mm[mask] - 1)))
            errors[model] = dict(missed) if m is None else _relative(m, t)
        budget = {name: _relative(found[tid], t) if truth_labelled else
                  (_relative(found[pid], t) if pid in found else dict(missed))
                  for name, (found, truth_labelled) in variants.items()}
        out.append(ObjectErrors(seed, scene.objects[tid].kind, t.distance_mm, depth_error, errors, budget,
                                float(iou), by_slope[tid], jump.get(tid, math.nan)))
        if pictures is not None and not all(abs(errors[depth_models[0]][q]) <= within for q in ("area", "volume")):
            holes = ~np.isfinite(first.object_depth_mm) & (first.labels >= 0)
            if pictured_blocks is None:  # the truth's blocks and the estimate's, as measured (on its surface)
                measured = points if surfaces["measured"] is None else surfaces["measured"]
                pictured_blocks = (block_areas(truth.points_mm, true_labels, focal, measure),
                                   block_areas(measured, first.labels, focal, measure))
            (true_area, true_block), (estimate_area, estimate_block) = pictured_blocks
            footprint = float(np.nanmedian(truth.depth_mm[own])) ** 2 / (focal[0] * focal[1])
            blocks = (np.where(true_block == tid, true_area, np.nan),
                      np.where((estimate_block == pid) & (pid > 0), estimate_area, np.nan), footprint)
            Path(pictures).mkdir(parents=True, exist_ok=True)
            write_image(Path(pictures) / f"seed{seed}-{out[-1].kind}.png",
                        object_picture(first.left_bgr, (first.labels == pid) & (pid > 0), ids == tid, holes,
                                       block_areas_mm2=blocks))
    return out


@dataclass(frozen=True)
class AreaReplay:
    """One saved object's area, measured again by :func:`replay_areas`.

    Attributes:
        seed: its scene's seed; kind: sphere, box or cylinder.
        true_area_mm2: the truth's area as saved, mm^2.
        area_mm2: the estimate's area on the replayed surface, mm^2 (NaN: the watershed did not find it).

    Example:
        >>> round(AreaReplay(0, "sphere", 1000.0, 1040.0).error, 6)
        0.04
    """

    seed: int
    kind: str
    true_area_mm2: float
    area_mm2: float

    @property
    def error(self) -> float:
        """The relative area error, estimate / truth - 1 (NaN: not found)."""
        return self.area_mm2 / self.true_area_mm2 - 1


SurfaceFunction = Callable[[np.ndarray, np.ndarray, tuple[float, float]], np.ndarray]


def _rays_digest(offset_mm: np.ndarray, slope: np.ndarray) -> str:
    return hashlib.sha256(offset_mm.tobytes() + slope.tobytes()).hexdigest()


_RAYS_WRITTEN: set[tuple[str, str]] = set()  # (folder, digest) this process has written or found, once each


def _save_rays(folder: Path, calib: RigCalibration) -> str:
    """Write the traced left rays of ``calib`` to ``folder``/RAYS_FILE unless the same are there; their digest."""
    offset, slope = left_rays(calib)
    digest = _rays_digest(offset, slope)
    path = folder / RAYS_FILE
    if (str(path), digest) in _RAYS_WRITTEN and path.exists():  # not read again for every scene of a run
        return digest
    try:
        found = path.exists() and str(read_npz(path)["sha256"]) == digest
    except (InputError, KeyError):
        found = False  # unreadable or not ours: written again
    if not found:
        write_npz(path, dict(offset_mm=offset, slope=slope, sha256=np.asarray(digest)), compressed=True)
    _RAYS_WRITTEN.add((str(path), digest))
    return digest


def _load_rays(path: Path, folder: Path, digest: str) -> tuple[np.ndarray, np.ndarray]:
    """The saved rays a traced scene's arrays (``path``) were placed with, checked against their digest."""
    rays = folder / RAYS_FILE
    try:
        data = read_npz(rays)
        offset, slope = data["offset_mm"], data["slope"]
    except (InputError, KeyError):
        raise InputError(f"{path}: saved with the traced model, but {rays} is missing or not readable") from None
    if _rays_digest(offset, slope) != digest:
        raise InputError(f"{path}: saved with other rays than {rays} holds (another calibration wrote into the "
                         f"same folder)")
    return offset, slope


def _load_arrays(path: Path, segment: bool = False) -> dict[str, np.ndarray]:
    data = read_npz(path)
    needed = ARRAY_FIELDS if segment else [name for name in ARRAY_FIELDS if name not in SEGMENTATION_FIELDS]
    missing = [name for name in needed if name not in data]
    if missing:
        raise InputError(f"{path}: not saved by objects-check --arrays (no {', '.join(missing)})")
    return data


def replay_areas(folder: str | os.PathLike, surface: SurfaceFunction | None = None,
                 measure: MeasureConfig = MeasureConfig(),
                 segmentation: WatershedConfig | None = None) -> list[AreaReplay]:
    """Measure the area of every object that ``objects-check --arrays`` saved again, on another surface, or
    on the labels of another segmentation.

    With the defaults the areas are the check's own (its ``measured`` row, first depth model), and so they are
    with ``segmentation`` the settings the check segmented with (for its matchers the defaults,
    :func:`~mirrorstereo.segment.segmentation_for`).

    Args:
        folder: holds the ``seed<N>.npz`` files of :func:`scene_object_errors` (``arrays``).
        surface: ``(depth_mm (H, W), labels (H, W), (fx, fy) px) -> (H, W) depth mm`` the area is triangulated
            on (e.g. :func:`~mirrorstereo.recon.object_surface` with other settings, through
            ``functools.partial``); None: ``measure.surface``'s (the measured points where that is None).
            The flat-faced objects then take their planes and the cylinders their cylinders (``measure.faces``,
            ``measure.cylinders``, as the check does).
        measure: the measurement settings; its ``max_slope_deg`` must be the one the truth was saved with.
        segmentation: None: the saved labels; watershed settings: the objects segmented again with them
            (:func:`~mirrorstereo.segment.segment_objects` on the saved view and the disparity the check
            segmented, ``segmented_*``), each true object's area then that of the label it matches best
            (:func:`~mirrorstereo.segment.match_objects`). About 0.25 s a scene more.

    Returns:
        One :class:`AreaReplay` per saved true object, by seed and then in each scene's object order.

    Raises:
        InputError: the folder holds no arrays, a file is not readable or not complete, the cut differs, or
            the rays a traced scene was placed with are missing or not the folder's.
    """
    paths = sorted(Path(folder).glob("seed*.npz"), key=lambda p: (len(p.stem), p.stem))
    if not paths:
        raise InputError(f"{folder}: no seed<N>.npz arrays there (mirrorstereo objects-check --arrays writes them)")
    out, rays = [], {}
    for path in paths:
        data = _load_arrays(path, segmentation is not None)
        if float(data["max_slope_deg"]) != measure.max_slope_deg:
            raise InputError(f"{path}: its truth was measured with the depth-jump cut at "
                             f"{float(data['max_slope_deg']):g} degrees, not {measure.max_slope_deg:g}")
        depth, labels, intrinsics = data["object_depth_mm"], data["labels"], tuple(data["intrinsics_px"])
        focal = (intrinsics[0], intrinsics[1])
        assignment = data["assignment"]
        if segmentation is not None:  # the view's data mask is where the saved labels are not NO_DATA
            labels = segment_objects(data["left_bgr"], Disparity(data["segmented_disparity_px"],
                                                                 data["segmented_valid"]),
                                     segmentation, data_mask=labels >= 0).labels
            score = match_objects(labels, data["true_ids"])
            best = dict(zip(score.truth_ids.tolist(), score.assignment.tolist()))
            assignment = [best.get(int(t), 0) for t in data["truth_ids"]]
        if surface is not None:
            surface_depth = surface(depth, labels, focal)
        else:  # as area_points: None triangulates on the measured points themselves
            surface_depth = None if measure.surface is None else object_surface(depth, labels, focal, measure.surface)
        digest = str(data["rays_sha256"]) if "rays_sha256" in data else ""
        if digest and digest not in rays:
            rays[digest] = _load_rays(path, Path(folder), digest)
        if surface_depth is not None and (measure.faces, measure.cylinders) != (None, None):  # as area_points
            pixel = rays[digest] if digest else pinhole_rays(tuple(map(float, intrinsics)), depth.shape)
            surface_depth = faces_surface(depth, surface_depth, labels, pixel, measure.faces, measure.cylinders)

        def placed(depth_mm: np.ndarray) -> np.ndarray:  # as points_from_depth with the saved depth model
            return points_on_rays(depth_mm, *rays[digest]) if digest else points_from_pinhole(depth_mm, intrinsics)

        area_points_mm = None if surface_depth is None else placed(surface_depth)
        found = {m.label: m.area_mm2 for m in measure_objects(placed(depth), labels, focal, None, measure,
                                                              area_points_mm)}
        seed = int(path.stem[len("seed"):])
        out += [AreaReplay(seed, str(kind), float(true), found.get(int(label), math.nan))
                for label, kind, true in zip(assignment, data["kinds"], data["true_area_mm2"])]
    return out


def summarise(rows: list[ObjectErrors], variant: str = "measured", within: float = 0.05) -> dict:
    """{quantity: {kind or ``all``: (median |error|, count within ``within``, count, worst |error|)}} of one
    budget variant; an object the watershed did not find counts as an infinite error."""
    out = {}
    for quantity in QUANTITIES:
        out[quantity] = {}
        for kind in ("all",) + KINDS:
            errors = np.abs([r.budget[variant][quantity] for r in rows if kind in ("all", r.kind)])
            errors = np.where(np.isnan(errors), np.inf, errors)
            if errors.size:
                out[quantity][kind] = (float(np.median(errors)), int(np.sum(errors <= within)), int(errors.size),
                                       float(errors.max()))
    return out


def budget_table(rows: list[ObjectErrors], within: float = 0.05) -> str:
    """Markdown: per budget variant and quantity, median |error| %, objects within ``within``, worst %."""
    lines = ["| inputs | quantity | all objects | sphere | box | cylinder |", "| --- | --- | --- | --- | --- | --- |"]
    for variant in VARIANTS:
        summary = summarise(rows, variant, within)
        for quantity in QUANTITIES:
            cells = []
            for kind in ("all",) + KINDS:
                if kind not in summary[quantity]:
                    cells.append("-")
                    continue
                median, inside, count, worst = summary[quantity][kind]
                cells.append(f"{100 * median:.1f} %, {inside}/{count}, "
                             + ("worst: one not found" if math.isinf(worst) else f"worst {100 * worst:.0f} %"))
            lines.append(f"| {variant} | {quantity} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


_BAND_HEADER = ("| true slope (deg) | all objects | sphere | box | cylinder |", "| --- | --- | --- | --- | --- |")


def slope_table(rows: list[ObjectErrors]) -> str:
    """Markdown: per band of the true surface's slope, the mean share of the true area and the error the
    estimate's blocks there add (median and mean |.|, % of the object's true area), per kind."""
    lines = list(_BAND_HEADER)
    for name in slope_bands():
        cells = []
        for kind in ("all",) + KINDS:
            own = [r.area_by_slope[name] for r in rows if kind in ("all", r.kind)]
            if not own:
                cells.append("-")
                continue
            share = 100 * np.mean([b["share"] for b in own])
            error = 100 * np.array([b["error"] for b in own])
            cells.append(f"{share:.0f} % of the area, {np.median(error):+.1f} % "
                         f"(mean abs {np.mean(np.abs(error)):.1f} %)")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def band_what_if(rows: list[ObjectErrors], within: float = 0.05) -> dict[str, dict[str, tuple[int, int, int]]]:
    """{band: {kind or ``all``: (exact, alone, count)}}: how many objects' ``true_labels`` areas would lie
    within ``within`` of the truth if that band's blocks were exact (the error less the band's), and if
    it were the only band with an error (the band's error alone). The bands' errors add up to the area
    error: where other bands cancel a band's error, few objects are inside with it made exact or alone."""
    out = {}
    for name in slope_bands():
        out[name] = {}
        for kind in ("all",) + KINDS:
            own = [r for r in rows if kind in ("all", r.kind)]
            if not own:
                continue
            band = np.array([r.area_by_slope[name]["error"] for r in own])
            total = np.array([r.budget["true_labels"]["area"] for r in own])
            out[name][kind] = (int(np.sum(np.abs(total - band) <= within)), int(np.sum(np.abs(band) <= within)),
                               len(own))
    return out


def band_what_if_table(rows: list[ObjectErrors], within: float = 0.05) -> str:
    """Markdown of :func:`band_what_if`: per band, objects within ``within`` with the band exact, and with
    it the only error, per kind."""
    counts = band_what_if(rows, within)
    lines = list(_BAND_HEADER)
    for name, by_kind in counts.items():
        cells = [f"exact {by_kind[kind][0]}/{by_kind[kind][2]}, alone {by_kind[kind][1]}/{by_kind[kind][2]}"
                 if kind in by_kind else "-" for kind in ("all",) + KINDS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def jump_bands(edges: tuple[float, ...] = JUMP_EDGES) -> tuple[str, ...]:
    """Names of the conditioning table's bands of the true area's jump: ``< 2 %``, ``2-5 %``, ``>= 5 %``."""
    cuts = [f"{100 * e:g}" for e in edges]
    return (f"< {cuts[0]} %",) + tuple(f"{a}-{b} %" for a, b in zip(cuts[:-1], cuts[1:])) + (f">= {cuts[-1]} %",)


def conditioning(rows: list[ObjectErrors], variant: str = "measured", within: float = 0.05,
                 edges: tuple[float, ...] = JUMP_EDGES) -> dict[str, dict[str, tuple[int, int]]]:
    """{band of :func:`jump_bands` (then ``unknown``): {kind or ``all``: (objects whose ``variant`` area is
    within ``within``, objects)}}: the area's hits split by how well its truth is posed
    (:attr:`ObjectErrors.area_truth_jump`; an object the watershed did not find counts as a miss)."""
    names = jump_bands(edges) + ("unknown",)
    jump = np.array([r.area_truth_jump for r in rows], np.float64)
    band = np.where(np.isnan(jump), len(names) - 1, np.searchsorted(np.asarray(edges), np.nan_to_num(jump),
                                                                    side="right"))
    hit = np.array([abs(r.budget[variant]["area"]) <= within for r in rows], bool)  # NaN compares False
    kinds = np.array([r.kind for r in rows])
    out: dict[str, dict[str, tuple[int, int]]] = {}
    for index, name in enumerate(names):
        for kind in ("all",) + KINDS:
            own = (band == index) & ((kinds == kind) | (kind == "all"))
            if own.any():
                out.setdefault(name, {})[kind] = (int(hit[own].sum()), int(own.sum()))
    return out


def conditioning_table(rows: list[ObjectErrors], variant: str = "measured", within: float = 0.05) -> str:
    """Markdown of :func:`conditioning`: per band of the true area's jump, objects within ``within`` of
    those in the band, per kind."""
    lines = ["| true area's largest jump per degree of its cut | all objects | sphere | box | cylinder |",
             "| --- | --- | --- | --- | --- |"]
    for name, by_kind in conditioning(rows, variant, within).items():
        cells = [f"{by_kind[kind][0]}/{by_kind[kind][1]}" if kind in by_kind else "-" for kind in ("all",) + KINDS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def model_table(rows: list[ObjectErrors], within: float = 0.05, depth_within: float = 0.01) -> str:
    """Markdown: the depth models side by side, all objects: per model, the median of the objects' median
    depth error and the objects within ``depth_within``, then per quantity the median |error|, the objects
    within ``within`` and the worst (an object the watershed did not find counts as an infinite error).

    Example:
        >>> row = ObjectErrors(1, "box", 500.0, {"pinhole": 0.004, "mirror": 0.5},
        ...                    {"pinhole": {"distance": 0.01, "area": -0.03, "volume": 0.02},
        ...                     "mirror": {"distance": -0.5, "area": -0.8, "volume": -0.9}}, {}, 1.0, {})
        >>> print(model_table([row]).splitlines()[2])
        | pinhole | 0.40 %, 1/1 | 1.0 %, 1/1, worst 1 % | 3.0 %, 1/1, worst 3 % | 2.0 %, 1/1, worst 2 % |
    """
    models = list(rows[0].errors) if rows else []
    lines = ["| depth model | object depth: median, within 1 % | " + " | ".join(
        f"{q}: median, within 5 %, worst" for q in QUANTITIES) + " |", "| --- " * (2 + len(QUANTITIES)) + "|"]
    for model in models:
        depth = np.array([r.depth[model] for r in rows], np.float64)
        cells = [f"{100 * np.nanmedian(depth):.2f} %, {int(np.sum(depth <= depth_within))}/{depth.size}"]
        for quantity in QUANTITIES:
            errors = np.abs([r.errors[model][quantity] for r in rows])
            errors = np.where(np.isnan(errors), np.inf, errors)
            worst = "worst: one not found" if np.isinf(errors.max()) else f"worst {100 * errors.max():.0f} %"
            cells.append(f"{100 * np.median(errors):.1f} %, {int(np.sum(errors <= within))}/{errors.size}, {worst}")
        lines.append(f"| {model} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def rows_to_json(rows: list[ObjectErrors]) -> list[dict]:
    """Plain dicts of :class:`ObjectErrors` (for ``json.dumps``)."""
    return [asdict(r) for r in rows]
