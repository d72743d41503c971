"""The paper's training augmentations (§3.6, §4.1): flip, colour jitter, normalisation.

Each is a switch of :class:`AugmentConfig` so the ablation can turn it off. Randomness comes
only from the ``numpy.random.Generator`` passed in, so an augmented item is a pure function
of its seed.

- Horizontal flip (p = 0.5): the image is mirrored (``cv2.flip``) and the camera replaced by
  :meth:`Camera.flipped`, the camera of the mirrored image looking at the mirrored court.
  Projecting the grid with it yields the keypoint labels already permuted by
  ``grid.mirror_permutation`` (rows reversed, rims swapped).
- Colour jitter: albumentations' ``ColorJitter`` (brightness 0.7, contrast 0.5, saturation
  0.5, hue 0.5 — the paper's torchvision parameters).
- Style randomisation (``style``, off in the paper's recipe): channel shuffle, grey, gamma,
  blur, sensor noise and JPEG (albumentations), each with a small probability — the colours
  and textures of unseen arenas are what a synthetic-only model fails on, and the lines'
  geometry survives all of these.
- ImageNet normalisation of RGB in [0, 1] (:mod:`kalicalib.network.inputs`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera
from ..court import FIBA, CourtSpec
from ..errors import check_config, optional_import


@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentations; ``AugmentConfig(False, False)`` gives clean frames."""

    flip: bool = True
    color_jitter: bool = True
    normalize: bool = True
    flip_probability: float = 0.5
    brightness: float = 0.7
    contrast: float = 0.5
    saturation: float = 0.5
    hue: float = 0.5
    style: bool = False

    def __post_init__(self):
        check_config([
            (0 <= self.flip_probability <= 1,
             f"flip_probability must be in [0, 1], got {self.flip_probability}"),
            (min(self.brightness, self.contrast, self.saturation) >= 0 and 0 <= self.hue <= 0.5,
             "brightness, contrast, saturation must be ≥ 0 and hue in [0, 0.5], got "
             f"{self.brightness}, {self.contrast}, {self.saturation}, {self.hue}"),
        ], "augment")


NO_AUGMENT = AugmentConfig(flip=False, color_jitter=False)


def flip_frame(image: np.ndarray, camera: Camera,
               court: CourtSpec = FIBA) -> tuple[np.ndarray, Camera]:
    """Mirror an (H, W, 3) image left–right with the camera that sees the mirrored court."""
    width = image.shape[1]
    return cv2.flip(image, 1), camera.flipped(court.length_cm, width)


class ColorJitter:
    """Seeded colour jitter of an RGB uint8 image (albumentations ``ColorJitter``)."""

    def __init__(self, config: AugmentConfig = AugmentConfig()):
        A = optional_import("albumentations", "albumentations>=2.0,<3")
        self._transform = A.ColorJitter(brightness=config.brightness, contrast=config.contrast,
                                        saturation=config.saturation, hue=config.hue, p=1.0)

    def __call__(self, image_rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(H, W, 3) RGB uint8 → jittered (H, W, 3) RGB uint8, drawn from ``rng``."""
        self._transform.set_random_seed(int(rng.integers(0, 2 ** 31 - 1)))
        return self._transform(image=image_rgb)["image"]


class StyleRandomizer:
    """Seeded appearance randomisation of an RGB uint8 image (albumentations)."""

    def __init__(self):
        A = optional_import("albumentations", "albumentations>=2.0,<3")
        self._transform = A.Compose([
            A.ChannelShuffle(p=0.25),
            A.ToGray(p=0.1),
            A.RandomGamma(gamma_limit=(60, 160), p=0.3),
            A.OneOf([A.GaussianBlur(blur_limit=(3, 5)), A.MotionBlur(blur_limit=(3, 7))], p=0.25),
            A.GaussNoise(std_range=(0.02, 0.08), p=0.25),
            A.ImageCompression(quality_range=(35, 90), p=0.25),
        ])

    def __call__(self, image_rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        self._transform.set_random_seed(int(rng.integers(0, 2 ** 31 - 1)))
        return self._transform(image=image_rgb)["image"]


class Augmenter:
    """Applies an :class:`AugmentConfig` to a BGR frame: flip, colour jitter, then style.

    Returns the RGB uint8 image and the (possibly flipped) camera; normalisation is left to
    :func:`~kalicalib.network.inputs.normalize_rgb` so that figures can show the jittered image.
    """

    def __init__(self, config: AugmentConfig = AugmentConfig()):
        self.config = config
        self._jitter = ColorJitter(config) if config.color_jitter else None
        self._style = StyleRandomizer() if config.style else None

    def __call__(self, image_bgr: np.ndarray, camera: Camera,
                 rng: np.random.Generator, court: CourtSpec = FIBA
                 ) -> tuple[np.ndarray, Camera, bool]:
        """Returns ``(image_rgb, camera, flipped)``; a flip mirrors ``court``."""
        do_flip = bool(rng.random() < self.config.flip_probability)  # drawn always: stable rng
        flipped = self.config.flip and do_flip
        if flipped:
            image_bgr, camera = flip_frame(image_bgr, camera, court)
        image_rgb = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB)
        if self._jitter is not None:
            image_rgb = self._jitter(image_rgb, rng)
        if self._style is not None:
            image_rgb = self._style(image_rgb, rng)
        return image_rgb, camera, flipped
