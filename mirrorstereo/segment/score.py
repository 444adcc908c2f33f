"""How well a label image matches the true objects: per-object IoU after a one-to-one matching.

Example:
    >>> import numpy as np
    >>> truth = np.array([[0, 1, 1, 0, 2, 2]])
    >>> labels = np.array([[0, 2, 2, 2, 1, 0]])  # ids need not agree; object 2 of labels is fattened
    >>> score = match_objects(labels, truth)
    >>> score.iou.round(3).tolist(), score.assignment.tolist(), score.unmatched
    ([0.667, 0.5], [2, 1], 0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from mirrorstereo.check import check_shape


@dataclass(frozen=True, eq=False)
class ObjectScore:
    """Matching of predicted objects to true ones.

    Attributes:
        truth_ids: (T,) int, the true object ids (> 0) present in the truth image, ascending.
        iou: (T,) float64 intersection over union of each true object with its predicted match (0 if
            unmatched), in [0, 1].
        assignment: (T,) int, the predicted label matched to each true object (0: none).
        unmatched: number of predicted objects matched to no true object (false positives).
    """

    truth_ids: np.ndarray
    iou: np.ndarray
    assignment: np.ndarray
    unmatched: int

    @property
    def mean_iou(self) -> float:
        """Mean of :attr:`iou` over the true objects (NaN if there are none)."""
        return float(self.iou.mean()) if self.iou.size else float("nan")


def match_objects(labels: np.ndarray, truth_ids: np.ndarray) -> ObjectScore:
    """Hungarian matching of predicted to true objects, maximising the total IoU.

    Args:
        labels: (H, W) int predicted labels, objects > 0 (0 background, negative no data).
        truth_ids: (H, W) int true ids, same convention (``RectifiedTruth.object_id``).
    """
    check_shape(labels, ("H", "W"), "labels")
    check_shape(truth_ids, labels.shape, "truth_ids")
    true_ids = np.unique(truth_ids[truth_ids > 0])
    pred_ids = np.unique(labels[labels > 0])
    if true_ids.size == 0 or pred_ids.size == 0:
        return ObjectScore(true_ids, np.zeros(true_ids.size), np.zeros(true_ids.size, int), int(pred_ids.size))
    # one joint histogram gives every intersection at once
    t_index = np.searchsorted(true_ids, truth_ids.ravel())
    p_index = np.searchsorted(pred_ids, labels.ravel())
    t_ok = (truth_ids.ravel() > 0)
    p_ok = (labels.ravel() > 0)
    both = t_ok & p_ok
    inter = np.zeros((true_ids.size, pred_ids.size))
    np.add.at(inter, (t_index[both], p_index[both]), 1)
    t_area = np.bincount(t_index[t_ok], minlength=true_ids.size)
    p_area = np.bincount(p_index[p_ok], minlength=pred_ids.size)
    iou_matrix = inter / (t_area[:, None] + p_area[None, :] - inter)
    rows, cols = linear_sum_assignment(-iou_matrix)
    iou = np.zeros(true_ids.size)
    assignment = np.zeros(true_ids.size, int)
    matched = iou_matrix[rows, cols] > 0
    iou[rows[matched]] = iou_matrix[rows[matched], cols[matched]]
    assignment[rows[matched]] = pred_ids[cols[matched]]
    return ObjectScore(true_ids, iou, assignment, int(pred_ids.size - matched.sum()))
