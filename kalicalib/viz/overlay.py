"""Drawing over images (BGR, OpenCV's order): a camera's court lines, keypoints, captions,
and :func:`overlay_image`, the picture of a registration.

Every drawing function returns a new image and leaves its input untouched."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from ..camera import Camera
from ..court import FIBA, CourtSpec, all_polylines_cm, densify

LINE_BGR = (0, 255, 255)
RIM_BGR = (0, 64, 255)
INLIER_BGR = (0, 200, 0)
OUTLIER_BGR = (0, 0, 255)
UNUSED_BGR = (160, 160, 160)
REJECTED_BGR = (0, 165, 255)  # inliers of a fit the plausibility checks rejected


def project_polyline(camera: Camera, polyline_cm: np.ndarray, image_size: tuple[int, int],
                     step_cm: float = 10.0) -> list[np.ndarray]:
    """Project a 3-D polyline into pieces of (N, 2) pixels that are safe to draw.

    Points behind the camera, outside the lens model's domain, or far outside the image
    split the polyline instead of being joined across.
    """
    pts, ok = camera.world_to_image(densify(polyline_cm, step_cm))
    return _pieces(pts, ok, image_size)


def _pieces(pts: np.ndarray, ok: np.ndarray, image_size: tuple[int, int]) -> list[np.ndarray]:
    w, h = image_size
    margin = 0.5 * max(w, h)
    with np.errstate(invalid="ignore"):
        ok = ok & (pts[:, 0] > -margin) & (pts[:, 0] < w + margin)
        ok &= (pts[:, 1] > -margin) & (pts[:, 1] < h + margin)
    pieces, start = [], None
    for i, good in enumerate(np.append(ok, False)):
        if good and start is None:
            start = i
        elif not good and start is not None:
            if i - start >= 2:
                pieces.append(pts[start:i])
            start = None
    return pieces


@lru_cache(maxsize=8)
def _dense_court(court: CourtSpec, step_cm: float = 10.0) -> tuple[list[str], np.ndarray, list]:
    """(names, all points (N, 3), split offsets) of the court's densified polylines: built
    once per court, so a video overlay projects one array per frame."""
    names, dense = zip(*((n, densify(p, step_cm)) for n, p in all_polylines_cm(court).items()))
    return list(names), np.concatenate(dense), np.cumsum([len(d) for d in dense])[:-1].tolist()


def draw_court(image_bgr: np.ndarray, camera: Camera, court: CourtSpec = FIBA,
               color=LINE_BGR, rim_color=RIM_BGR, thickness: int = 2) -> np.ndarray:
    """A copy of ``image_bgr`` (H, W, 3) uint8 with the court lines, rims and backboards."""
    out = image_bgr.copy()
    size = (out.shape[1], out.shape[0])
    shift = 4  # sub-pixel precision of cv2 drawing
    names, points, splits = _dense_court(court)
    pts, ok = camera.world_to_image(points)
    for name, p, o in zip(names, np.split(pts, splits), np.split(ok, splits)):
        c = rim_color if name.startswith(("rim", "backboard")) else color
        for piece in _pieces(p, o, size):
            fixed = np.round(piece * (1 << shift)).astype(np.int32)
            cv2.polylines(out, [fixed], False, c, thickness, cv2.LINE_AA, shift)
    return out


def draw_points(image_bgr: np.ndarray, points_px: np.ndarray, colors_bgr, radius: int = 4,
                labels: list[str] | None = None) -> np.ndarray:
    """A copy with a filled circle per point; ``colors_bgr`` is one colour or one per point."""
    out = image_bgr.copy()
    colors = [colors_bgr] * len(points_px) if np.ndim(colors_bgr) == 1 else colors_bgr
    for i, ((u, v), c) in enumerate(zip(points_px, colors)):
        if not (np.isfinite(u) and np.isfinite(v)):
            continue
        centre = (int(round(u)), int(round(v)))
        cv2.circle(out, centre, radius, tuple(int(x) for x in c), -1, cv2.LINE_AA)
        if labels:
            cv2.putText(out, labels[i], (centre[0] + 5, centre[1] - 5),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.35, tuple(int(x) for x in c), 1, cv2.LINE_AA)
    return out


def draw_caption(image_bgr: np.ndarray, text: str, color_bgr=(255, 255, 255)) -> np.ndarray:
    """A copy with one line of ``text`` on a dark band across the top (cut to the width)."""
    out = image_bgr.copy()
    scale = max(0.4, out.shape[1] / 1600)
    (_, text_h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    band = text_h + base + 8
    out[:band] = (out[:band] * 0.35).astype(out.dtype)
    cv2.putText(out, text, (6, band - base - 4), cv2.FONT_HERSHEY_SIMPLEX, scale, color_bgr, 1,
                cv2.LINE_AA)
    return out


def overlay_image(image_bgr: np.ndarray, registration) -> np.ndarray:
    """Court lines of a :class:`~kalicalib.registration.Registration`'s camera and its
    keypoints coloured by role: RANSAC inliers green, outliers red, unused grey.

    A fallback says so in a caption with its reason, and the inliers of its rejected fit
    are orange: the lines are then the fallback camera's, not a fit to these points.
    """
    out = draw_court(image_bgr, registration.camera, registration.court)
    inlier = INLIER_BGR if registration.ok else REJECTED_BGR
    colors = np.where(registration.inliers[:, None], inlier,
                      np.where(registration.used[:, None], OUTLIER_BGR, UNUSED_BGR))
    out = draw_points(out, registration.keypoints_px, colors, radius=4)
    if not registration.ok:
        out = draw_caption(out, f"fallback camera: {registration.reason}", REJECTED_BGR)
    return out
