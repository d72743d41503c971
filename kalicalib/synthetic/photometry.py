"""Photometric effects of a broadcast camera, applied to a rendered BGR uint8 image.

Lighting (low-frequency gain and highlights) and vignetting act as one gain field built at
1/8 resolution; then motion blur, sensor noise, an optional score bar and JPEG artefacts.
Video shots hold every choice but the noise pattern (:class:`HeldPhotometry`), so they do
not flicker.
Lens distortion is geometric and lives in :mod:`kalicalib.synthetic.lens`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .appearance import AppearanceConfig, random_colour

_FIELD_STEP = 8
_NOISE_PAD = 64


@lru_cache(maxsize=8)
def _radius2(w: int, h: int) -> np.ndarray:
    """Squared distance to the image centre, normalised to 1 at the corners (1/8 scale)."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return ((xs - (w - 1) / 2) ** 2 + (ys - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2 + 1e-9)


def gain_and_offset(rng: np.random.Generator, size: tuple[int, int],
                    appearance: AppearanceConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """(H, W, 3) uint8 gain (×128) and additive highlight fields, or None when both are off."""
    if not (appearance.lighting or appearance.vignetting):
        return None
    w, h = size
    sw, sh = max(2, w // _FIELD_STEP), max(2, h // _FIELD_STEP)
    gain = np.ones((sh, sw), np.float32)
    add = np.zeros((sh, sw), np.float32)
    if appearance.lighting:
        coarse = rng.uniform(1 - 0.25, 1 + 0.15, (3, 4)).astype(np.float32)
        gain *= cv2.resize(coarse, (sw, sh), interpolation=cv2.INTER_CUBIC)
        gain *= np.float32(rng.uniform(0.75, 1.2))
        if appearance.holdout:  # held-out family: one side of the image in shadow
            lo, hi = sorted(rng.uniform([0.5, 1.1], [0.7, 1.3]))
            ramp = np.linspace(lo, hi, sw, dtype=np.float32)
            gain *= ramp[::-1] if rng.uniform() < 0.5 else ramp
        if appearance.harsh:  # low light
            gain *= np.float32(rng.uniform(0.35, 0.6))
        ys, xs = np.mgrid[0:sh, 0:sw].astype(np.float32)
        for _ in range(int(rng.integers(0, 5))):  # reflections of ceiling lights
            cx, cy = rng.uniform(0, sw), rng.uniform(0, sh * 0.8)
            rx, ry = rng.uniform(1.5, 6), rng.uniform(4, 14)
            add += np.float32(rng.uniform(15, 50)) * np.exp(
                -(((xs - cx) / rx) ** 2 + ((ys - cy) / ry) ** 2))
    if appearance.vignetting:
        gain *= 1 - np.float32(rng.uniform(0.0, 0.35)) * _radius2(sw, sh)

    def up(field, alpha):
        small = cv2.convertScaleAbs(field, alpha=alpha)
        return cv2.resize(cv2.merge([small] * 3), (w, h), interpolation=cv2.INTER_LINEAR)

    return up(gain, 128.0), (up(add, 1.0) if add.max() >= 0.5 else None)


@lru_cache(maxsize=12)
def _noise_tiles(w: int, h: int, sigma: int) -> tuple[np.ndarray, np.ndarray]:
    """Fixed (positive, negative) parts of a Gaussian field of ``sigma``, uint8, (h+pad, w+pad, 3).

    Luma noise: the same value in all three channels.
    """
    rng = np.random.default_rng(20220601 + sigma)
    field = rng.standard_normal((h + _NOISE_PAD, w + _NOISE_PAD), dtype=np.float32) * sigma
    pos, neg = cv2.convertScaleAbs(np.maximum(field, 0)), cv2.convertScaleAbs(np.maximum(-field, 0))
    return cv2.merge([pos] * 3), cv2.merge([neg] * 3)


def _gain(image: np.ndarray, fields) -> np.ndarray:
    """``image`` through the (gain ×128, highlights) fields of :func:`gain_and_offset`."""
    if fields is None:
        return image
    gain3, add3 = fields
    image = cv2.multiply(image, gain3, scale=1.0 / 128.0)
    return cv2.add(image, add3) if add3 is not None else image


def _noise(image: np.ndarray, dx: int, dy: int, sigma: int) -> np.ndarray:
    """Luma noise of ``sigma``: the window at (dx, dy) of the fixed field."""
    h, w = image.shape[:2]
    pos, neg = _noise_tiles(w, h, sigma)
    window = np.s_[dy:dy + h, dx:dx + w]
    return cv2.subtract(cv2.add(image, pos[window]), neg[window])


def _cast(image: np.ndarray, gains) -> np.ndarray:
    """A colour cast: per-channel gains (B, G, R)."""
    return cv2.merge([cv2.convertScaleAbs(c, alpha=float(g))
                      for c, g in zip(cv2.split(image), gains)])


def apply_photometry(image: np.ndarray, rng: np.random.Generator,
                     appearance: AppearanceConfig) -> tuple[np.ndarray, int]:
    """Lighting, vignetting, motion blur, noise; returns (image, blur length in px).

    Works in saturating uint8 arithmetic (one pass per effect); the noise is a window of a
    fixed Gaussian field at a random offset, so it costs no random draws per pixel.
    """
    h, w = image.shape[:2]
    fields = gain_and_offset(rng, (w, h), appearance)
    blur = 0
    harsh = appearance.harsh
    if appearance.motion_blur and rng.uniform() < (0.8 if harsh else 0.3):
        length = rng.uniform(6, 14) if harsh else rng.uniform(2, 7)
        blur = max(2, int(round(length * w / 960)))  # the same smear at any size
        image = cv2.blur(image, (blur, 1 + int(rng.uniform() < 0.3)))
    image = _gain(image, fields)
    if appearance.noise:
        dx, dy = (int(v) for v in rng.integers(0, _NOISE_PAD, 2))
        image = _noise(image, dx, dy, int(rng.integers(6, 13) if harsh else rng.integers(1, 6)))
    if harsh:
        image = _cast(image, rng.uniform(0.7, 1.3, 3))
    return image, blur


@dataclass(frozen=True, eq=False)
class HeldPhotometry:
    """Photometry held constant over many frames (a video shot): lighting and vignetting
    fields (:func:`gain_and_offset`), the noise level (σ in grey levels, 0 = none) and the
    colour cast (``harsh``); only the noise pattern is redrawn per frame."""

    fields: tuple | None
    noise_sigma: int
    cast: tuple[float, float, float] | None


def sample_held_photometry(rng: np.random.Generator, size: tuple[int, int],
                           appearance: AppearanceConfig) -> HeldPhotometry:
    """The held photometry of one shot at ``size`` (W, H), drawn as :func:`apply_photometry`
    draws its per-frame choices (motion blur is left to the caller: it follows the motion)."""
    harsh = appearance.harsh
    fields = gain_and_offset(rng, size, appearance)
    sigma = int(rng.integers(6, 13) if harsh else rng.integers(1, 6)) if appearance.noise else 0
    cast = tuple(float(g) for g in rng.uniform(0.7, 1.3, 3)) if harsh else None
    return HeldPhotometry(fields, sigma, cast)


def apply_held_photometry(image: np.ndarray, rng: np.random.Generator, held: HeldPhotometry,
                          blur_px: int = 0) -> np.ndarray:
    """``held`` applied to one frame: a horizontal motion blur of ``blur_px`` px (≥ 2 to
    blur), the held gain, a fresh noise window drawn from ``rng``, the held cast."""
    if blur_px >= 2:
        image = cv2.blur(image, (int(blur_px), 1))
    image = _gain(image, held.fields)
    if held.noise_sigma:
        dx, dy = (int(v) for v in rng.integers(0, _NOISE_PAD, 2))
        image = _noise(image, dx, dy, held.noise_sigma)
    return _cast(image, held.cast) if held.cast is not None else image


def draw_score_bar(image: np.ndarray, mask: np.ndarray, rng: np.random.Generator,
                   team_bgr) -> None:
    """A broadcast score bar (teams, score, clock) in a corner; marks it in ``mask``."""
    h, w = image.shape[:2]
    bw, bh = int(w * rng.uniform(0.28, 0.4)), max(8, int(h * rng.uniform(0.045, 0.07)))
    x0 = int(w * 0.03) if rng.uniform() < 0.7 else w - bw - int(w * 0.03)
    y0 = int(h * 0.04) if rng.uniform() < 0.5 else h - bh - int(h * 0.05)
    bar = np.s_[y0:y0 + bh, x0:x0 + bw]
    image[bar] = random_colour(rng, saturation=(0.0, 0.6), value=(0.05, 0.3))
    seg = bw // 4
    texts = ["".join(rng.choice(list("ABCDEFGHLMNPRSTV"), 3)), str(rng.integers(0, 110)),
             "".join(rng.choice(list("ABCDEFGHLMNPRSTV"), 3)), str(rng.integers(0, 110))]
    (tw, _), _ = cv2.getTextSize("WWW", cv2.FONT_HERSHEY_SIMPLEX, 1.0, 2)
    scale = min(bh / 30.0, 0.7 * seg / tw)  # the widest text fits its quarter of the bar
    for i, text in enumerate(texts):
        cell = np.s_[y0:y0 + bh, x0 + i * seg:x0 + i * seg + max(2, bh // 6)]
        image[cell] = team_bgr[i // 2]
        cv2.putText(image, text, (x0 + i * seg + bh // 4, y0 + int(bh * 0.75)),
                    cv2.FONT_HERSHEY_SIMPLEX, scale, (240, 240, 240), max(1, int(scale * 1.5)),
                    cv2.LINE_AA)
    mask[bar] = 255


def jpeg(image: np.ndarray, rng: np.random.Generator, harsh: bool = False) -> np.ndarray:
    """Re-encode as JPEG at a random quality (35–90; ``harsh``: 12–35)."""
    quality = int(rng.integers(12, 36) if harsh else rng.integers(35, 91))
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else image


def draw_broadcast_graphics(image: np.ndarray, mask: np.ndarray, rng: np.random.Generator
                            ) -> None:
    """A lower-third banner and a channel logo (the harsh family); marks them in ``mask``."""
    h, w = image.shape[:2]
    y0, y1 = int(h * rng.uniform(0.72, 0.8)), int(h * rng.uniform(0.86, 0.93))
    x0, x1 = int(w * rng.uniform(0.03, 0.12)), int(w * rng.uniform(0.6, 0.9))
    image[y0:y1, x0:x1] = random_colour(rng, saturation=(0.3, 0.9), value=(0.2, 0.6))
    cv2.putText(image, " ".join(rng.choice(list("ABCDEFGHLMNPRSTV"), 8)),
                (x0 + 10, y1 - max(4, (y1 - y0) // 3)), cv2.FONT_HERSHEY_SIMPLEX,
                (y1 - y0) / 45.0, (240, 240, 240), 2, cv2.LINE_AA)
    mask[y0:y1, x0:x1] = 255
    r = max(6, int(h * 0.05))
    cx, cy = w - 2 * r - int(w * 0.02), 2 * r
    cv2.circle(image, (cx, cy), r, random_colour(rng, value=(0.8, 1.0)), -1, cv2.LINE_AA)
    mask[cy - r:cy + r, cx - r:cx + r] = 255
