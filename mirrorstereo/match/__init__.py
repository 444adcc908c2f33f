"""Classical stereo matching on rectified views: SAD, SSD, SGM (OpenCV), graph cut (gco), the shared
left-right check and hole filling.

Conventions: inputs are (H, W, 3) uint8 BGR rectified views, the left one the reference; outputs are a
:class:`Disparity` with (H, W) float32 disparity in px (positive: left x matches right x - d) and an
(H, W) bool ``valid`` mask.
"""

from mirrorstereo.match.config import GraphCutConfig, MatcherConfig, SgmConfig
from mirrorstereo.match.consistency import left_right_check
from mirrorstereo.match.disparity import Disparity
from mirrorstereo.match.fill import FILLS, fill_holes, fill_scanline_background, fill_wls
from mirrorstereo.match.graph_cut import graphcut
from mirrorstereo.match.local import sad, ssd
from mirrorstereo.match.matcher import check_left_right, check_upside_down, match
from mirrorstereo.match.semiglobal import from_fixed_point, sgm, to_fixed_point
from mirrorstereo.match.subpixel import correct_pixel_locking

__all__ = [
    "FILLS",
    "Disparity",
    "GraphCutConfig",
    "MatcherConfig",
    "SgmConfig",
    "check_left_right",
    "check_upside_down",
    "correct_pixel_locking",
    "fill_holes",
    "fill_scanline_background",
    "fill_wls",
    "from_fixed_point",
    "graphcut",
    "left_right_check",
    "match",
    "sad",
    "sgm",
    "ssd",
    "to_fixed_point",
]
