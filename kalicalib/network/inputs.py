"""The network's input convention: RGB in [0, 1], standardised with the ImageNet statistics.

Training items and the registrar's inputs both come through :func:`normalize_rgb`; no torch
needed, so an onnxruntime-only install can prepare inputs.
"""

from __future__ import annotations

import numpy as np

IMAGENET_MEAN_RGB = (0.485, 0.456, 0.406)
IMAGENET_STD_RGB = (0.229, 0.224, 0.225)


def normalize_rgb(image_rgb: np.ndarray, imagenet: bool = True) -> np.ndarray:
    """(H, W, 3) RGB uint8 → (3, H, W) float32 in [0, 1], ImageNet-standardised if asked."""
    x = image_rgb.astype(np.float32) / 255.0
    if imagenet:
        x = (x - np.asarray(IMAGENET_MEAN_RGB, np.float32)) / np.asarray(IMAGENET_STD_RGB,
                                                                         np.float32)
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def denormalize_rgb(tensor_chw: np.ndarray, imagenet: bool = True) -> np.ndarray:
    """Inverse of :func:`normalize_rgb`: (3, H, W) float → (H, W, 3) RGB uint8 (for figures)."""
    x = np.asarray(tensor_chw, np.float32).transpose(1, 2, 0)
    if imagenet:
        x = x * np.asarray(IMAGENET_STD_RGB, np.float32) + np.asarray(IMAGENET_MEAN_RGB,
                                                                      np.float32)
    return np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8)
