"""Object identification on the rectified left view: marker-controlled watershed with markers from the
disparity (objects stand in front of a fitted background surface) and, optionally, a frame of the empty
rig; plus the per-object IoU used to score it."""

from mirrorstereo.segment.background import BackgroundSurface, fit_background_surface, refit_background_surface
from mirrorstereo.segment.score import ObjectScore, match_objects
from mirrorstereo.segment.watershed import (
    BACKGROUND,
    NO_DATA,
    Segmentation,
    WatershedConfig,
    segment_objects,
    segmentation_for,
    shading_invariant,
    view_data_mask,
)

__all__ = [
    "BACKGROUND",
    "NO_DATA",
    "BackgroundSurface",
    "ObjectScore",
    "Segmentation",
    "WatershedConfig",
    "fit_background_surface",
    "match_objects",
    "refit_background_surface",
    "segment_objects",
    "segmentation_for",
    "shading_invariant",
    "view_data_mask",
]
