"""The Rectifier module: agreement with the plain functions, gradients, and input checks."""
# The example rig is a conventional full-frame pair, so tests that need every pixel use own_half=False.

import numpy as np
import pytest
import torch
from tests.rectify.example_rig import smooth_frame
from kornia.geometry.conversions import axis_angle_to_rotation_matrix, rotation_matrix_to_axis_angle
from torch.func import functional_call

from mirrorstereo.check import InputError, ShapeError
from mirrorstereo.rectify import (
    Rectifier,
    mask_grid,
    rectification_grid,
    rectification_valid,
    rectify_grid,
    sample_view,
    view_tensors,
)


def frame_tensor(frame_size, dtype=torch.float32, batch=1):
    image = torch.from_numpy(smooth_frame(frame_size)).permute(2, 0, 1)[None].to(dtype)
    return image.expand(batch, -1, -1, -1).contiguous()


def test_module_agrees_with_the_plain_functions(calib):
    rectifier = Rectifier(calib)
    frame = frame_tensor(calib.frame_size, batch=2)
    with torch.no_grad():
        left, right = rectifier(frame)
    w, h = calib.rectified_size
    assert left.shape == right.shape == (2, 3, h, w) and left.dtype == torch.float32
    for side, out, valid in zip(("left", "right"), (left, right), rectifier.valid_masks()):
        view = getattr(calib, side)
        grid = rectification_grid(view, calib.frame_size, calib.rectified_size)
        expected_valid = rectification_valid(view, calib.frame_size, calib.rectified_size,
                                             raw_columns=calib.raw_columns(view))
        # each view keeps only its own mirror's half of the raw frame
        assert not torch.equal(expected_valid, rectification_valid(view, calib.frame_size, calib.rectified_size))
        # the rotation goes through axis-angle and back: 1e-9 px is float64 round-off at f ~ 300 px
        with torch.no_grad():
            torch.testing.assert_close(getattr(rectifier, side).grid()[0], grid, atol=1e-9, rtol=0)
        assert torch.equal(valid, expected_valid)
        torch.testing.assert_close(out, sample_view(frame, mask_grid(grid, expected_valid)), atol=1e-6, rtol=0)
        assert float(out[:, :, ~valid[0, 0]].abs().max()) == 0.0  # invalid pixels are black


def test_gradcheck_grid_wrt_distortion_and_rotation(small_calib):
    for view in small_calib.views():
        K, dist, R_rect, P_rect = view_tensors(view)
        rotation = rotation_matrix_to_axis_angle(R_rect)

        def grid(dist, rotation):
            R = axis_angle_to_rotation_matrix(rotation)
            return rectify_grid(K, dist, R, P_rect, small_calib.frame_size, small_calib.rectified_size)[0]

        assert torch.autograd.gradcheck(grid, (dist.requires_grad_(), rotation.requires_grad_()))


def test_gradcheck_rectified_views_wrt_module_parameters(small_calib):
    rectifier = Rectifier(small_calib, own_half=False).double()
    frame = frame_tensor(small_calib.frame_size, torch.float64)
    names = ["left.dist", "left.rotation", "right.dist", "right.rotation"]
    params = dict(rectifier.named_parameters())
    assert sorted(params) == sorted(names)

    def views(*values):
        return functional_call(rectifier, dict(zip(names, values)), (frame,))

    # bilinear sampling is piecewise linear in the coordinates and the mask jumps at the frame edge: gradcheck's
    # 1e-6 steps move a coordinate by < 1e-4 px, so no coordinate may sit within 1e-3 px of an integer
    for view in (rectifier.left, rectifier.right):
        grid = view.grid()[0].detach()
        assert (grid - grid.round()).abs().min() > 1e-3
    inputs = tuple(params[n].detach().clone().requires_grad_() for n in names)
    # fast mode (random projections of the Jacobian): the full 2346 x 26 Jacobian is the grid test's job
    assert torch.autograd.gradcheck(views, inputs, atol=1e-6, fast_mode=True)


def test_training_step_moves_the_parameters(small_calib):
    rectifier = Rectifier(small_calib, own_half=False)
    frame = frame_tensor(small_calib.frame_size)
    left, right = rectifier(frame)
    (left.mean() - right.mean()).backward()
    for name, param in rectifier.named_parameters():
        assert param.grad is not None and torch.isfinite(param.grad).all() and param.grad.abs().sum() > 0, name


def test_bad_frames_raise_typed_errors(calib):
    rectifier = Rectifier(calib)
    w, h = calib.frame_size
    with pytest.raises(ShapeError, match=rf"frame: expected shape \(B, 3, {h}, {w}\), got \(1, 3, {w}, {h}\)"):
        rectifier(torch.zeros(1, 3, w, h))  # (W, H) swapped
    with pytest.raises(ShapeError):
        rectifier(torch.zeros(3, h, w))
    with pytest.raises(InputError, match="float"):
        rectifier(torch.zeros(1, 3, h, w, dtype=torch.uint8))
    with pytest.raises(InputError, match="torch.Tensor"):
        rectifier(np.zeros((1, 3, h, w), np.float32))


def test_inference_grid_is_cached_and_follows_parameter_updates(small_calib):
    rectifier = Rectifier(small_calib, own_half=False)
    frame = frame_tensor(small_calib.frame_size)
    with torch.no_grad():
        first = rectifier.left.grid()[0]
        assert rectifier.left.grid()[0] is first  # cached
        before = rectifier(frame)[0]
    # an optimiser step updates the parameter in place
    optimiser = torch.optim.SGD(rectifier.parameters(), lr=0.05)
    rectifier(frame)[0].sum().backward()
    optimiser.step()
    with torch.no_grad():
        after_step = rectifier.left.grid()[0]
        assert after_step is not first and not torch.equal(after_step, first)
        assert not torch.equal(rectifier(frame)[0], before)
        rectifier.load_state_dict(Rectifier(small_calib, own_half=False).state_dict())
        torch.testing.assert_close(rectifier.left.grid()[0], first, atol=0, rtol=0)
