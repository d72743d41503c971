"""Which appearance groups the renderer uses, and shared colour helpers.

Each flag switches one group off. Poses, arenas, players and per-frame photometry draw
from separate seeded streams, so e.g. switching players off leaves poses and arenas as they
were; flags inside one stream (say ``floor_logos``) may change that stream's later choices.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AppearanceConfig:
    """Appearance groups of a synthetic frame; probabilities are per frame (or per arena).

    Floor: ``painted_areas`` (key, centre circle, three-point area), ``floor_logos`` (logos
    and text), ``distractor_lines`` (other sports), ``out_of_bounds`` (a coloured band).
    Surroundings: ``boards`` (advertising), ``stands`` (seats and crowd), ``backboards``
    (backboards, rims, supports), ``players`` (0–``max_players`` standing figures).
    Photometry: ``lighting`` (gradients, highlights), ``vignetting``, ``motion_blur``,
    ``noise``, ``jpeg``, ``score_bar``, ``lens_distortion`` (k1 in ``k1_range``).
    """

    painted_areas: bool = True
    floor_logos: bool = True
    distractor_lines: bool = True
    out_of_bounds: bool = True
    boards: bool = True
    stands: bool = True
    backboards: bool = True
    players: bool = True
    max_players: int = 12
    lighting: bool = True
    vignetting: bool = True
    motion_blur: bool = True
    noise: bool = True
    jpeg: bool = True
    score_bar: bool = True
    lens_distortion: bool = True
    lens_distortion_probability: float = 0.5
    k1_range: tuple[float, float] = (-0.12, -0.05)

    @classmethod
    def plain(cls) -> "AppearanceConfig":
        """Every optional group off: a wood floor with court lines only."""
        return cls(painted_areas=False, floor_logos=False, distractor_lines=False,
                   out_of_bounds=False, boards=False, stands=False, backboards=False,
                   players=False, lighting=False, vignetting=False, motion_blur=False,
                   noise=False, jpeg=False, score_bar=False, lens_distortion=False)


def luminance(bgr) -> float:
    """Rec. 601 luma of a BGR colour (0–255)."""
    b, g, r = (float(c) for c in bgr)
    return 0.114 * b + 0.587 * g + 0.299 * r


def random_colour(rng: np.random.Generator, saturation=(0.4, 1.0), value=(0.3, 1.0)) -> tuple:
    """A random BGR colour (ints 0–255) from HSV ranges."""
    h = rng.uniform(0, 1)
    s = rng.uniform(*saturation)
    v = rng.uniform(*value)
    r, g, b = colorsys.hsv_to_rgb(h, s, v)
    return (int(255 * b), int(255 * g), int(255 * r))


def jitter(colour, rng: np.random.Generator, amount: float = 15.0) -> tuple:
    """``colour`` with each channel moved by up to ±``amount``."""
    return tuple(int(np.clip(c + rng.uniform(-amount, amount), 0, 255)) for c in colour)


WOODS_BGR = [(120, 170, 215), (95, 150, 205), (80, 130, 190), (110, 160, 200), (70, 110, 160),
             (140, 185, 225)]
PAINTED_FLOORS_BGR = [(150, 90, 40), (70, 120, 60), (110, 110, 110), (60, 60, 150),
                      (140, 120, 60), (40, 40, 40), (90, 140, 170)]
