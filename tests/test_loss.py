"""The weighted soft cross-entropy on hand-made tensors."""

import math

import pytest
import torch

from kalicalib.errors import InputError
from kalicalib.network.loss import (
    KaliCalibLoss,
    class_weights,
    weighted_soft_cross_entropy,
)


def test_class_weights_are_1000_for_keypoints_and_1_for_background():
    w = class_weights(94)
    assert w.shape == (94,) and torch.all(w[:93] == 1000) and w[93] == 1


def test_hand_computed_value_on_two_pixels():
    # 3 classes (2 keypoints + background), one image of 1 x 2 pixels.
    # pixel 0: logits (0, 0, 0) -> p = 1/3 each; target keypoint 0  -> 1000 * ln 3
    # pixel 1: logits (ln 1, ln 1, ln 2) -> p = (1/4, 1/4, 1/2); target background -> ln 2
    logits = torch.tensor([[[[0.0, 0.0]], [[0.0, 0.0]], [[0.0, math.log(2.0)]]]])
    target = torch.tensor([[[[1.0, 0.0]], [[0.0, 0.0]], [[0.0, 1.0]]]])
    loss = weighted_soft_cross_entropy(logits, target, class_weights(3))
    expected = (1000 * math.log(3) + math.log(2)) / 2
    assert loss.item() == pytest.approx(expected, rel=1e-6)


def test_soft_targets_mix_the_classes_linearly():
    # one pixel, p = (1/4, 1/4, 1/2); target (0.5, 0, 0.5) -> 0.5*1000*ln4 + 0.5*ln2
    logits = torch.tensor([0.0, 0.0, math.log(2.0)]).view(1, 3, 1, 1)
    target = torch.tensor([0.5, 0.0, 0.5]).view(1, 3, 1, 1)
    loss = KaliCalibLoss(3)(logits, target)
    assert loss.item() == pytest.approx(500 * math.log(4) + 0.5 * math.log(2), rel=1e-6)


def test_custom_weights_and_perfect_prediction():
    logits = torch.tensor([50.0, 0.0, 0.0]).view(1, 3, 1, 1)
    target = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    assert KaliCalibLoss(3)(logits, target).item() < 1e-15
    flat = KaliCalibLoss(3, keypoint_weight=1.0)(torch.zeros(1, 3, 1, 1), target)
    assert flat.item() == pytest.approx(math.log(3), rel=1e-6)


def test_gradient_pushes_towards_the_target():
    logits = torch.zeros(1, 3, 2, 2, requires_grad=True)
    target = torch.zeros(1, 3, 2, 2)
    target[:, 1] = 1.0
    KaliCalibLoss(3)(logits, target).backward()
    assert torch.all(logits.grad[:, 1] < 0) and torch.all(logits.grad[:, [0, 2]] > 0)


def test_shape_mismatch_is_an_input_error():
    with pytest.raises(InputError, match="differ in shape"):
        KaliCalibLoss(3)(torch.zeros(1, 3, 2, 2), torch.zeros(1, 3, 2, 3))
