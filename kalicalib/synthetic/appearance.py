"""Which appearance groups the renderer uses, and shared colour helpers.

Each flag switches one group off. Poses, arenas, players and per-frame photometry draw
from separate seeded streams, so e.g. switching players off leaves poses and arenas as they
were; flags inside one stream (say ``floor_logos``) may change that stream's later choices.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

FAMILIES = ("train", "holdout", "harsh")
HOLDOUT_FAMILIES = {
    "floor": "pale maple, dark walnut and grey-washed wood; teal, orange, purple, sky-blue paint",
    "lines": "cream, sky-blue, green, orange and pink lines, 3.5–4.5 cm wide",
    "apron": "a contrasting apron painted right up to the boundary line",
    "stands": "dark stands: near-black seats, sparse dimly lit spectators",
    "boards": "LED boards: bright gradients and bars, no lettering",
    "lighting": "a strong side-to-side gradient (one touchline in shadow)",
    "kits": "fluorescent kits",
}


@dataclass(frozen=True)
class AppearanceConfig:
    """Appearance groups of a synthetic frame; probabilities are per frame (or per arena).

    Floor: ``painted_areas`` (key, centre circle, three-point area), ``floor_logos`` (logos
    and text), ``distractor_lines`` (other sports), ``out_of_bounds`` (a coloured band).
    Surroundings: ``boards`` (advertising), ``stands`` (seats and crowd), ``backboards``
    (backboards, rims, supports), ``players`` (0–``max_players`` standing figures).
    Photometry: ``lighting`` (gradients, highlights), ``vignetting``, ``motion_blur``,
    ``noise``, ``jpeg``, ``score_bar``, ``lens_distortion`` (k1 in ``k1_range``).

    ``families`` picks the look of each group: ``"train"`` (what training draws),
    ``"holdout"`` (named families training never draws: :data:`HOLDOUT_FAMILIES`) or
    ``"harsh"`` (the held-out families beyond the training ranges: heavy blur, noise and
    compression, low light and colour casts, wide aprons, thin lines, broadcast graphics).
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
    families: str = "train"

    def __post_init__(self):
        if self.families not in FAMILIES:
            raise InputError(f"appearance families: one of {list(FAMILIES)}, got {self.families!r}")

    @property
    def holdout(self) -> bool:
        """Draw the held-out families (also under ``harsh``), never seen in training."""
        return self.families in ("holdout", "harsh")

    @property
    def harsh(self) -> bool:
        return self.families == "harsh"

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


HOLDOUT_WOODS_BGR = [(175, 215, 240), (45, 70, 105), (150, 160, 165)]
HOLDOUT_PAINTED_BGR = [(140, 130, 20), (30, 110, 230), (120, 40, 100), (210, 170, 110)]
HOLDOUT_LINES_BGR = [(200, 235, 250), (240, 200, 120), (90, 180, 90), (40, 120, 240),
                     (180, 110, 250)]


def palettes(appearance: AppearanceConfig) -> tuple[list, list]:
    """(wood tones, paint colours) of the floor family ``appearance`` asks for."""
    if appearance.holdout:
        return HOLDOUT_WOODS_BGR, HOLDOUT_PAINTED_BGR
    return WOODS_BGR, PAINTED_FLOORS_BGR
