"""Video pseudo-labels: the video registrar's camera of a frame, which the frame confirms.

A video frame is labelled by :class:`~kalicalib.video.VideoRegistrar`, the way
``kalicalib video`` registers it: keyframes, tracking between them, one camera centre per
shot and its line checks. Tracking through a shot knows more than any single-frame
registration. The label is kept only when the frame's own painted lines confirm that camera
(:func:`~kalicalib.adapt.pseudo.judge_tracked`), a check that a wrong camera cannot pass
whatever produced it.

Frames of one shot are near-duplicates, so the frames to label are chosen by view
(:func:`spread_by_view`). Each frame's view is its optical axis (a unit vector, in degrees
of arc) and its zoom (``ZOOM_UNITS`` per e-fold of focal length: a 2× zoom counts as 14°).
Within each shot, farthest-point sampling orders the views, each next one the farthest from
those already chosen. It stops where the farthest lies within ``MIN_VIEW_STEP`` of one chosen.
The shots then take turns along their orders until the quota is filled: every shot gives
its most distinct view before any gives a second, and a static shot gives one frame. A shot
the registrar has no camera for gives frames ``FALLBACK_SPACING`` apart (a later round, with
a better model, may label them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..camera import Camera
from ..video.io import FrameSource
from ..video.registrar import VideoRegistrar

ZOOM_UNITS = 20.0  # view distance per e-fold of focal length (2× zoom: 13.9)
MIN_VIEW_STEP = 0.25  # degrees of arc (or zoom units): closer views are near-duplicates
FALLBACK_SPACING = 25  # frames between the samples of a shot without any camera


@dataclass
class TrackedFrame:
    """What the video registrar says of one frame: shot, source, confidence, camera."""

    frame: int
    shot: int
    source: str  # "keyframe", "tracked" or "fallback" (FrameRegistration.source)
    confidence: float
    camera: Camera


def register_video(registrar: VideoRegistrar, path: Path, progress: bool = True,
                   desc: str = "video") -> tuple[dict[int, TrackedFrame], FrameSource]:
    """Every frame of ``path`` (a video file or a sequence folder) through ``registrar``:
    frame index → :class:`TrackedFrame`; and the source (``stopped``, ``skipped``)."""
    source = FrameSource(path)
    out = {}
    for reg in tqdm(registrar.run(source.frames()), total=source.expected_frames, unit="frame",
                    desc=f"{desc}: {Path(path).name}", disable=not progress, leave=False):
        out[reg.frame] = TrackedFrame(reg.frame, reg.shot, reg.source, float(reg.confidence),
                                      reg.camera)
    return out, source


def view_of(camera: Camera) -> np.ndarray:
    """(4,) the view of a camera: optical axis in court coordinates × 180/π (chords are
    degrees of arc for nearby views), then ZOOM_UNITS · ln(focal px / image width)."""
    axis = camera.R[2] / np.linalg.norm(camera.R[2])  # R maps court → camera: its third row
    zoom = ZOOM_UNITS * np.log(camera.K[0, 0] / camera.image_size[0])
    return np.append(np.degrees(axis), zoom)


def farthest_point_order(features: np.ndarray, min_step: float) -> list[int]:
    """Rows of ``features`` (N, D) in farthest-point order from row 0, stopped when the
    farthest left lies within ``min_step`` of one chosen (Euclidean)."""
    if len(features) == 0:
        return []
    order = [0]
    distance = np.linalg.norm(features - features[0], axis=1)
    while len(order) < len(features):
        best = int(np.argmax(distance))
        if distance[best] < min_step:
            break
        order.append(best)
        distance = np.minimum(distance, np.linalg.norm(features - features[best], axis=1))
    return order


def spread_by_view(frames: dict[int, TrackedFrame], quota: int) -> list[int]:
    """Up to ``quota`` frame indices spread over the shots and the views (module doc)."""
    shots: dict[int, list[TrackedFrame]] = {}
    for t in sorted(frames):
        shots.setdefault(frames[t].shot, []).append(frames[t])
    orders = []
    for items in shots.values():
        seen = [t for t in items if t.source != "fallback"]
        if seen:
            features = np.stack([view_of(t.camera) for t in seen])
            orders.append([seen[i].frame for i in farthest_point_order(features, MIN_VIEW_STEP)])
        else:
            times = np.array([[t.frame] for t in items], float)
            orders.append([items[i].frame for i in farthest_point_order(times, FALLBACK_SPACING)])
    picked: list[int] = []
    for level in range(max(map(len, orders), default=0)):
        for order in orders:
            if level < len(order) and len(picked) < quota:
                picked.append(order[level])
    return sorted(picked)


__all__ = ["FALLBACK_SPACING", "MIN_VIEW_STEP", "TrackedFrame", "ZOOM_UNITS",
           "farthest_point_order", "register_video", "spread_by_view", "view_of"]
