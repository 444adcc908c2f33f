"""The regressed-value margin chosen on validation batches, and its effect on the network's choice."""

import pytest
import torch

from mirrorstereo.check import ShapeError
from mirrorstereo.refine import RefineNet
from mirrorstereo.refine.calibrate import choose_regressed_margin
from mirrorstereo.refine.data import RefineSample
from tests.refine.nets import randomize


class _FixedChoices:
    """A stand-in network whose values and logits are given: pixel A keeps a right input unless the
    regressed value (wrong) wins; pixel B needs its regressed value (right) to win."""

    candidates = True
    input_names = ("left",)
    training = False

    def __init__(self):
        self.regressed_margin = 0.0

    def set_regressed_margin(self, margin):
        self.regressed_margin = margin

    def eval(self):
        return self

    def train(self, mode=True):
        return self

    def choices(self, left):
        # CHOICES: input, nearer, surface, regressed; masked values far below
        values = torch.tensor([[0.0, 0.0, 0.0, 10.0], [10.0, 10.0, 10.0, 0.0]]).T.reshape(1, 4, 1, 2)
        logits = torch.tensor([[1.0, -1e4, -1e4, 1.3], [1.0, -1e4, -1e4, 1.8]]).T.reshape(1, 4, 1, 2)
        return values, logits


def _batch(gt):
    zeros = torch.zeros(1, 1, 1, 2)
    return RefineSample(left=torch.zeros(1, 3, 1, 2), disparity=zeros, valid=torch.ones(1, 1, 1, 2), gt=gt,
                        occluded=zeros.bool(), error=zeros, candidates=torch.zeros(1, 2, 1, 2))


def test_the_margin_between_the_two_logit_gaps_wins():
    net = _FixedChoices()
    margin, table = choose_regressed_margin(net, [_batch(torch.zeros(1, 1, 1, 2))])
    # margin 0: pixel A takes the wrong regressed value; >= 0.8: pixel B keeps its wrong input
    assert table[0.0] == 50.0 and table[1.0] == 50.0
    assert table[0.5] == table[0.75] == 0.0 and margin == 0.5  # ties go to the smaller margin
    assert net.regressed_margin == 0.0  # the network's own margin is restored


def test_margin_changes_only_measured_pixels_choices():
    torch.manual_seed(0)
    net = randomize(RefineNet(16.0, (4, 8, 8), (1,), error_input=True, candidates=True), 0.3)
    inputs = (torch.rand(1, 3, 24, 32), torch.full((1, 1, 24, 32), 3.0), (torch.rand(1, 1, 24, 32) > 0.4).float(),
              torch.rand(1, 1, 24, 32), torch.stack([torch.full((24, 32), 7.0), torch.full((24, 32), 5.0)])[None])
    before = net.choices(*inputs)[1].argmax(1)
    net.set_regressed_margin(1e3)
    after = net.choices(*inputs)[1].argmax(1)
    holes = inputs[2][:, 0] == 0
    assert torch.equal(before[holes], after[holes])  # holes cannot pick the regressed value anyway
    assert (before[~holes] == 3).any() and not (after[~holes] == 3).any()
    assert net.init_args["regressed_margin"] == 1e3
    with pytest.raises(Exception, match="regressed_margin"):
        net.set_regressed_margin(float("nan"))


def test_needs_a_choosing_network_and_ground_truth():
    with pytest.raises(ShapeError, match="candidates"):
        choose_regressed_margin(RefineNet(16.0, (4, 8, 8), (1,)), [])
    with pytest.raises(ShapeError, match="ground truth"):
        choose_regressed_margin(_FixedChoices(), [_batch(torch.full((1, 1, 1, 2), float("nan")))])
