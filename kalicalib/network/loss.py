"""The paper's weighted cross-entropy with soft targets (§3.3).

``L = −(1/N) Σ_x Σ_k α_k y_{x,k} log p_{x,k}`` with ``p = softmax(logits)`` over the
channels, ``y`` the target heatmaps (disks, background = 1 − union), ``α_k = 1000`` for the
keypoint classes and ``1`` for the background (the last channel), and ``N`` the number of
heatmap pixels in the batch (B·h·w): the loss is a per-pixel mean, so its scale does not
depend on the input size or batch size. (The paper prints ``p`` for the target too; a
cross-entropy needs the target ``y`` there.)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..errors import InputError

PAPER_KEYPOINT_WEIGHT = 1000.0


def class_weights(n_channels: int, keypoint_weight: float = PAPER_KEYPOINT_WEIGHT,
                  background_weight: float = 1.0) -> torch.Tensor:
    """(n_channels,) α: ``keypoint_weight`` for every channel but the last (background)."""
    weights = torch.full((n_channels,), float(keypoint_weight))
    weights[-1] = float(background_weight)
    return weights


def weighted_soft_cross_entropy(logits: torch.Tensor, target: torch.Tensor,
                                weights: torch.Tensor) -> torch.Tensor:
    """Mean over pixels of ``−Σ_k α_k y_k log softmax(logits)_k``.

    Args:
        logits: (B, C, h, w) network output (before softmax).
        target: (B, C, h, w) soft targets, each pixel's channels summing to 1.
        weights: (C,) class weights α.
    Returns:
        A scalar tensor. Computed in float32 even under autocast.
    """
    if logits.shape != target.shape:
        raise InputError(f"loss: logits {tuple(logits.shape)} and target "
                         f"{tuple(target.shape)} differ in shape")
    if logits.ndim != 4 or weights.shape != (logits.shape[1],):
        raise InputError(f"loss: expected (B, C, h, w) inputs and (C,) weights, got "
                         f"{tuple(logits.shape)} and {tuple(weights.shape)}")
    log_p = F.log_softmax(logits.float(), dim=1)
    alpha = weights.to(log_p).view(1, -1, 1, 1)
    per_pixel = -(alpha * target.float() * log_p).sum(dim=1)
    return per_pixel.mean()


class KaliCalibLoss(nn.Module):
    """The loss as a module, holding α for ``n_channels`` classes (background last)."""

    def __init__(self, n_channels: int, keypoint_weight: float = PAPER_KEYPOINT_WEIGHT,
                 background_weight: float = 1.0):
        super().__init__()
        self.register_buffer("weights", class_weights(n_channels, keypoint_weight,
                                                      background_weight), persistent=False)

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return weighted_soft_cross_entropy(logits, target, self.weights)
