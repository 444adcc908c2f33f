"""Ground truth in the rectified left view, from the simulator's per-pixel truth.

The function lives in :mod:`mirrorstereo.sim.truth` (the training-pair generator in ``sim`` needs it and
``sim`` may not import ``eval``); this name is kept for evaluation code.
"""

from mirrorstereo.sim.truth import RectifiedTruth, rectified_truth

__all__ = ["RectifiedTruth", "rectified_truth"]
