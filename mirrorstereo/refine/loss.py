"""The training loss of RefineNet: a pure function of prediction, ground truth and the input's mask.

Example:
    >>> import torch
    >>> gt = torch.tensor([[[[1.0, 2.0, float("inf")]]]])
    >>> valid = torch.tensor([[[[1.0, 0.0, 1.0]]]])
    >>> float(refine_loss(gt.nan_to_num(posinf=0.0), gt, valid))  # perfect where gt exists
    0.0
    >>> float(refine_loss(torch.tensor([[[[1.0, 5.0, 0.0]]]]), gt, valid, hole_weight=1.0))
    1.25
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F

from mirrorstereo.check import ShapeError, ValueRangeError


def refine_loss(prediction: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor, *, hole_weight: float = 2.0,
                beta_px: float = 1.0, kind: Literal["smooth_l1", "log_l1"] = "smooth_l1") -> torch.Tensor:
    """Weighted disparity error, averaged over the pixels that have ground truth.

    Pixels the matcher left invalid (occlusions, textureless and repetitive regions) are where the
    refinement has work to do, so they weigh ``hole_weight`` times as much as measured ones.

    ``smooth_l1`` (Huber) is the usual choice. ``log_l1``, ``log(1 + |e| / beta)``, is concave in the
    error: where the input may be right or far off, it prefers committing to one of the two over a
    value in between (which the convex losses' minimiser can be, wrong in both cases: bad-2 rises).

    Args:
        prediction: (B, 1, H, W) float px.
        gt: (B, 1, H, W) float px; NaN or inf: no ground truth (the pixel is left out).
        valid: (B, 1, H, W) float or bool, the input's measured mask (1 measured, 0 filled or missing).
        hole_weight: weight of pixels with ``valid`` 0, >= 0 (1: all pixels alike).
        beta_px: ``smooth_l1``: where the loss turns from quadratic to linear; ``log_l1``: the error
            scale of the logarithm; px (> 0).
        kind: ``smooth_l1`` or ``log_l1`` (see above).

    Returns:
        () float tensor (px for ``smooth_l1``); 0 for a perfect prediction, and 0 (with a gradient)
        when no pixel has gt.
    """
    if prediction.shape != gt.shape or prediction.shape != valid.shape:
        raise ShapeError(f"prediction, gt, valid: expected one shape, got {tuple(prediction.shape)}, "
                         f"{tuple(gt.shape)}, {tuple(valid.shape)}")
    if not hole_weight >= 0 or not beta_px > 0:
        raise ValueRangeError(f"refine_loss: expected hole_weight >= 0 and beta_px > 0, got {hole_weight} and "
                              f"{beta_px}")
    has_gt = torch.isfinite(gt)
    # Where there is no gt, compare the prediction with itself: no inf - inf NaN reaches the gradient.
    target = torch.where(has_gt, gt, prediction.detach())
    if kind == "smooth_l1":
        per_pixel = F.smooth_l1_loss(prediction, target, reduction="none", beta=beta_px)
    elif kind == "log_l1":
        per_pixel = torch.log1p((prediction - target).abs() / beta_px)
    else:
        raise ValueRangeError(f"kind: expected 'smooth_l1' or 'log_l1', got {kind!r}")
    weight = torch.where(valid > 0, 1.0, hole_weight) * has_gt
    return (per_pixel * weight).sum() / weight.sum().clamp_min(1e-6)


def keep_loss(keep_logit: torch.Tensor, disparity: torch.Tensor, gt: torch.Tensor, *, tolerance_px: float = 1.0,
              margin: float = 1.0) -> torch.Tensor:
    """Hinge loss of RefineNet's keep-logit: positive where the input is right, negative where it is wrong.

    Training the choice separately from the regression makes the network commit: where the input may be
    right or far off, a regressed value alone lands between the two, wrong either way.

    Args:
        keep_logit: (B, 1, H, W) float, > 0 means "keep the input".
        disparity: (B, 1, H, W) float px, the input disparity.
        gt: (B, 1, H, W) float px; NaN or inf: no ground truth (left out).
        tolerance_px: the input counts as right within this error, px (> 0).
        margin: the hinge's margin in logit units (> 0); a logit beyond it on the right side costs 0.

    Returns:
        () float tensor, mean ``max(0, margin - y * keep_logit)`` with y = +1 / -1 for a right / wrong
        input; 0 when every logit is on its right side by the margin.
    """
    if keep_logit.shape != gt.shape or disparity.shape != gt.shape:
        raise ShapeError(f"keep_logit, disparity, gt: expected one shape, got {tuple(keep_logit.shape)}, "
                         f"{tuple(disparity.shape)}, {tuple(gt.shape)}")
    if not tolerance_px > 0 or not margin > 0:
        raise ValueRangeError(f"keep_loss: expected tolerance_px > 0 and margin > 0, got {tolerance_px}, {margin}")
    has_gt = torch.isfinite(gt)
    right = (disparity - torch.where(has_gt, gt, disparity)).abs() <= tolerance_px
    sign = torch.where(right, 1.0, -1.0)
    hinge = F.relu(margin - sign * keep_logit) * has_gt
    return hinge.sum() / has_gt.sum().clamp_min(1)


def choice_loss(logits: torch.Tensor, values: torch.Tensor, gt: torch.Tensor, *, tolerance_px: float = 1.0,
                allowed: torch.Tensor | None = None) -> torch.Tensor:
    """Cross-entropy of a candidates RefineNet's choice: all probability on the values that are right.

    A value within ``tolerance_px`` of the truth is right; several may be (e.g. the input and the
    interpolation of a smooth surface), and the loss is ``-log`` of their summed probability, so the
    network is free to prefer any of them. Where none is right, the nearest value is the target.

    Args:
        logits: (B, K, H, W) float, the network's per-value logits.
        values: (B, K, H, W) float px, the values they choose among.
        gt: (B, 1, H, W) float px; NaN or inf: no ground truth (left out).
        tolerance_px: a value counts as right within this error, px (> 0).
        allowed: optional (B, K, H, W) bool, the values the network may pick at each pixel (its other
            logits are masked); a value it may not pick is never a target, however right it is (else the
            loss would ask for probability on a masked logit: ~1e4 per pixel).

    Returns:
        () float tensor, averaged over the pixels with ground truth; 0 (with a gradient) where none has.

    Example:
        >>> values = torch.tensor([[[[0.0]], [[5.0]]]])  # two values at one pixel; the truth is 5
        >>> big = torch.tensor([[[[0.0]], [[20.0]]]])
        >>> float(choice_loss(big, values, torch.tensor([[[[5.0]]]]))) < 1e-6
        True
    """
    if logits.shape != values.shape or gt.shape[1] != 1 or gt.shape[2:] != values.shape[2:]:
        raise ShapeError(f"logits, values, gt: expected (B, K, H, W), (B, K, H, W), (B, 1, H, W), got "
                         f"{tuple(logits.shape)}, {tuple(values.shape)}, {tuple(gt.shape)}")
    if not tolerance_px > 0:
        raise ValueRangeError(f"choice_loss: expected tolerance_px > 0, got {tolerance_px}")
    has_gt = torch.isfinite(gt)
    error = (values - torch.where(has_gt, gt, 0.0)).abs().detach()
    if allowed is not None:
        error = torch.where(allowed, error, torch.full_like(error, float("inf")))
    right = error <= tolerance_px
    nearest = error == error.min(dim=1, keepdim=True).values
    target = torch.where(right.any(dim=1, keepdim=True), right, nearest)
    chosen = torch.logsumexp(logits.masked_fill(~target, float("-inf")), dim=1, keepdim=True)
    per_pixel = (torch.logsumexp(logits, dim=1, keepdim=True) - chosen) * has_gt
    return per_pixel.sum() / has_gt.sum().clamp_min(1)
