"""Graph-cut stereo: a pixel-labelling energy minimised by alpha-expansion (gco-wrapper).

Energy (:class:`~mirrorstereo.match.config.GraphCutConfig`), per reference pixel p with label d_p:

    E(d) = sum_p D_p(d_p) + lambda * sum_{p~q} w_pq V(d_p, d_q)

with ``D_p(d) = mean over the window of min(mean_c (I_L - I_R(x - d))^2, data_truncation)``, 4-connected
neighbours, ``w_pq`` in {1, 2} (contrast sensitive) and ``V`` Potts or truncated linear. gco works in
int32; energies are scaled by :data:`ENERGY_SCALE` and the smoothness table is rounded *up* so that it
stays a metric (ceil is subadditive, plain rounding is not), which alpha-expansion needs.

``gco`` is imported on first use: it is an optional ("eval") dependency and, when imported, it puts
``numpy.int`` / ``numpy.float`` back as aliases of the builtins.

Example:
    >>> import numpy as np
    >>> from mirrorstereo.match.config import MatcherConfig
    >>> rng = np.random.default_rng(2)
    >>> right = rng.integers(0, 256, (10, 30, 3), dtype=np.uint8)
    >>> left = np.roll(right, 2, axis=1)
    >>> result = graphcut(left, right, MatcherConfig("graphcut", max_disparity_px=5, window_size_px=1))
    >>> float(np.median(result.disparity_px[result.valid]))
    2.0
"""

from __future__ import annotations

import cv2
import numpy as np

from mirrorstereo.check import check_shape
from mirrorstereo.match.config import GraphCutConfig, MatcherConfig
from mirrorstereo.match.consistency import left_right_check
from mirrorstereo.match.cost import right_reference_volume, shift_right_view, subpixel_offset
from mirrorstereo.match.disparity import Disparity

ENERGY_SCALE = 4.0  # fixed-point steps per squared-intensity unit: keeps the int32 rounding error < 1/8


def data_cost_volume(left_bgr: np.ndarray, right_bgr: np.ndarray, disparities_px: np.ndarray,
                     params: GraphCutConfig, window_size_px: int) -> np.ndarray:
    """The graph cut's data term for the left view as reference.

    Args:
        left_bgr, right_bgr: (H, W, 3) uint8 rectified views.
        disparities_px: (D,) int label disparities, px.
        params: uses ``data_truncation``.
        window_size_px: odd side of the box that averages the truncated cost (1: per pixel).

    Returns:
        (D, H, W) float32 in squared 8-bit units, in [0, data_truncation]; ``data_truncation`` where the
        match is outside the right image (the same price as an occluded pixel, so the border neither
        attracts nor repels a label).
    """
    left = left_bgr.astype(np.float32)
    right = right_bgr.astype(np.float32)
    width = left.shape[1]
    columns = np.arange(width)
    volume = np.empty((len(disparities_px),) + left.shape[:2], np.float32)
    for i, d in enumerate(disparities_px):
        squared = np.square(left - shift_right_view(right, int(d))).mean(axis=2)
        squared[:, columns < d] = params.data_truncation
        volume[i] = np.minimum(squared, params.data_truncation)
        if window_size_px > 1:
            volume[i] = cv2.blur(volume[i], (window_size_px, window_size_px))
    return volume


def smoothness_table(num_labels: int, label_step_px: int, params: GraphCutConfig) -> np.ndarray:
    """(L, L) int32 pairwise cost ``ceil(ENERGY_SCALE * lambda * V(k1, k2))`` between labels.

    Example:
        >>> from mirrorstereo.match.config import GraphCutConfig
        >>> smoothness_table(4, 1, GraphCutConfig(smoothness_weight=1.0, truncation_px=2.0))[0]
        array([0, 4, 8, 8], dtype=int32)
    """
    labels = np.arange(num_labels)
    jump_px = np.abs(labels[:, None] - labels[None, :]) * float(label_step_px)
    if params.smoothness == "potts":
        penalty = (jump_px > 0).astype(np.float64)
    else:
        penalty = np.minimum(jump_px, params.truncation_px)
    return np.ceil(ENERGY_SCALE * params.smoothness_weight * penalty - 1e-9).astype(np.int32)


def _grid_edges(image_bgr: np.ndarray, contrast_threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """4-connected edges of an (H, W) grid as (from, to, weight) with ``from < to``; weight 2 where the
    largest channel step is below ``contrast_threshold``, else 1."""
    height, width = image_bgr.shape[:2]
    index = np.arange(height * width).reshape(height, width)
    image = image_bgr.astype(np.int16)
    step_h = np.abs(image[:, 1:] - image[:, :-1]).max(axis=2)
    step_v = np.abs(image[1:] - image[:-1]).max(axis=2)
    source = np.concatenate([index[:, :-1].ravel(), index[:-1].ravel()])
    target = np.concatenate([index[:, 1:].ravel(), index[1:].ravel()])
    steps = np.concatenate([step_h.ravel(), step_v.ravel()])
    weight = np.where(steps < contrast_threshold, 2, 1).astype(np.int32)
    return source.astype(np.int32), target.astype(np.int32), weight


def _expand(volume: np.ndarray, reference_bgr: np.ndarray, params: GraphCutConfig,
            label_step_px: int) -> np.ndarray:
    """Alpha-expansion on one view; returns (H, W) int label indices."""
    import gco  # optional dependency, see the module docstring

    num_labels, height, width = volume.shape
    unary = np.rint(ENERGY_SCALE * volume.reshape(num_labels, -1).T).astype(np.int32)
    source, target, weight = _grid_edges(reference_bgr, params.contrast_threshold)
    graph = gco.GCO()
    graph.create_general_graph(height * width, num_labels, energy_is_float=False)
    try:
        graph.set_data_cost(np.ascontiguousarray(unary))
        graph.set_all_neighbors(source, target, weight)
        graph.set_smooth_cost(smoothness_table(num_labels, label_step_px, params))
        graph.expansion(params.iterations)
        labels = graph.get_labels()
    finally:
        graph.destroy_graph()
    return labels.reshape(height, width)


def _labels_to_disparity(volume: np.ndarray, labels: np.ndarray, disparities_px: np.ndarray,
                         subpixel: bool) -> tuple[np.ndarray, np.ndarray]:
    disparity = disparities_px[labels].astype(np.float32)
    if subpixel and len(disparities_px) > 1:
        disparity += float(disparities_px[1] - disparities_px[0]) * subpixel_offset(volume, labels)
    cost = np.take_along_axis(volume, labels[None], axis=0)[0]
    return disparity, cost


def graphcut(left_bgr: np.ndarray, right_bgr: np.ndarray, config: MatcherConfig) -> Disparity:
    """Graph-cut stereo with a left-right check.

    The right-reference labelling is a second cut on the re-indexed data term (right x pairs with left
    x + d) with the right image's contrast weights; it doubles the run time and is skipped when
    ``config.lr_tolerance_px`` is inf.

    Args:
        left_bgr: (H, W, 3) uint8 BGR rectified left view (reference).
        right_bgr: (H, W, 3) uint8 BGR rectified right view.
        config: uses the disparity range, ``window_size_px``, ``lr_tolerance_px``, ``subpixel`` and
            ``config.graphcut``.

    Returns:
        :class:`Disparity`; ``cost`` is the data term at the chosen label (squared 8-bit units). Every
        pixel gets a label, so only the left-right check invalidates pixels.
    """
    check_shape(left_bgr, ("H", "W", 3), "left_bgr")
    check_shape(right_bgr, left_bgr.shape, "right_bgr")
    params = config.graphcut
    step = params.label_step_px
    disparities = np.arange(config.min_disparity_px, config.max_disparity_px + 1, step)
    volume = data_cost_volume(left_bgr, right_bgr, disparities, params, config.window_size_px)
    labels = _expand(volume, left_bgr, params, step)
    left, cost = _labels_to_disparity(volume, labels, disparities, config.subpixel)
    if config.one_pass:
        valid = np.ones(left.shape, bool)
    else:
        volume_right = right_reference_volume(volume, disparities, fill=params.data_truncation)
        labels_right = _expand(volume_right, right_bgr, params, step)
        right, _ = _labels_to_disparity(volume_right, labels_right, disparities, config.subpixel)
        valid = left_right_check(left, right, config.lr_tolerance_px)
    return Disparity(left, valid, cost)
