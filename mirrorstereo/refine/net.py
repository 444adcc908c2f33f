"""RefineNet: a small fully convolutional network that turns a classical disparity map into a dense one.

Input format (all float32, the rectified left view is the reference):

* ``left``: (B, 3, H, W) RGB in [0, 1].
* ``disparity``: (B, 1, H, W) px, the classical initialisation (e.g. SGM with its holes filled by
  :func:`mirrorstereo.match.fill_scanline_background`), 0 where there is no value at all.
* ``valid``: (B, 1, H, W) in {0, 1}, 1 where the matcher measured the pixel (passed its checks), 0 where
  the value was filled or is missing.
* ``error`` (only with ``error_input``): (B, 1, H, W) in [0, 1], the photometric error of ``disparity``
  (:func:`mirrorstereo.match.refine_input.warp_error`: left view against the right view warped by it).
* ``candidates`` (only with ``candidates``): (B, 2, H, W) px, a hole's nearer row neighbour and the
  background surface (:func:`mirrorstereo.match.refine_input.network_inputs`).

The inputs of a network are named by :attr:`RefineNet.input_names`, as its ONNX inputs are.

Output: (B, 1, H, W) px, dense. Per pixel the network predicts a *candidate* (the input plus a residual)
and a *keep-logit*; :meth:`RefineNet.forward` returns the input where the logit is positive and the
candidate elsewhere (``select``; else a soft blend). A convex loss on the output alone makes the
network average where the input may be right or far off, wrong either way: in 160 x 120 experiments
bad-2 rose by 4 points while the EPE fell by 15 %; training the choice with its own loss
(:func:`~mirrorstereo.refine.loss.keep_loss`) cut the bad-2 rise to 2.4 points at the same EPE.
With ``candidates`` (the shipped model) the choice has four options instead of two: at a hole, the input
(the background fill), the nearer neighbour or the background surface, all exact values; at a measured pixel,
its value or the regressed correction. Trained with :func:`~mirrorstereo.refine.loss.choice_loss`, it
picks exactly one, so edges stay sharp (an earlier variant that also let holes take the regressed value chose it almost
everywhere, and on Middlebury holes that value was right less often than the background fill: 69 % vs
74 % within 2 px). Disparities are divided by ``max_disparity_px`` inside, so the weights do not depend
on the disparity range. Any H, W works: inputs are padded to a multiple of the total stride (8) and the outputs cropped
back exactly.

Layout (a shallow U-Net): a stride-2 stem to 1/2, an encoder to 1/4 and 1/8, a dilated residual
context stack at 1/8 (dilations 1, 2, 4: a receptive field of ~200 px, large holes need far context),
a decoder that adds the skip features back at 1/4 and 1/2, and the residual and keep-logit of each
pixel of every 2 x 2 block predicted at 1/2 and rearranged to full resolution (pixel shuffle). Nothing
runs at full resolution but the input and output arithmetic: an early variant with a bilinear
upsampling and an 8-channel full-size head took about 3x longer in onnxruntime at 320 x 240 (most of
it in the thin full-size convolutions). No GridSample, so the ONNX graph runs anywhere.

Example:
    >>> import torch
    >>> net = RefineNet(max_disparity_px=32.0).eval()
    >>> left = torch.rand(1, 3, 37, 50)
    >>> disparity, valid = torch.full((1, 1, 37, 50), 10.0), torch.ones(1, 1, 37, 50)
    >>> tuple(net(left, disparity, valid).shape)
    (1, 1, 37, 50)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mirrorstereo.check import ShapeError, ValueRangeError, check_positive, check_shape
from mirrorstereo.refine.padding import InputPadder

STRIDE = 8  # three stride-2 stages
CHOICES = ("input", "nearer", "surface", "regressed")  # the values a ``candidates`` network picks from
MASKED_LOGIT = -1e4  # added to the logit of a value a pixel may not pick (finite: exports and softmax stay NaN-free)
LOGIT_BOUND = 1e3  # |logit| before the mask is added (trained logits stay within tens)
# per CHOICES: the mask penalty is _REGRESSED + valid * _MEASURED_SHIFT: a hole may not pick the regressed value,
# a measured pixel may not pick its neighbours' values (1 - 1 = 0 for the regressed value, 0 + 1 for the others)
_REGRESSED = torch.tensor([0.0, 0.0, 0.0, 1.0]).view(1, 4, 1, 1)
_MEASURED_SHIFT = torch.tensor([0.0, 1.0, 1.0, -1.0]).view(1, 4, 1, 1)


def _conv(in_channels: int, out_channels: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, stride, padding=dilation, dilation=dilation),
        nn.LeakyReLU(0.1, inplace=True),
    )


class _ResidualBlock(nn.Module):
    """Two dilated 3x3 convolutions with an identity shortcut."""

    def __init__(self, channels: int, dilation: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.act = nn.LeakyReLU(0.1, inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.conv2(self.act(self.conv1(x))))


def _upsample(x: torch.Tensor) -> torch.Tensor:
    # Exact factor 2: the padded sizes are multiples of the stride, so every level halves evenly.
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)


class RefineNet(nn.Module):
    """Residual refinement of a classical disparity map (see the module docstring for the format).

    Args:
        max_disparity_px: the disparity range the network is trained for, px (> 0); inputs and the
            residual are normalised by it.
        channels: feature channels at 1/2, 1/4 and 1/8 resolution.
        context_dilations: one residual block at 1/8 per entry, with that dilation.
        select: True: each output pixel is either the input or the candidate (hard choice by the
            keep-logit); False: a soft blend of the two.
        error_input: True: an input plane with the photometric error of the initial disparity.
        candidates: True: choose among exact values instead of keep-or-replace: an input with the row
            neighbours' candidates (:func:`mirrorstereo.match.refine_input.row_candidates`) and, per
            pixel, logits over :data:`CHOICES` (the input, the nearer neighbour, the background surface,
            the regressed value); the output is the value with the largest logit (see :meth:`choices`).
        regressed_margin: a measured pixel takes the regressed value only where its logit beats the
            input's by this margin (>= 0; chosen after training on the validation split,
            :func:`mirrorstereo.refine.calibrate.choose_regressed_margin`: the trained choice is
            overconfident there).
        stem_convs: convolutions at 1/2 resolution in the stem, 1 or 2.
        head_kernel: kernel of the output head at 1/2 resolution, 1 or 3 (1: 9x fewer multiply-adds in the
            most expensive single layer; the decoder's 3 x 3 before it gives the spatial context).
    """

    def __init__(self, max_disparity_px: float = 64.0, channels: tuple[int, int, int] = (16, 24, 32),
                 context_dilations: tuple[int, ...] = (1, 2, 4), select: bool = True,
                 error_input: bool = False, candidates: bool = False, stem_convs: int = 2,
                 head_kernel: int = 3, regressed_margin: float = 0.0) -> None:
        super().__init__()
        check_positive(max_disparity_px, "max_disparity_px")
        if len(channels) != 3 or any(int(c) < 1 for c in channels):
            raise ValueRangeError(f"channels: expected 3 positive channel counts, got {channels!r}")
        if any(int(d) < 1 for d in context_dilations):
            raise ValueRangeError(f"context_dilations: expected dilations >= 1, got {context_dilations!r}")
        if stem_convs not in (1, 2):
            raise ValueRangeError(f"stem_convs: expected 1 or 2, got {stem_convs!r}")
        if head_kernel not in (1, 3):
            raise ValueRangeError(f"head_kernel: expected 1 or 3, got {head_kernel!r}")
        self.max_disparity_px = float(max_disparity_px)
        c1, c2, c3 = (int(c) for c in channels)
        self.init_args = {"max_disparity_px": self.max_disparity_px, "channels": [c1, c2, c3],
                          "context_dilations": [int(d) for d in context_dilations], "select": bool(select),
                          "error_input": bool(error_input), "candidates": bool(candidates),
                          "stem_convs": int(stem_convs), "head_kernel": int(head_kernel)}
        self.set_regressed_margin(regressed_margin)
        self.select = bool(select)
        self.error_input = bool(error_input)
        self.candidates = bool(candidates)
        # RGB, normalised disparity, valid (, photometric error) (, two normalised candidates)
        inputs = 5 + self.error_input + 2 * self.candidates
        self.stem = nn.Sequential(_conv(inputs, c1, stride=2), *([_conv(c1, c1)] if stem_convs == 2 else []))
        self.down2 = nn.Sequential(_conv(c1, c2, stride=2), _conv(c2, c2))
        self.down3 = _conv(c2, c3, stride=2)
        self.context = nn.Sequential(*(_ResidualBlock(c3, int(d)) for d in context_dilations))
        self.lateral3 = nn.Conv2d(c3, c2, 1)
        self.up2 = _conv(c2, c2)
        self.lateral2 = nn.Conv2d(c2, c1, 1)
        self.up1 = _conv(c1, c1)
        # A residual and a keep-logit for each pixel of every 2 x 2 full-resolution block, predicted at 1/2
        # and rearranged (pixel shuffle): a learned upsampling that keeps edges, where bilinear would blur
        # them, and far cheaper than convolutions at full resolution (4x the pixels).
        per_pixel = 1 + (len(CHOICES) if self.candidates else 1)  # residual + logits
        self.head = nn.Conv2d(c1, 4 * per_pixel, head_kernel, padding=head_kernel // 2)
        # Start as the identity: the untrained network returns its input and training learns corrections.
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def set_regressed_margin(self, margin: float) -> None:
        """Set ``regressed_margin`` (see the class docstring), recorded in :attr:`init_args`."""
        if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not margin >= 0 \
                or margin == float("inf"):
            raise ValueRangeError(f"regressed_margin: expected a finite number >= 0, got {margin!r}")
        self.regressed_margin = float(margin)
        self.init_args["regressed_margin"] = self.regressed_margin

    @property
    def input_names(self) -> tuple[str, ...]:
        """The inputs in call order (names of :mod:`mirrorstereo.match.refine_input` features)."""
        return (("left", "disparity", "valid") + (("error",) if self.error_input else ())
                + (("candidates",) if self.candidates else ()))

    def _trunk(self, left: torch.Tensor, disparity: torch.Tensor, valid: torch.Tensor, error: torch.Tensor | None,
               candidates: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(regressed candidate (B, 1, H, W) px, logits (B, L, H, W)) of the inputs."""
        if not torch.jit.is_tracing():  # while exporting, the sizes are traced tensors
            check_shape(left, ("B", 3, "H", "W"), "left")
            batch, _, height, width = left.shape
            check_shape(disparity, (batch, 1, height, width), "disparity")
            check_shape(valid, (batch, 1, height, width), "valid")
            if self.error_input:
                if error is None:
                    raise ShapeError("error: this network takes the photometric error as an input")
                check_shape(error, (batch, 1, height, width), "error")
            if self.candidates:
                if candidates is None:
                    raise ShapeError("candidates: this network takes the row candidates as an input")
                check_shape(candidates, (batch, 2, height, width), "candidates")
            if left.dtype != disparity.dtype or left.dtype != valid.dtype:
                raise ShapeError(f"left, disparity, valid: expected one float dtype, got {left.dtype}, "
                                 f"{disparity.dtype}, {valid.dtype}")
        padder = InputPadder.like(left, STRIDE)
        scale = 1.0 / self.max_disparity_px
        planes = ([left, disparity * scale, valid] + ([error] if self.error_input else [])
                  + ([candidates * scale] if self.candidates else []))
        x = padder.pad(torch.cat(planes, dim=1))
        half = self.stem(x)
        quarter = self.down2(half)
        eighth = self.context(self.down3(quarter))
        quarter = self.up2(quarter + _upsample(self.lateral3(eighth)))
        half = self.up1(half + _upsample(self.lateral2(quarter)))
        out = padder.unpad(F.pixel_shuffle(self.head(half), 2))
        residual, logits = out[:, :1], out[:, 1:]
        return disparity + residual * self.max_disparity_px, logits

    def choices(self, left: torch.Tensor, disparity: torch.Tensor, valid: torch.Tensor,
                error: torch.Tensor | None = None, candidates: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """The values a ``candidates`` network chooses among, and its logits (what training supervises).

        Returns:
            values: (B, 4, H, W) float px, per :data:`CHOICES`: the input ``disparity``, the nearer row
                neighbour, the background surface (both from ``candidates``), the regressed value.
            logits: (B, 4, H, W) float; the output takes the value of the largest. At measured pixels only
                the input and the regressed value can win, at holes only the three exact values.
        """
        if not self.candidates:
            raise ShapeError("choices: this network was built without candidates (use parts)")
        regressed, logits = self._trunk(left, disparity, valid, error, candidates)
        # A hole chooses among the exact values only (a regressed value there is a guess from context,
        # which generalised worse than the neighbours' values: measured on Middlebury holes, 69 % within
        # 2 px against 74 % for the background fill); a measured pixel keeps its value or takes the
        # regressed correction (its neighbours' values are its own).
        # The mask is added, not selected (torch.where): valid is 0 or 1, so the penalty per CHOICES is
        # [0, 0, 0, 1] at a hole and [0, 1, 1, 0] at a measured pixel, times MASKED_LOGIT; the logits are
        # bounded first, so a masked value never wins whatever the weights. In onnxruntime a clip and a
        # broadcast multiply-add are cheaper than a (B, 4, H, W) Where.
        penalty = valid * _MEASURED_SHIFT.to(valid) + _REGRESSED.to(valid)
        logits = logits.clamp(-LOGIT_BOUND, LOGIT_BOUND) + MASKED_LOGIT * penalty
        if self.regressed_margin:
            logits = logits - self.regressed_margin * _REGRESSED.to(logits)
        return torch.cat([disparity, candidates, regressed], dim=1), logits

    def parts(self, left: torch.Tensor, disparity: torch.Tensor, valid: torch.Tensor,
              error: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The two outputs the network predicts (what training supervises).

        Args:
            left: (B, 3, H, W) float RGB in [0, 1].
            disparity: (B, 1, H, W) float px, the initialisation (0 where there is none).
            valid: (B, 1, H, W) float in {0, 1}, 1 where the matcher measured the pixel.
            error: (B, 1, H, W) float in [0, 1], the photometric error; required with ``error_input``,
                ignored without.

        Returns:
            candidate: (B, 1, H, W) float px, ``disparity`` plus the predicted residual.
            keep_logit: (B, 1, H, W) float, > 0 where the input disparity should be kept as it is.
        """
        if self.candidates:
            raise ShapeError("parts: this network chooses among candidates (use choices)")
        return self._trunk(left, disparity, valid, error, None)

    def forward(self, left: torch.Tensor, disparity: torch.Tensor, valid: torch.Tensor,
                error: torch.Tensor | None = None, candidates: torch.Tensor | None = None) -> torch.Tensor:
        """Refine ``disparity``.

        Args:
            left: (B, 3, H, W) float RGB in [0, 1].
            disparity: (B, 1, H, W) float px, the initialisation (0 where there is none).
            valid: (B, 1, H, W) float in {0, 1}, 1 where the matcher measured the pixel.
            error: (B, 1, H, W) float in [0, 1] (only with ``error_input``).

        Returns:
            (B, 1, H, W) float px, dense: per pixel the input where ``keep_logit > 0``, else the
            candidate (``select``), or their blend by ``sigmoid(keep_logit)`` (not ``select``).
        """
        if self.candidates:
            values, logits = self.choices(left, disparity, valid, error, candidates)
            return values.gather(1, logits.argmax(dim=1, keepdim=True))
        candidate, keep_logit = self.parts(left, disparity, valid, error)
        if self.select:
            return torch.where(keep_logit > 0, disparity, candidate)
        return candidate + torch.sigmoid(keep_logit) * (disparity - candidate)
