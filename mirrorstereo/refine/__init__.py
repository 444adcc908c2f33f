"""Learned refinement: RefineNet turns a classical disparity map into a dense one.

Torch only here; the training layer (:mod:`mirrorstereo.refine.lightning`, which needs Lightning and
the simulator) and ONNX export (:mod:`mirrorstereo.refine.export`) are imported on demand.
"""

from mirrorstereo.refine.loss import keep_loss, refine_loss
from mirrorstereo.refine.net import RefineNet
from mirrorstereo.refine.padding import InputPadder

__all__ = ["InputPadder", "RefineNet", "keep_loss", "refine_loss"]
