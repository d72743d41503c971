"""Zoomed views of labelled frames: tighter crops whose cameras are exact.

A frame whose camera is known (a real label, a confirmed pseudo-label) labels every crop of
it too: the crop's camera is ``(A K, R, T, kc)`` with ``A`` the crop's scale + translation
(:meth:`~kalicalib.camera.Camera.transformed`). Self-training can only keep the frames the
model already registers, and in an unseen look those are the wide views; tighter views cut
from them are labelled tight zooms of that look (``kalicalib adapt --zoom-share``; measured
in docs/ADAPT.md: it did not help there, so it is off by default).

The zoom is relative to the frame (1 = the whole frame) and the crop window always lies
inside the image, so no view has an empty border. A network that reads 480×272 loses no
detail up to a zoom of 2 on 960×540 frames, 4 on 1920×1080.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera, crop_scale_matrix
from ..court import CourtSpec
from ..errors import check_config
from ..views import cut_view
from .base import DerivedFrames, Frame, FrameSource

_CENTRE_TRIES = 64  # court points drawn to find one that the frame shows


@dataclass(frozen=True)
class ZoomConfig:
    """``share`` of the items are cut into a view zoomed by a factor drawn uniformly from
    ``zoom_range`` (relative to the frame); the rest pass unchanged."""

    share: float = 0.5
    zoom_range: tuple[float, float] = (1.0, 2.5)

    def __post_init__(self):
        lo, hi = self.zoom_range
        check_config([(0 <= self.share <= 1, f"share must lie in [0, 1], got {self.share}"),
                      (1 <= lo <= hi, f"zoom_range must satisfy 1 ≤ low ≤ high, got "
                                      f"{self.zoom_range}")], "ZoomConfig")


def sample_zoom_matrix(camera: Camera, court: CourtSpec, rng: np.random.Generator,
                       zoom_range: tuple[float, float]) -> np.ndarray | None:
    """(3, 3) pixel map of a random zoomed view of ``camera``'s image, or None when no
    drawn court point lies in the image.

    The view is centred on the image of a random court point (within ``camera.image_size``)
    as far as the window, ``1 / zoom`` of the image on each axis, stays inside the image.
    """
    w, h = camera.image_size
    zoom = float(rng.uniform(*zoom_range))
    points = rng.uniform([0.0, 0.0], [court.length_cm, court.width_cm], (_CENTRE_TRIES, 2))
    px, ok = camera.court_to_image(points)
    with np.errstate(invalid="ignore"):
        ok &= (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
    if not ok.any():
        return None
    u, v = px[np.argmax(ok)]
    window_w, window_h = w / zoom, h / zoom
    x0 = float(np.clip(u - window_w / 2, 0.0, w - window_w))
    y0 = float(np.clip(v - window_h / 2, 0.0, h - window_h))
    return crop_scale_matrix(x0, y0, zoom)


class ZoomedViews(DerivedFrames):
    """A :class:`FrameSource` of ``source``'s frames, ``config.share`` of them zoomed in.

    Each item is a pure function of (seed, epoch, index): a new view every epoch.
    """

    def __init__(self, source: FrameSource, config: ZoomConfig = ZoomConfig(), seed: int = 0):
        super().__init__(source)
        self.config, self.seed = config, int(seed)

    def __getitem__(self, index: int) -> Frame:
        frame = self.source[index]
        rng = np.random.default_rng([self.seed, self.epoch, int(index)])
        if rng.random() >= self.config.share:
            return frame
        A = sample_zoom_matrix(frame.camera, frame.court, rng, self.config.zoom_range)
        if A is None:
            return frame
        view, camera = cut_view(frame.image, frame.camera, A, frame.camera.image_size)
        return Frame(view, camera, key=f"{frame.key}@zoom{A[0, 0]:.2f}", court=frame.court)


__all__ = ["ZoomConfig", "ZoomedViews", "sample_zoom_matrix"]
