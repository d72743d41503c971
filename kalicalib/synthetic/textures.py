"""Textures of the arena's surroundings: advertising boards and crowded stands."""

from __future__ import annotations

import cv2
import numpy as np

from .appearance import jitter, random_colour
from .floor import WORDS

SKINS_BGR = [(60, 90, 140), (90, 130, 190), (120, 160, 215), (40, 60, 95), (140, 180, 230)]
CLOTHES_BGR = [(30, 30, 30), (230, 230, 230), (40, 40, 160), (150, 60, 20), (60, 120, 60),
               (40, 160, 220), (120, 120, 120), (90, 40, 110)]


def board_texture(rng: np.random.Generator) -> np.ndarray:
    """A strip of sponsor panels, 2.5 cm/px, 40 m × 0.9 m."""
    h, w = 36, 1600
    strip = np.zeros((h, w, 3), np.uint8)
    x = 0
    while x < w:
        n = int(rng.integers(100, 240))
        colour = random_colour(rng, value=(0.3, 1.0))
        strip[:, x:x + n] = colour
        text = str(rng.choice(WORDS))
        ink = (255, 255, 255) if sum(colour) < 380 else (20, 20, 20)
        scale = rng.uniform(0.7, 1.0)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_DUPLEX, scale, 2)
        cv2.putText(strip, text, (x + max(2, (n - tw) // 2), (h + th) // 2),
                    cv2.FONT_HERSHEY_DUPLEX, scale, ink, 2, cv2.LINE_AA)
        x += n
    return strip


def led_board_texture(rng: np.random.Generator) -> np.ndarray:
    """A held-out board family: bright LED panels of gradients and bars, no lettering."""
    h, w = 36, 1600
    strip = np.zeros((h, w, 3), np.uint8)
    x = 0
    while x < w:
        n = min(int(rng.integers(160, 400)), w - x)
        a = np.array(random_colour(rng, value=(0.8, 1.0)), np.float32)
        b = np.array(random_colour(rng, value=(0.6, 1.0)), np.float32)
        t = np.linspace(0, 1, n, dtype=np.float32)[None, :, None]
        strip[:, x:x + n] = (a * (1 - t) + b * t).astype(np.uint8)
        for _ in range(int(rng.integers(1, 4))):  # bars across the panel
            y0 = int(rng.integers(0, h - 6))
            strip[y0:y0 + int(rng.integers(3, 8)), x:x + n] = random_colour(rng, value=(0.9, 1))
        x += n
    return strip


def crowd_texture(rng: np.random.Generator, team_bgr, dark: bool = False) -> np.ndarray:
    """Rows of seats with spectators, 5 cm/px; seat pitch 50 cm × 85 cm along the slope.

    ``dark``: the held-out family of near-black stands with sparse, dimly lit spectators.
    """
    rows, cols, tw, th = 24, 110, 10, 17
    seat = jitter(random_colour(rng, saturation=(0.2, 0.9),
                                value=(0.02, 0.1) if dark else (0.15, 0.6)), rng, 10)
    palette = np.array(CLOTHES_BGR + [team_bgr[0], team_bgr[1]] * 2, np.float32)
    clothes = palette[rng.integers(len(palette), size=(rows, cols))]
    clothes += rng.normal(0, 18, clothes.shape).astype(np.float32)
    skins = np.array(SKINS_BGR, np.float32)[rng.integers(len(SKINS_BGR), size=(rows, cols))]
    if dark:
        clothes *= 0.45
        skins *= 0.45
    occupied = (rng.uniform(size=(rows, cols)) < (rng.uniform(0.15, 0.45) if dark else
                                                    rng.uniform(0.45, 0.95))).astype(np.float32)
    aisle = int(rng.integers(14, 30))
    occupied[:, ::aisle] = 0  # stairs between the blocks of seats
    yy, xx = np.mgrid[0:th, 0:tw]
    head = (((xx - 4.5) ** 2 + (yy - 4.0) ** 2) < 7.0).astype(np.uint8)
    body = ((np.abs(xx - 4.5) < 4.0) & (yy >= 6) & (yy < 15)).astype(np.uint8)

    def up(a):
        return np.repeat(np.repeat(a, th, axis=0), tw, axis=1)

    occ = up(occupied.astype(np.uint8))
    img = np.empty((rows * th, cols * tw, 3), np.uint8)
    img[:] = seat
    img[::th] = (np.asarray(seat) * 0.6).astype(np.uint8)  # row edges
    cv2.copyTo(up(np.clip(clothes, 0, 255).astype(np.uint8)), np.tile(body, (rows, cols)) * occ, img)
    cv2.copyTo(up(skins.astype(np.uint8)), np.tile(head, (rows, cols)) * occ, img)
    img[:, ::aisle * tw] = (np.asarray(seat) * 0.75).astype(np.uint8)
    for r in range(rows):  # spectators do not sit on a perfect grid
        band = img[r * th:(r + 1) * th]
        band[:] = np.roll(band, int(rng.integers(-3, 4)), axis=1)
    return np.ascontiguousarray(img[::-1])  # row 0 = top of the stand
