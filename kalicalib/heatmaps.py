"""The heatmap grid: how heatmap cells relate to input pixels.

The network outputs heatmaps at 1/``stride`` of the input (stride 4). Heatmap cell ``j``
covers input pixels ``stride·j … stride·j + stride − 1``, so its centre is input pixel
``stride·j + (stride − 1) / 2`` (OpenCV pixel centres at integers). Targets and the keypoint
decoder both go through these two functions, so they cannot disagree by half a pixel.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError

HEATMAP_STRIDE = 4


def image_to_heatmap_px(points_px, stride: int = HEATMAP_STRIDE) -> np.ndarray:
    """(N, 2) input-image pixels → (N, 2) heatmap coordinates."""
    return (np.asarray(points_px, float) - (stride - 1) / 2) / stride


def heatmap_to_image_px(points_hm, stride: int = HEATMAP_STRIDE) -> np.ndarray:
    """(N, 2) heatmap coordinates → (N, 2) input-image pixels."""
    return np.asarray(points_hm, float) * stride + (stride - 1) / 2


def heatmap_size(image_size: tuple[int, int], stride: int = HEATMAP_STRIDE) -> tuple[int, int]:
    """(width, height) of the heatmaps for an input of ``image_size`` (must divide by stride)."""
    w, h = image_size
    if w % stride or h % stride:
        raise InputError(f"input size {w}x{h} is not a multiple of the heatmap stride {stride}")
    return w // stride, h // stride
