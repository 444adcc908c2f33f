"""Post-training calibration of a candidates RefineNet's choice on the validation split.

The trained choice between a measured pixel's own value and the regressed correction is overconfident: on
the default config's validation pairs the network kept 12.3 % of the pixels bad by 2 px where the matcher
had 11.0 % (pooled over pixels, measured pixels counted against all). Asking the regressed value to beat
the input's logit by a margin cuts that to 10.7 %, below the matcher, while the holes' choice keeps its gain.
:func:`choose_regressed_margin` picks the margin from a grid by pooled bad-2 on pairs training never saw
(the validation seeds): a threshold chosen on validation data, like any detector's.

Example:
    >>> import torch
    >>> from mirrorstereo.refine.net import RefineNet
    >>> net = RefineNet(16.0, (4, 8, 8), (1,), error_input=True, candidates=True)
    >>> net.set_regressed_margin(1.5); net.init_args["regressed_margin"]
    1.5
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch

from mirrorstereo.check import ShapeError
from mirrorstereo.refine.net import CHOICES, RefineNet

MARGINS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)
BAD_PX = 2.0


def choose_regressed_margin(net: RefineNet, batches: Iterable, margins: Sequence[float] = MARGINS
                            ) -> tuple[float, dict[float, float]]:
    """The margin of ``margins`` with the lowest pooled bad-2 over ``batches``, and the bad-2 of each.

    Args:
        net: a ``candidates`` RefineNet (its own margin is ignored: each candidate margin replaces it).
        batches: :class:`~mirrorstereo.refine.data.RefineSample` batches with ground truth (``gt`` NaN
            where there is none), e.g. a validation DataLoader.
        margins: the candidates, logits (>= 0).

    Returns:
        (margin, {margin: bad-2 % over every pixel with ground truth}); ties go to the smaller margin.

    Raises:
        ShapeError: ``net`` does not choose among candidates, or no batch has ground truth.
    """
    if not net.candidates:
        raise ShapeError("choose_regressed_margin: the network has no regressed choice (candidates=False)")
    regressed = CHOICES.index("regressed")
    bad = {float(m): 0.0 for m in margins}
    total = 0.0
    was_training = net.training
    net.eval()
    saved = net.regressed_margin
    net.set_regressed_margin(0.0)
    try:
        with torch.no_grad():
            for batch in batches:
                values, logits = net.choices(*batch.inputs(net.input_names))
                has = torch.isfinite(batch.gt)
                gt = torch.where(has, batch.gt, 0.0)
                total += float(has.sum())
                for margin in bad:
                    shifted = logits.clone()
                    shifted[:, regressed] -= margin
                    out = values.gather(1, shifted.argmax(dim=1, keepdim=True))
                    bad[margin] += float((((out - gt).abs() > BAD_PX) & has).sum())
    finally:
        net.set_regressed_margin(saved)
        net.train(was_training)
    if total == 0:
        raise ShapeError("choose_regressed_margin: no pixel with ground truth in the batches")
    table = {m: 100.0 * b / total for m, b in bad.items()}
    best = min(table, key=lambda m: (round(table[m], 6), m))
    return best, table
