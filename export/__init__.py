"""Thin entry point of model export: ``python -m export refine CHECKPOINT --out DIR``.

Everything lives in :mod:`mirrorstereo.refine.export`; this package only parses and calls it.
"""
