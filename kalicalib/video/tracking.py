"""Frame-to-frame image homography of a fixed-head camera: pyramidal Lucas–Kanade + RANSAC.

A broadcast camera pans, tilts and zooms about a fixed centre, so everything static in the
view — floor, boards, stands — moves by one homography between two frames (H&Z §8.4.2); the
players do not and are masked (``mask``) or rejected by RANSAC. Tracks are checked forward
and backward (Kalal et al. 2010) and re-detected when too few survive. Work is done on a
downscaled grey image; the homography returned is in full-resolution pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import check_config


@dataclass(frozen=True)
class TrackingConfig:
    width_px: int = 480  # frames wider than this are tracked downscaled to it
    max_corners: int = 200
    quality: float = 0.005
    min_distance_px: int = 7  # at tracking resolution
    window_px: int = 15
    levels: int = 3
    forward_backward_px: float = 0.7  # at tracking resolution
    ransac_px: float = 1.5  # at full resolution
    min_inliers: int = 25  # fewer: the view is lost
    min_inlier_ratio: float = 0.4
    redetect_below: int = 100  # re-detect corners when fewer tracks survive

    def __post_init__(self):
        check_config([(self.width_px >= 64, f"width_px must be ≥ 64, got {self.width_px}"),
                      (self.min_inliers >= 4, f"min_inliers must be ≥ 4, got {self.min_inliers}")],
                     "TrackingConfig")


@dataclass
class TrackStep:
    """One frame of tracking: ``homography`` maps previous-frame px → this frame's px."""

    homography: np.ndarray | None
    n_tracked: int
    n_inliers: int
    residual_px: float  # RMS of the inliers, full resolution

    @property
    def ok(self) -> bool:
        return self.homography is not None


class PlaneTracker:
    """Streaming tracker: :meth:`reset` on a frame, then :meth:`step` on each next frame."""

    def __init__(self, config: TrackingConfig = TrackingConfig()):
        self.config = config
        self.scale = 1.0
        self._grey = None
        self._points = None

    def _prepare(self, image_bgr: np.ndarray) -> np.ndarray:
        grey = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
        self.scale = min(1.0, self.config.width_px / grey.shape[1])
        if self.scale != 1:
            grey = cv2.resize(grey, None, fx=self.scale, fy=self.scale,
                              interpolation=cv2.INTER_AREA)
        return grey

    def _detect(self, grey: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        c = self.config
        if mask is not None:
            mask = cv2.resize(mask.astype(np.uint8), grey.shape[::-1],
                              interpolation=cv2.INTER_NEAREST)
        pts = cv2.goodFeaturesToTrack(grey, c.max_corners, c.quality, c.min_distance_px,
                                      mask=mask, blockSize=5)
        return np.empty((0, 1, 2), np.float32) if pts is None else pts.astype(np.float32)

    def reset(self, image_bgr: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Start from ``image_bgr``; ``mask`` (H, W) nonzero where points may be tracked."""
        self._grey = self._prepare(image_bgr)
        self._points = self._detect(self._grey, mask)

    def step(self, image_bgr: np.ndarray, mask: np.ndarray | None = None) -> TrackStep:
        """Track into the next frame; the tracker then stands on it."""
        c = self.config
        grey = self._prepare(image_bgr)
        prev_grey, prev = self._grey, self._points
        result = TrackStep(None, 0, 0, float("nan"))
        if prev is not None and len(prev) >= c.min_inliers:
            lk = dict(winSize=(c.window_px, c.window_px), maxLevel=c.levels,
                      criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03))
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev_grey, grey, prev, None, **lk)
            back, st2, _ = cv2.calcOpticalFlowPyrLK(grey, prev_grey, nxt, None, **lk)
            good = ((st.ravel() == 1) & (st2.ravel() == 1)
                    & (np.linalg.norm((back - prev).reshape(-1, 2), axis=1) < c.forward_backward_px))
            result = self._fit(prev.reshape(-1, 2)[good], nxt.reshape(-1, 2)[good])
            kept = nxt[good]
            if result.ok:
                kept = kept[self._inlier_mask]
        else:
            kept = np.empty((0, 1, 2), np.float32)
        if len(kept) < c.redetect_below:
            fresh = self._detect(grey, mask)
            kept = _merge(kept.reshape(-1, 1, 2), fresh, c.min_distance_px)
        self._grey, self._points = grey, kept.reshape(-1, 1, 2).astype(np.float32)
        return result

    def _fit(self, a: np.ndarray, b: np.ndarray) -> TrackStep:
        c = self.config
        if len(a) < c.min_inliers:
            return TrackStep(None, len(a), 0, float("nan"))
        s = 1.0 / self.scale
        H, inl = cv2.findHomography(a * s, b * s, cv2.RANSAC, c.ransac_px, maxIters=500,
                                    confidence=0.995)
        if H is None:
            return TrackStep(None, len(a), 0, float("nan"))
        inl = inl.ravel().astype(bool)
        self._inlier_mask = inl
        n = int(inl.sum())
        proj = cv2.perspectiveTransform((a[inl] * s).reshape(-1, 1, 2), H).reshape(-1, 2)
        rms = float(np.sqrt(np.mean(np.sum((proj - b[inl] * s) ** 2, axis=1)))) if n else np.nan
        if n < c.min_inliers or n < c.min_inlier_ratio * len(a):
            return TrackStep(None, len(a), n, rms)
        return TrackStep(H / H[2, 2], len(a), n, rms)


def _merge(kept: np.ndarray, fresh: np.ndarray, min_distance_px: float) -> np.ndarray:
    """``kept`` plus the ``fresh`` points at least ``min_distance_px`` from every kept one."""
    if len(kept) == 0 or len(fresh) == 0:
        return fresh if len(kept) == 0 else kept
    k, f = kept.reshape(-1, 2), fresh.reshape(-1, 2)
    d2 = ((f[:, None, :] - k[None, :, :]) ** 2).sum(-1).min(axis=1)
    return np.concatenate([kept, fresh[d2 >= min_distance_px ** 2]])
