"""Shot-cut detection: a frame whose content jumps against the recent frame-to-frame change.

The measure is the mean absolute difference of consecutive frames, downsampled to a thumbnail
(grey, and a coarse colour histogram so a cut between two views of the same floor still shows),
divided by the median of the previous ``window`` differences: a pan changes every frame a
little and keeps the ratio near 1, a cut is one spike. Causal, one thumbnail of state.
When the court-plane tracker has just lost the view the threshold is lowered
(``lost_ratio``): fast pans blur, but they do not break a fixed-head tracking.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import check_config


@dataclass(frozen=True)
class CutConfig:
    """Thresholds of :class:`CutDetector` (difference in grey levels 0–255)."""

    thumbnail: tuple[int, int] = (96, 54)
    window: int = 12  # previous differences the median is taken over
    ratio: float = 4.0  # a cut: difference ≥ ratio × recent median …
    lost_ratio: float = 2.0  # … or ≥ lost_ratio × median when the tracker lost the view
    min_difference: float = 6.0  # … and at least this many grey levels
    histogram_weight: float = 60.0  # grey levels per unit of histogram L1 distance
    min_gap: int = 3  # frames between two cuts at least

    def __post_init__(self):
        check_config([(self.window >= 2, f"window must be ≥ 2, got {self.window}"),
                      (self.ratio > self.lost_ratio >= 1, "need ratio > lost_ratio ≥ 1, got "
                       f"{self.ratio}, {self.lost_ratio}"),
                      (self.min_difference >= 0, "min_difference must be ≥ 0")], "CutConfig")


def thumbnail(image_bgr: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(grey thumbnail float32, normalised 4×4×4 colour histogram) of a BGR frame."""
    small = cv2.resize(image_bgr, size, interpolation=cv2.INTER_AREA)
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY).astype(np.float32)
    hist = cv2.calcHist([small], [0, 1, 2], None, [4, 4, 4], [0, 256] * 3).ravel()
    return grey, hist / max(1.0, hist.sum())


class CutDetector:
    """Streaming cut detector: :meth:`update` per frame → True when a new shot starts there."""

    def __init__(self, config: CutConfig = CutConfig()):
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._previous = None
        self._recent: deque = deque(maxlen=self.config.window)
        self._since_cut = 0
        self.last_score = 0.0

    def mark_cut(self) -> None:
        """Count the frame just fed as a cut: the state an uninterrupted stream has after
        detecting one there (a resumed run starting at a shot's first frame)."""
        self._recent.clear()
        self._since_cut = 0

    def difference(self, current) -> float:
        """Grey levels of change from the previous thumbnail (0 for the first frame)."""
        if self._previous is None:
            return 0.0
        grey, hist = current
        d_grey = float(np.abs(grey - self._previous[0]).mean())
        d_hist = float(np.abs(hist - self._previous[1]).sum())
        return d_grey + self.config.histogram_weight * d_hist

    def update(self, image_bgr: np.ndarray, tracking_lost: bool = False) -> bool:
        """Feed the next frame; True when it starts a new shot (never for the first frame)."""
        c = self.config
        current = thumbnail(image_bgr, c.thumbnail)
        d = self.difference(current)
        first = self._previous is None
        self._previous = current
        self._since_cut += 1
        if first:
            return False
        base = float(np.median(self._recent)) if len(self._recent) >= 2 else d
        self.last_score = d / max(base, 0.5)
        threshold = c.lost_ratio if tracking_lost else c.ratio
        cut = (self._since_cut > c.min_gap and d >= c.min_difference
               and (len(self._recent) < 2 or self.last_score >= threshold))
        if cut:
            self._recent.clear()  # the new shot's motion is its own
            self._since_cut = 0
        else:
            self._recent.append(d)
        return cut
