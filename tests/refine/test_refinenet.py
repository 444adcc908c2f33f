"""RefineNet, its input padder and its loss."""

from __future__ import annotations

import pytest
import torch

from mirrorstereo.check import ShapeError, ValueRangeError
from mirrorstereo.refine import InputPadder, RefineNet, keep_loss, refine_loss
from mirrorstereo.refine.net import MASKED_LOGIT
from tests.refine.nets import randomize


def _inputs(batch: int, height: int, width: int, max_disparity_px: float = 32.0, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(batch, 3, height, width, generator=g),
            torch.rand(batch, 1, height, width, generator=g) * max_disparity_px,
            (torch.rand(batch, 1, height, width, generator=g) > 0.3).float())


@pytest.mark.parametrize("height, width, multiple", [(1, 1, 8), (37, 50, 8), (48, 64, 8), (17, 9, 4), (5, 7, 1)])
def test_padder_round_trip(height, width, multiple):
    image = torch.rand(2, 3, height, width)
    padder = InputPadder.like(image, multiple)
    padded = padder.pad(image)
    assert padded.shape[-2] % multiple == 0 and padded.shape[-1] % multiple == 0
    assert padded.shape[-2] - height < multiple and padded.shape[-1] - width < multiple
    assert torch.equal(padder.unpad(padded), image)
    # Replicate padding: the new columns copy the last one, the original pixels keep their coordinates.
    assert torch.equal(padded[..., :height, -1], image[..., :, -1])


def test_padder_rejects_a_tensor_of_another_size():
    padder = InputPadder(10, 12, 8)
    with pytest.raises(ShapeError):
        padder.pad(torch.zeros(1, 1, 12, 10))
    with pytest.raises(ValueRangeError):
        InputPadder(10, 12, 0)


@pytest.mark.parametrize("batch, height, width", [(1, 37, 50), (2, 24, 31), (1, 9, 13), (1, 48, 64)])
def test_output_shape_at_odd_sizes(batch, height, width):
    net = RefineNet(32.0, (4, 8, 8), (1, 2)).eval()
    with torch.no_grad():
        out = net(*_inputs(batch, height, width))
    assert out.shape == (batch, 1, height, width) and out.dtype == torch.float32
    assert torch.all(torch.isfinite(out))


def test_untrained_network_returns_its_input():
    # The last layer starts at zero, so training begins from the classical map, not from noise.
    left, disparity, valid = _inputs(1, 30, 41)
    with torch.no_grad():
        out = RefineNet(32.0).eval()(left, disparity, valid)
    assert torch.allclose(out, disparity, atol=1e-5)


def test_output_is_the_input_or_the_candidate():
    torch.manual_seed(1)
    net = RefineNet(32.0, (4, 8, 8), (1,)).eval()
    for p in net.parameters():
        p.data.normal_(0, 0.2)
    left, disparity, valid = _inputs(1, 20, 28)
    with torch.no_grad():
        candidate, keep_logit = net.parts(left, disparity, valid)
        out = net(left, disparity, valid)
        net.select = False
        blended = net(left, disparity, valid)
    keep = keep_logit > 0
    assert 0 < keep.float().mean() < 1  # both choices occur with these weights
    assert torch.equal(out[keep], disparity[keep]) and torch.equal(out[~keep], candidate[~keep])
    weight = torch.sigmoid(keep_logit)
    assert torch.allclose(blended, weight * disparity + (1 - weight) * candidate, atol=1e-5)


def test_network_output_is_translation_equivariant_in_units_of_the_range():
    # Input and residual are normalised by max_disparity_px, so doubling the range and the input disparity
    # (same weights) doubles the output.
    torch.manual_seed(0)
    net = RefineNet(16.0, (4, 8, 8), (1,)).eval()
    for p in net.parameters():
        p.data.normal_(0, 0.1)
    twice = RefineNet(32.0, (4, 8, 8), (1,)).eval()
    twice.load_state_dict(net.state_dict())
    left, disparity, valid = _inputs(1, 16, 24, 16.0)
    with torch.no_grad():
        assert torch.allclose(twice(left, 2 * disparity, valid), 2 * net(left, disparity, valid), atol=1e-4)


def test_gradcheck_float64():
    torch.manual_seed(0)
    net = RefineNet(8.0, (2, 2, 2), (1,)).double()
    for p in net.parameters():
        p.data.normal_(0, 0.3)
    left, disparity, valid = (t.double() for t in _inputs(1, 8, 8, 8.0))
    left.requires_grad_(True)
    disparity.requires_grad_(True)
    # fast_mode checks random projections of the Jacobian: the full one costs ~500 forward passes.
    # Through parts(): forward()'s hard keep-or-replace choice is piecewise constant by design.
    assert torch.autograd.gradcheck(lambda a, b: net.parts(a, b, valid), (left, disparity), eps=1e-6, atol=1e-4,
                                    fast_mode=True)


def test_shape_errors_name_the_input():
    net = RefineNet(32.0, (4, 8, 8), (1,))
    left, disparity, valid = _inputs(1, 16, 16)
    with pytest.raises(ShapeError, match="left"):
        net(left[:, :2], disparity, valid)
    with pytest.raises(ShapeError, match="disparity"):
        net(left, disparity[..., :8], valid)
    with pytest.raises(ValueRangeError):
        RefineNet(0.0)


def test_no_grid_sample_in_the_network():
    net = RefineNet(32.0)
    assert not any("grid" in type(m).__name__.lower() for m in net.modules())


def test_loss_is_zero_for_a_perfect_prediction_and_skips_pixels_without_gt():
    _, gt, valid = _inputs(2, 12, 20)
    assert float(refine_loss(gt.clone(), gt, valid)) == 0.0
    gt_with_holes = gt.clone()
    gt_with_holes[..., :5] = float("nan")
    gt_with_holes[..., 5:8] = float("inf")
    prediction = gt.clone()
    prediction[..., :8] += 100.0  # wrong only where there is no gt
    prediction.requires_grad_(True)
    loss = refine_loss(prediction, gt_with_holes, valid)
    loss.backward()
    assert float(loss.detach()) == 0.0 and torch.all(torch.isfinite(prediction.grad))


def test_keep_loss_is_zero_when_every_choice_is_right_by_the_margin():
    gt = torch.tensor([[[[1.0, 5.0, float("nan")]]]])
    disparity = torch.tensor([[[[1.5, 9.0, 3.0]]]])  # right (within 1 px), wrong, no gt
    assert float(keep_loss(torch.tensor([[[[2.0, -1.0, 0.0]]]]), disparity, gt)) == 0.0
    # Wrong side: the hinge grows linearly; the pixel without gt never counts.
    assert float(keep_loss(torch.tensor([[[[-1.0, 1.0, 99.0]]]]), disparity, gt)) == pytest.approx((2 + 2) / 2)
    with pytest.raises(ShapeError):
        keep_loss(gt[..., :2], disparity, gt)


def test_loss_weights_holes_and_is_smooth_l1():
    gt = torch.zeros(1, 1, 1, 2)
    valid = torch.tensor([[[[1.0, 0.0]]]])
    prediction = torch.tensor([[[[0.5, 3.0]]]])
    # smooth-L1 with beta 1: 0.5 * 0.5^2 = 0.125 (measured pixel), 3 - 0.5 = 2.5 (hole)
    assert float(refine_loss(prediction, gt, valid, hole_weight=1.0)) == pytest.approx((0.125 + 2.5) / 2)
    assert float(refine_loss(prediction, gt, valid, hole_weight=3.0)) == pytest.approx((0.125 + 3 * 2.5) / 4)
    with pytest.raises(ShapeError):
        refine_loss(prediction, gt[..., :1], valid)
    with pytest.raises(ValueRangeError):
        refine_loss(prediction, gt, valid, beta_px=0.0)


def test_loss_gradcheck_float64():
    _, gt, valid = (t.double() for t in _inputs(1, 4, 5))
    prediction = (gt + torch.randn_like(gt) * 2).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: refine_loss(p, gt, valid), (prediction,))


def test_log_loss_prefers_a_mode_over_the_midpoint():
    # Two equally likely truths, 0 and 10 px: the convex loss is indifferent between the midpoint and a
    # mode (both cost 5 px on average), the concave one prefers the mode (bad-2 counts the midpoint
    # wrong twice).
    gt = torch.tensor([[[[0.0, 10.0]]]])
    valid = torch.ones_like(gt)

    def cost(value: float, kind: str) -> float:
        return float(refine_loss(torch.full_like(gt, value), gt, valid, kind=kind, beta_px=0.5))

    assert cost(0.0, "log_l1") < cost(5.0, "log_l1")
    assert cost(0.0, "smooth_l1") == pytest.approx(cost(5.0, "smooth_l1"), abs=0.3)
    assert float(refine_loss(gt.clone(), gt, valid, kind="log_l1")) == 0.0
    with pytest.raises(ValueRangeError, match="kind"):
        refine_loss(gt, gt, valid, kind="l2")


def test_choice_loss_puts_probability_on_the_right_values():
    from mirrorstereo.refine.loss import choice_loss

    values = torch.tensor([0.0, 10.0, 10.5, 3.0]).view(1, 4, 1, 1)
    gt = torch.tensor([[[[10.2]]]])
    # two values are right (10 and 10.5): either may win, the wrong ones must lose
    for winner in (1, 2):
        logits = torch.zeros(1, 4, 1, 1)
        logits[0, winner] = 30.0
        assert float(choice_loss(logits, values, gt)) < 1e-6
    wrong = torch.zeros(1, 4, 1, 1)
    wrong[0, 0] = 30.0
    assert float(choice_loss(wrong, values, gt)) > 20.0
    # none right: the nearest (3.0 for a truth of 2.0) is the target; no truth: no loss
    logits = torch.zeros(1, 4, 1, 1, requires_grad=True)
    loss = choice_loss(logits, values, torch.tensor([[[[2.0]]]]))
    loss.backward()
    assert int(logits.grad.argmin()) == 3  # the gradient raises the nearest value's logit
    assert float(choice_loss(torch.randn(1, 4, 1, 1), values, torch.tensor([[[[float("nan")]]]]))) == 0.0


def test_candidates_network_outputs_exactly_one_of_its_values():
    torch.manual_seed(3)
    net = randomize(RefineNet(32.0, (8, 16, 16), (1,), error_input=True, candidates=True), 0.3)
    left = torch.rand(2, 3, 29, 41)
    disparity = torch.full((2, 1, 29, 41), 4.0)
    valid = (torch.rand(2, 1, 29, 41) > 0.3).float()
    error = torch.rand(2, 1, 29, 41) * 0.1
    candidates = torch.stack([torch.full((29, 41), 9.0), torch.full((29, 41), 6.5)])[None].repeat(2, 1, 1, 1)
    values, logits = net.choices(left, disparity, valid, error, candidates)
    assert values.shape == logits.shape == (2, 4, 29, 41)
    out = net(left, disparity, valid, error, candidates)
    picked = (out - values).abs().min(dim=1, keepdim=True).values
    assert float(picked.max()) == 0.0  # no blend: every output pixel is one of the four values exactly
    chosen = logits.argmax(dim=1)
    assert len(torch.unique(chosen)) > 1  # random weights pick different values in different places
    with pytest.raises(ShapeError, match="candidates"):
        net(left, disparity, valid, error)


@pytest.mark.parametrize("stem_convs, head_kernel", [(2, 3), (1, 1)])
def test_holes_pick_exact_values_and_measured_pixels_their_own_or_the_regressed(stem_convs, head_kernel):
    from mirrorstereo.refine.net import CHOICES

    torch.manual_seed(4)
    # large random logits: every value is somewhere the favourite
    net = randomize(RefineNet(32.0, (8, 16, 16), (1,), error_input=True, candidates=True, stem_convs=stem_convs,
                              head_kernel=head_kernel), 0.5)
    left, error = torch.rand(1, 3, 40, 48), torch.rand(1, 1, 40, 48)
    disparity = torch.full((1, 1, 40, 48), 4.0)
    valid = (torch.rand(1, 1, 40, 48) > 0.5).float()
    candidates = torch.stack([torch.full((40, 48), 9.0), torch.full((40, 48), 6.5)])[None]
    _, logits = net.choices(left, disparity, valid, error, candidates)
    chosen = logits.argmax(dim=1, keepdim=True)
    hole_choices = set(torch.unique(chosen[valid == 0]).tolist())
    measured_choices = set(torch.unique(chosen[valid == 1]).tolist())
    index = {name: i for i, name in enumerate(CHOICES)}
    assert hole_choices <= {index["input"], index["nearer"], index["surface"]} and len(hole_choices) > 1
    assert measured_choices <= {index["input"], index["regressed"]} and len(measured_choices) == 2
    # every value a pixel may not pick is pushed below any allowed one
    assert float(logits.max(dim=1).values.min()) > MASKED_LOGIT / 2


def test_architecture_options_are_checked_and_recorded():
    net = RefineNet(32.0, stem_convs=1, head_kernel=1)
    assert net.init_args["stem_convs"] == 1 and net.init_args["head_kernel"] == 1
    assert len(net.stem) == 1 and net.head.kernel_size == (1, 1)
    with pytest.raises(ValueRangeError, match="stem_convs"):
        RefineNet(32.0, stem_convs=3)
    with pytest.raises(ValueRangeError, match="head_kernel"):
        RefineNet(32.0, head_kernel=5)


def test_choice_loss_never_targets_a_value_the_pixel_may_not_pick():
    from mirrorstereo.refine.loss import choice_loss

    values = torch.tensor([0.0, 10.0]).view(1, 2, 1, 1)
    gt = torch.tensor([[[[10.0]]]])  # only the second value is right, but this pixel may not pick it
    logits = torch.tensor([5.0, MASKED_LOGIT]).view(1, 2, 1, 1)
    allowed = logits > MASKED_LOGIT / 2
    # the nearest allowed value is the target: a finite, near-zero loss instead of ~1e4
    assert float(choice_loss(logits, values, gt, allowed=allowed)) < 1e-2
    assert float(choice_loss(logits, values, gt)) > 1e3  # what the mask prevents
