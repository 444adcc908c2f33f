"""Matcher settings: the typed schema of the ``matcher:`` section of YAML configs.

Every field has a unit in its name or its docstring; ``__post_init__`` rejects values that cannot work
with a :class:`ValueError` whose message names the field (``mirrorstereo.config.from_mapping`` turns it
into a :class:`~mirrorstereo.check.ConfigError` naming the file).

The disparity search range is ``[min_disparity_px, max_disparity_px]``, both ends included.

Example:
    >>> from mirrorstereo.config import from_mapping
    >>> cfg = from_mapping(MatcherConfig, {"name": "sgm", "max_disparity_px": 48,
    ...                                    "sgm": {"uniqueness_ratio": 5}}, "demo.yaml")
    >>> cfg.sgm.uniqueness_ratio, cfg.num_disparities
    (5, 49)
    >>> from_mapping(MatcherConfig, {"name": "sad", "min_disparity_px": 8, "max_disparity_px": 8},
    ...              "demo.yaml")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    mirrorstereo.check.ConfigError: demo.yaml: disparity range is empty: max_disparity_px (8) must be ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

MatcherName = Literal["sad", "ssd", "sgm", "graphcut"]
SgmMode = Literal["sgbm", "hh", "sgbm_3way", "hh4"]
Smoothness = Literal["potts", "truncated_linear"]


def _require_int(value: object, name: str, low: int | None = None) -> None:
    # bool is an int subclass; a YAML `true` must not become a window size of 1.
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{name}: expected an integer >= {low}, got {value}")


def _require_number(value: object, name: str, low: float, *, strict: bool, allow_inf: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if math.isinf(value) and not allow_inf:
        raise ValueError(f"{name}: expected a finite number, got {value}")
    if value < low or (strict and value == low):
        raise ValueError(f"{name}: expected a number {'>' if strict else '>='} {low}, got {value}")


@dataclass(frozen=True)
class SgmConfig:
    """OpenCV StereoSGBM's own parameters (the disparity range and block size come from
    :class:`MatcherConfig`).

    Attributes:
        p1: penalty for a disparity change of 1 px between neighbours; None: ``8 * 3 * window_size_px**2``
            (OpenCV's recommended value for colour input).
        p2: penalty for larger changes, must exceed ``p1``; None: ``32 * 3 * window_size_px**2``.
        disp12_max_diff: SGBM's internal left-right check in integer px; -1 disables it, the default,
            because :func:`mirrorstereo.match.left_right_check` (``lr_tolerance_px``) does that job for
            every matcher alike. With ``lr_tolerance_px: .inf`` and ``disp12_max_diff >= 0`` SGBM's one-pass
            check replaces the second matching pass: half the time, a slightly looser check (the edge
            configuration of ``configs/train/default.yaml``; Middlebury Motorcycle at half size with
            ``sgbm_3way``: valid bad-2 5.7 % at 94.6 % density, against 5.0 % at 90.7 % with two passes).
        pre_filter_cap: clip of the x-derivative prefilter, in [1, 63].
        uniqueness_ratio: percent by which the best cost must beat the second best, >= 0.
        speckle_window_size: largest region (px) treated as a speckle and invalidated; 0 disables.
        speckle_range: largest disparity variation inside a connected region, in px (OpenCV multiplies it
            by 16 itself).
        mode: ``sgbm`` (5 directions), ``hh`` (full 8 directions, much more memory), ``sgbm_3way``
            (OpenCV's fast 3-direction variant) or ``hh4``.
        half_pixel_pass: run SGBM a second time on both views shifted a quarter pixel apart in opposite
            directions and average the two estimates where they agree (see :func:`~mirrorstereo.match.sgm`):
            SGBM's sub-pixel parabola pulls values toward whole pixels, and the shifted pass's pull is in
            anti-phase. Removes the stripes a slanted surface shows; one more SGBM pass.
    """

    p1: int | None = None
    p2: int | None = None
    disp12_max_diff: int = -1
    pre_filter_cap: int = 63
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    mode: SgmMode = "sgbm"
    half_pixel_pass: bool = False

    def __post_init__(self) -> None:
        for name in ("p1", "p2"):
            value = getattr(self, name)
            if value is not None:
                _require_int(value, f"sgm.{name}", 0)
        if self.p1 is not None and self.p2 is not None and self.p2 <= self.p1:
            raise ValueError(f"sgm.p2 ({self.p2}) must be greater than sgm.p1 ({self.p1})")
        _require_int(self.disp12_max_diff, "sgm.disp12_max_diff")
        _require_int(self.pre_filter_cap, "sgm.pre_filter_cap", 1)
        if self.pre_filter_cap > 63:
            raise ValueError(f"sgm.pre_filter_cap: expected at most 63, got {self.pre_filter_cap}")
        _require_int(self.uniqueness_ratio, "sgm.uniqueness_ratio", 0)
        _require_int(self.speckle_window_size, "sgm.speckle_window_size", 0)
        _require_int(self.speckle_range, "sgm.speckle_range", 0)
        if self.mode not in ("sgbm", "hh", "sgbm_3way", "hh4"):
            raise ValueError(f"sgm.mode: expected one of sgbm, hh, sgbm_3way, hh4, got {self.mode!r}")
        if not isinstance(self.half_pixel_pass, bool):
            raise ValueError(f"sgm.half_pixel_pass: expected true or false, got {self.half_pixel_pass!r}")

    def penalties(self, window_size_px: int) -> tuple[int, int]:
        """(P1, P2) with the defaults resolved for a block of ``window_size_px`` on 3-channel input."""
        area = 3 * window_size_px ** 2  # OpenCV's recommended penalties scale with channels * block area
        return (8 * area if self.p1 is None else self.p1, 32 * area if self.p2 is None else self.p2)


@dataclass(frozen=True)
class GraphCutConfig:
    """Energy and optimiser of the graph-cut matcher.

    ``E(d) = sum_p min(|I_L(p) - I_R(p - d_p)|^2, data_truncation)
    + smoothness_weight * sum_{p~q} w_pq * V(d_p, d_q)``, minimised by alpha-expansion
    (Boykov, Veksler and Zabih, PAMI 2001). Intensities are 8-bit (the squared difference is the mean over
    the three colour channels), so the weights are in squared 8-bit intensity units.

    Attributes:
        smoothness: ``potts``: ``V = [d_p != d_q]``; ``truncated_linear``:
            ``V = min(|d_p - d_q|, truncation_px)``. Both are metrics, as alpha-expansion requires.
        smoothness_weight: lambda, >= 0, squared-intensity units per px of disparity change.
        truncation_px: where the truncated-linear penalty stops growing, px (> 0).
        data_truncation: cap of the per-pixel squared difference, squared 8-bit intensity (> 0); it limits
            what an occluded or specular pixel can cost.
        contrast_threshold: the smoothness weight of a neighbour pair doubles (w_pq = 2, else 1) where the
            reference image's intensity step is below this (8-bit units), so that disparity jumps prefer
            image edges (BVZ 2001, sec. 8); 0 disables.
        iterations: alpha-expansion cycles over all labels (>= 1); 2-3 reach nearly the final energy.
        label_step_px: labels are every ``label_step_px`` px of disparity (1 = every integer); a larger
            step makes the cut faster, the sub-pixel fit afterwards recovers some of the precision.
    """

    smoothness: Smoothness = "truncated_linear"
    smoothness_weight: float = 10.0
    truncation_px: float = 4.0
    data_truncation: float = 200.0
    contrast_threshold: float = 8.0
    iterations: int = 2
    label_step_px: int = 1

    def __post_init__(self) -> None:
        if self.smoothness not in ("potts", "truncated_linear"):
            raise ValueError(
                f"graphcut.smoothness: expected 'potts' or 'truncated_linear', got {self.smoothness!r}")
        _require_number(self.smoothness_weight, "graphcut.smoothness_weight", 0.0, strict=False)
        _require_number(self.truncation_px, "graphcut.truncation_px", 0.0, strict=True)
        _require_number(self.data_truncation, "graphcut.data_truncation", 0.0, strict=True)
        _require_number(self.contrast_threshold, "graphcut.contrast_threshold", 0.0, strict=False)
        _require_int(self.iterations, "graphcut.iterations", 1)
        _require_int(self.label_step_px, "graphcut.label_step_px", 1)


@dataclass(frozen=True)
class MatcherConfig:
    """Which matcher runs and with what settings.

    Attributes:
        name: ``sad`` | ``ssd`` (window costs, winner-take-all), ``sgm`` (OpenCV StereoSGBM) or
            ``graphcut`` (alpha-expansion).
        max_disparity_px: largest disparity searched, px, included.
        min_disparity_px: smallest disparity searched, px (>= 0: disparity is positive, left reference).
        window_size_px: odd side of the matching window, px: the box of ``sad``/``ssd``, SGBM's blockSize,
            the aggregation window of the graph-cut data term (1 = per pixel).
        lr_tolerance_px: a left pixel is valid if the right view's disparity at its match differs by at
            most this, px; ``inf`` keeps every pixel that has an estimate (no check, no right-view pass).
        subpixel: refine integer disparities with a parabola through the costs at d-1, d, d+1
            (``sad``, ``ssd``, ``graphcut``; SGBM refines on its own).
        sgm: the ``sgm`` matcher's own parameters.
        graphcut: the ``graphcut`` matcher's own parameters.
    """

    name: MatcherName
    max_disparity_px: int
    min_disparity_px: int = 0
    window_size_px: int = 5
    lr_tolerance_px: float = 1.0
    subpixel: bool = True
    sgm: SgmConfig = field(default_factory=SgmConfig)
    graphcut: GraphCutConfig = field(default_factory=GraphCutConfig)

    def __post_init__(self) -> None:
        if self.name not in ("sad", "ssd", "sgm", "graphcut"):
            raise ValueError(f"name: expected one of sad, ssd, sgm, graphcut, got {self.name!r}")
        _require_int(self.min_disparity_px, "min_disparity_px")
        _require_int(self.max_disparity_px, "max_disparity_px")
        if self.min_disparity_px < 0:
            raise ValueError(f"min_disparity_px: expected >= 0 (disparity is positive with the left view as "
                             f"reference), got {self.min_disparity_px}")
        if self.max_disparity_px <= self.min_disparity_px:
            raise ValueError(f"disparity range is empty: max_disparity_px ({self.max_disparity_px}) must be "
                             f"greater than min_disparity_px ({self.min_disparity_px})")
        _require_int(self.window_size_px, "window_size_px", 1)
        if self.window_size_px % 2 == 0:
            raise ValueError(f"window_size_px: expected an odd size so the window has a centre pixel, "
                             f"got {self.window_size_px}")
        _require_number(self.lr_tolerance_px, "lr_tolerance_px", 0.0, strict=False, allow_inf=True)
        if not isinstance(self.subpixel, bool):
            raise ValueError(f"subpixel: expected true or false, got {self.subpixel!r}")
        if not isinstance(self.sgm, SgmConfig):
            raise ValueError(f"sgm: expected an SgmConfig, got {type(self.sgm).__name__}")
        if not isinstance(self.graphcut, GraphCutConfig):
            raise ValueError(f"graphcut: expected a GraphCutConfig, got {type(self.graphcut).__name__}")
        p1, p2 = self.sgm.penalties(self.window_size_px)
        if p2 <= p1:  # one of them defaulted from the window size; OpenCV would reject the pair
            raise ValueError(f"sgm.p2 ({p2}) must be greater than sgm.p1 ({p1}) "
                             f"(defaults: 8 and 32 x 3 x window_size_px^2)")

    @property
    def num_disparities(self) -> int:
        """Number of integer disparities searched, ``max - min + 1``."""
        return self.max_disparity_px - self.min_disparity_px + 1

    @property
    def one_pass(self) -> bool:
        """No right-view pass and no left-right check of ours (``lr_tolerance_px`` is ``inf``): every
        estimate is kept, only the matcher's own checks (SGBM's ``disp12_max_diff``) refuse pixels."""
        return math.isinf(self.lr_tolerance_px)
