"""Thin entry point of RefineNet training: ``python -m train fit --config configs/train/NAME.yaml``.

Everything lives in :mod:`mirrorstereo.refine.lightning`; this package only calls its ``main``.
"""
