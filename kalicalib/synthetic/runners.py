"""The players of a synthetic sequence: each a look and a sway around the moving play point."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..court import CourtSpec
from .appearance import jitter
from .scene import Player
from .textures import SKINS_BGR


@dataclass(frozen=True, eq=False)
class Runner:
    """A player's look and how he moves around the play point: a formation ``offset_cm``
    (2,) plus two sways of ``sway_cm`` (2 waves, x y) with ``period_s`` (2,) and ``phase``."""

    look: Player
    offset_cm: np.ndarray
    sway_cm: np.ndarray
    period_s: np.ndarray
    phase: np.ndarray

    def at(self, play_cm: np.ndarray, t: float, court: CourtSpec) -> Player:
        """The player at time ``t`` s when the play is at ``play_cm`` (2,)."""
        wave = np.sin(2 * np.pi * t / self.period_s[:, None] + self.phase)
        foot = soft_clip(play_cm + self.offset_cm + (self.sway_cm * wave).sum(axis=0),
                         np.array([-100.0, -80.0]),
                         np.array([court.length_cm + 100.0, court.width_cm + 80.0]))
        step = 0.5 + 0.5 * abs(np.sin(2 * np.pi * 1.6 * t + self.phase[0, 0]))
        return replace(self.look, foot_cm=foot, stride_cm=self.look.stride_cm * step)


def soft_clip(v: np.ndarray, lo: np.ndarray, hi: np.ndarray, soft: float = 150.0) -> np.ndarray:
    """``v`` unchanged inside [lo + soft, hi - soft], smoothly saturating toward lo and hi."""
    a, b = lo + soft, hi - soft
    return np.where(v < a, a + soft * np.tanh((v - a) / soft),
                    np.where(v > b, b + soft * np.tanh((v - b) / soft), v))


def cast_players(rng: np.random.Generator, team_bgr, n: int) -> list[Runner]:
    """``n`` players (the last a referee when n > 4) spread around the play point."""
    runners = []
    for i in range(n):
        referee = i == n - 1 and n > 4
        look = Player(np.zeros(2), rng.uniform(180, 215),
                      jitter((60, 60, 60) if referee else team_bgr[i % 2], rng, 12),
                      SKINS_BGR[rng.integers(len(SKINS_BGR))],
                      jitter((25, 25, 25) if rng.uniform() < 0.6 else (230, 230, 230), rng),
                      rng.uniform(20, 45), rng.uniform(0, 1), jitter((20, 20, 25), rng, 15),
                      int(rng.integers(0, 100)))
        runners.append(Runner(look, rng.normal(0, [350, 300]), rng.uniform(40, 160, (2, 2)),
                               rng.uniform(2.5, 7.0, 2), rng.uniform(0, 2 * np.pi, (2, 2))))
    return runners
