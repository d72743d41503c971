"""Following the court from frame to frame within a shot.

With a court homography ``T`` of the previous frame, the next one is predicted at constant
image velocity (a broadcast head accelerates slowly: at 25 frames/s the prediction is off by
a few px) and locked onto the painted lines (:mod:`.lines`); when that fails the feature
tracker's motion (:mod:`.tracking`) is tried instead. Without a court homography yet (no
keyframe registered in this chain) only the feature tracker runs. Each step returns the
image motion ``G`` (previous frame px → this frame px) that the keyframe fusion chains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..court import FIBA, CourtSpec
from .lines import LineFit, LineTrackConfig, LineTracker
from .tracking import PlaneTracker, TrackingConfig


@dataclass
class FollowStep:
    motion: np.ndarray | None  # previous frame px → this frame px; None: the view was lost
    alignment: float  # line alignment of the court homography (NaN without one)
    how: str  # "lines", "features+lines", "features", "locked" (chain restarts) or "lost"
    # ("features+lines": the feature tracker's motion predicted, the lines corrected)


class CourtFollower:
    """Streaming: :meth:`start` on a shot's first frame, :meth:`step` on each next one,
    :meth:`anchor` when a keyframe gives a court homography."""

    def __init__(self, court: CourtSpec = FIBA, lines: LineTrackConfig = LineTrackConfig(),
                 tracking: TrackingConfig = TrackingConfig()):
        self.lines = LineTracker(court, lines)
        self.features = PlaneTracker(tracking)
        self.T = self._T_prev = None
        self._previous_image = None
        self._features_on = False  # whether the feature tracker stands on the last frame
        self._mask = None
        self._locked = False  # the followed view sits on the painted lines
        self.followed = None  # the followed court homography a keyframe was judged against

    def start(self, image_bgr: np.ndarray) -> None:
        self.T = self._T_prev = None
        self._locked = False
        self._previous_image = image_bgr
        self.features.reset(image_bgr)
        self._features_on = True

    def anchor(self, image_bgr: np.ndarray, H: np.ndarray, force: bool = False
               ) -> tuple[float, float]:
        """Offer a keyframe's court homography; it is followed from now on when it aligns
        with the painted lines at least as well as the followed one (or there is none), or
        when ``force`` (a person's correction).

        Returns the line alignment of the keyframe's H and of the followed one (NaN when
        nothing was followed): the evidence that judges a keyframe.
        """
        H = H / H[2, 2]
        search = self.lines.search(image_bgr)
        score_H = search.score(H, every=2)[0]
        score_T = float("nan") if self.T is None else search.score(self.T, every=2)[0]
        self.followed = self.T  # what the keyframe is judged against
        if self.T is None or score_H >= score_T or force:
            # the frame-to-frame image motion is the camera's whatever the court registration
            # (T and H differ by a court-side transform): it carries over to the new anchor
            velocity = (None if self.T is None or self._T_prev is None
                        else self.T @ np.linalg.inv(self._T_prev))
            self.T = H
            self._T_prev = None if velocity is None else np.linalg.inv(velocity) @ H
            self._locked = score_H >= self.lines.config.min_alignment
        return score_H, score_T

    def step(self, image_bgr: np.ndarray, mask: np.ndarray | None = None) -> FollowStep:
        """Follow into the next frame; ``mask`` (H, W) zero over players (optional)."""
        self._mask = mask
        if self.T is None:
            return self._features_only(image_bgr)
        velocity = np.eye(3) if self._T_prev is None else self.T @ np.linalg.inv(self._T_prev)
        search = self.lines.search(image_bgr)
        fit = self.lines.correct(image_bgr, velocity @ self.T, search, mask)
        how, features_used = "lines", False
        # lines of one direction do not see the motion along them: the prediction's
        # velocity would carry on there unchecked, so the feature tracker predicts instead
        degenerate = fit.ok and fit.conditioning < self.lines.config.min_conditioning
        if not self._good(fit) or degenerate:
            features_used = True
            motion = self._feature_motion(image_bgr)
            if motion is not None:
                other = self.lines.correct(image_bgr, motion @ self.T, search, mask)
                if other.ok and (other.alignment > fit.alignment
                                 or degenerate and self._good(other)):
                    fit, how = other, "features+lines"
        self._previous_image = image_bgr
        self._features_on = features_used  # else the feature tracker is a frame behind
        if not fit.ok or fit.alignment < 0.5 * self.lines.config.min_alignment:
            self.T = self._T_prev = None
            self._locked = False
            return FollowStep(None, fit.alignment if fit.ok else 0.0, "lost")
        G = fit.H @ np.linalg.inv(self.T)
        self._T_prev, self.T = self.T, fit.H
        locked = fit.alignment >= self.lines.config.min_alignment
        if locked and not self._locked:
            # the view was just pulled onto the lines from a poor anchor: that correction is
            # no image motion, so the chain restarts here (with T as its first evidence)
            self._locked = True
            return FollowStep(None, fit.alignment, "locked")
        self._locked = locked
        return FollowStep(G / G[2, 2], fit.alignment, how)

    def _good(self, fit: LineFit) -> bool:
        return fit.ok and fit.alignment >= self.lines.config.min_alignment

    def _feature_motion(self, image_bgr: np.ndarray) -> np.ndarray | None:
        if not self._features_on:
            self.features.reset(self._previous_image, self._mask)
        step = self.features.step(image_bgr, self._mask)
        self._features_on = True
        return step.homography

    def _features_only(self, image_bgr: np.ndarray) -> FollowStep:
        motion = self._feature_motion(image_bgr)
        self._previous_image = image_bgr
        return FollowStep(motion, float("nan"), "features" if motion is not None else "lost")
