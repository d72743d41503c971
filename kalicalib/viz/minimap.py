"""A minimap: the court from above, a camera's field of view on the floor, and tracked
points with fading trails (BGR uint8 images).

The court is upright: court +x (cm, along the far sideline) is the minimap's x to the right,
+y (toward the main cameras) its y downward: the far sideline is at the top. A margin of
``MinimapStyle.margin_cm`` surrounds the court so that points slightly outside still show.
:class:`MinimapAnnotator` insets it into video frames (``annotate(scene, ...) -> image``).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from typing import Mapping

import cv2
import numpy as np

from ..camera import Camera
from ..court import FIBA, CourtSpec, court_markings_cm
from ..errors import InputError, as_array, check_config

BGR = tuple[int, int, int]
PALETTE_BGR: tuple[BGR, ...] = ((60, 76, 231), (219, 152, 52), (113, 204, 46), (15, 196, 241),
                                (182, 89, 155), (34, 126, 230), (160, 160, 22), (147, 20, 255),
                                (0, 84, 211), (255, 255, 0))
POSITIONS = ("top-left", "top-right", "bottom-left", "bottom-right")
_SHIFT = 4  # sub-pixel precision of cv2 drawing


@dataclass(frozen=True)
class MinimapStyle:
    """How a minimap looks: colours BGR, sizes px unless named otherwise."""

    floor_bgr: BGR = (120, 170, 215)  # the court's floor
    margin_bgr: BGR = (80, 115, 150)  # the floor around it
    line_bgr: BGR = (255, 255, 255)  # court markings
    line_thickness: int = 2
    margin_cm: float = 200.0  # floor drawn around the court on each side
    width_px: int = 600  # width of the whole minimap, unless px_per_m is given
    px_per_m: float | None = None  # px per court metre; overrides width_px
    trail_frames: int = 25  # positions kept per id, and calls an absent id is remembered
    trail_thickness: int = 2
    point_radius: int = 5
    point_bgr: BGR = (40, 40, 40)  # points without an id
    fov_bgr: BGR = (255, 190, 60)  # the field of view's fill ...
    fov_alpha: float = 0.35  # ... and its opacity in [0, 1]
    fov_samples: int = 20  # points sampled on each side of the image border
    fov_far_cm: float | None = None  # reach of the field of view; None: just past the drawing
    camera_bgr: BGR = (30, 30, 200)  # the camera's marker
    text_bgr: BGR = (255, 255, 255)  # captions

    def __post_init__(self):
        ok = {"width_px": self.width_px >= 8, "px_per_m": (self.px_per_m or 1) > 0,
              "margin_cm": self.margin_cm >= 0, "trail_frames": self.trail_frames >= 1,
              "fov_alpha": 0 <= self.fov_alpha <= 1, "fov_samples": self.fov_samples >= 2,
              "fov_far_cm": (self.fov_far_cm or 1) > 0}
        check_config([(good, f"{name}: out of range, got {getattr(self, name)!r}")
                      for name, good in ok.items()], "MinimapStyle")


DEFAULT_STYLE = MinimapStyle()


def _px_per_cm(court: CourtSpec, style: MinimapStyle) -> float:
    if style.px_per_m is not None:
        return style.px_per_m / 100.0
    return style.width_px / (court.length_cm + 2 * style.margin_cm)


def minimap_size(court: CourtSpec = FIBA, style: MinimapStyle = DEFAULT_STYLE) -> tuple[int, int]:
    """(width, height) px of the minimap of ``court`` (court plus margins)."""
    s = _px_per_cm(court, style)
    return (max(1, int(round((court.length_cm + 2 * style.margin_cm) * s))),
            max(1, int(round((court.width_cm + 2 * style.margin_cm) * s))))


def _points_nan_ok(value, name: str) -> np.ndarray:
    """(N, 2) float array; NaN rows allowed (skipped when drawn), anything else as as_array."""
    if value is None:
        return np.zeros((0, 2))
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return as_array(value, (None, 2), name)  # raises with the reason
    if arr.size == 0:
        arr = arr.reshape(0, 2) if arr.ndim <= 1 else arr
    as_array(np.where(np.isnan(arr), 0.0, arr), (None, 2), name)
    return arr


def court_to_minimap(points_cm, court: CourtSpec = FIBA,
                     style: MinimapStyle = DEFAULT_STYLE) -> np.ndarray:
    """Court (N, 2) floor points (x, y) cm → (N, 2) minimap pixels (u, v), OpenCV's order:
    ``(x + margin) s - 0.5`` with ``s`` px per cm (the margin grows the court's rectangle)."""
    pts = _points_nan_ok(points_cm, "points_cm")
    return (pts + style.margin_cm) * _px_per_cm(court, style) - 0.5


def id_color(track_id: int, palette: tuple[BGR, ...] = PALETTE_BGR) -> BGR:
    """The stable colour of an id: consecutive ids get different palette entries."""
    return palette[int(track_id) % len(palette)]


def field_of_view_cm(camera: Camera, image_size: tuple[int, int] | None = None,
                     samples_per_side: int = 20, far_cm: float = 5000.0) -> np.ndarray:
    """The floor a camera sees: an (M, 2) polygon in court cm (M = 4 × samples), or (0, 2).

    The image border (``image_size`` (W, H) px, default ``camera.image_size``) is sampled
    ``samples_per_side`` points per side and back-projected onto the floor. A point farther
    than ``far_cm`` from the camera's foot, or at or above the horizon (no floor point), is
    replaced by the point ``far_cm`` away in its ray's horizontal direction, so the polygon
    stays finite and is cut at that distance.
    """
    size = image_size if image_size is not None else camera.image_size
    if size is None:
        raise InputError("image_size: required when the camera has no image_size")
    w, h = (float(s) for s in size)
    t = np.linspace(0.0, 1.0, int(samples_per_side), endpoint=False)
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    # clockwise in the image: top, right, bottom, left
    border = np.concatenate([a + t[:, None] * (b - a)
                             for a, b in zip(corners, np.roll(corners, -1, axis=0))])
    floor, valid = camera.image_to_floor(border)
    if not valid.any():
        return np.zeros((0, 2))
    foot = camera.C[:2]
    direction = camera.pixels_to_rays(border)[:, :2]
    norm = np.linalg.norm(direction, axis=1, keepdims=True)
    direction = np.divide(direction, norm, out=np.zeros_like(direction), where=norm > 1e-12)
    far = foot + far_cm * direction
    with np.errstate(invalid="ignore"):
        near = valid & (np.linalg.norm(floor - foot, axis=1) <= far_cm)
    return np.where(near[:, None], floor, far)


def clip_polygon(polygon: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """(M, 2) polygon clipped to the rectangle [x0, x1] × [y0, y1] (Sutherland–Hodgman)."""
    poly = [tuple(p) for p in np.asarray(polygon, float).reshape(-1, 2)]
    for axis, bound, sign in ((0, x0, 1.0), (0, x1, -1.0), (1, y0, 1.0), (1, y1, -1.0)):
        poly = _clip_half_plane(poly, axis, bound, sign)
    return np.array(poly, float).reshape(-1, 2)


def _clip_half_plane(poly: list, axis: int, bound: float, sign: float) -> list:
    """The part of a polygon (list of (x, y)) where ``sign * (p[axis] - bound) >= 0``."""
    out = []
    for prev, cur in zip(poly[-1:] + poly[:-1], poly):
        cur_in = sign * (cur[axis] - bound) >= 0
        if cur_in != (sign * (prev[axis] - bound) >= 0):
            f = (bound - prev[axis]) / (cur[axis] - prev[axis])
            out.append((prev[0] + f * (cur[0] - prev[0]), prev[1] + f * (cur[1] - prev[1])))
        if cur_in:
            out.append(cur)
    return out


def _fixed(points_px: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(points_px) * (1 << _SHIFT)).astype(np.int32)


def _draw_fov(image: np.ndarray, camera: Camera, court: CourtSpec, style: MinimapStyle,
              image_size: tuple[int, int] | None) -> None:
    """Blend the camera's field of view into ``image`` (in place)."""
    h, w = image.shape[:2]
    s = _px_per_cm(court, style)
    foot = camera.C[:2]
    if style.fov_far_cm is not None:
        far = style.fov_far_cm
    else:  # just beyond the farthest corner of the drawing
        corners = np.array([[0, 0], [w, 0], [w, h], [0, h]]) / s - style.margin_cm
        far = float(np.linalg.norm(corners - foot, axis=1).max()) * 1.05 + 100.0
    polygon_cm = field_of_view_cm(camera, image_size, style.fov_samples, far)
    polygon = clip_polygon(court_to_minimap(polygon_cm, court, style), -0.5, -0.5,
                           w - 0.5, h - 0.5)
    if len(polygon) >= 3:
        overlay = image.copy()
        cv2.fillPoly(overlay, [_fixed(polygon)], style.fov_bgr, cv2.LINE_AA, _SHIFT)
        image[:] = cv2.addWeighted(overlay, style.fov_alpha, image, 1 - style.fov_alpha, 0)


def _draw_camera(image: np.ndarray, camera: Camera, court: CourtSpec,
                 style: MinimapStyle) -> None:
    """The camera's foot as a disk with its heading, or an arrow at the edge toward it."""
    h, w = image.shape[:2]
    centre = court_to_minimap(camera.C[None, :2], court, style)[0]
    size = max(4, style.point_radius + 2)
    if 0 <= centre[0] <= w - 1 and 0 <= centre[1] <= h - 1:
        heading = camera.R[2, :2]
        norm = np.linalg.norm(heading)
        if norm > 1e-9:
            tip = centre + heading / norm * 3 * size
            cv2.line(image, tuple(_fixed(centre)), tuple(_fixed(tip)), style.camera_bgr, 2,
                     cv2.LINE_AA, _SHIFT)
        cv2.circle(image, tuple(_fixed(centre)), size << _SHIFT, style.camera_bgr, -1,
                   cv2.LINE_AA, _SHIFT)
        return
    middle = np.array([(w - 1) / 2, (h - 1) / 2])
    direction = centre - middle
    inset = 3.0
    # the largest step along ``direction`` that stays inside the rectangle shrunk by ``inset``
    limits = [(half - inset) / abs(d) for d, half in zip(direction, middle) if abs(d) > 1e-9]
    tip = middle + min(limits) * direction
    tail = tip - direction / np.linalg.norm(direction) * 4 * size
    cv2.arrowedLine(image, tuple(_fixed(tail)), tuple(_fixed(tip)), style.camera_bgr, 3,
                    cv2.LINE_AA, _SHIFT, 0.45)


def _draw_trail(image: np.ndarray, trail_px: np.ndarray, color: BGR,
                style: MinimapStyle) -> None:
    """A polyline (T, 2) px, oldest first, each segment more opaque than the one before."""
    h, w = image.shape[:2]
    pad = style.trail_thickness + 2
    n = len(trail_px) - 1
    for k, (a, b) in enumerate(zip(trail_px[:-1], trail_px[1:])):
        lo = np.floor(np.minimum(a, b)).astype(int) - pad
        hi = np.ceil(np.maximum(a, b)).astype(int) + pad + 1
        x0, y0 = max(lo[0], 0), max(lo[1], 0)
        x1, y1 = min(hi[0], w), min(hi[1], h)
        if x0 >= x1 or y0 >= y1:
            continue
        roi = image[y0:y1, x0:x1]
        over = roi.copy()
        offset = np.array([x0, y0])
        cv2.line(over, tuple(_fixed(a - offset)), tuple(_fixed(b - offset)), color,
                 style.trail_thickness, cv2.LINE_AA, _SHIFT)
        alpha = 0.25 + 0.75 * (k + 1) / n
        image[y0:y1, x0:x1] = cv2.addWeighted(over, alpha, roi, 1 - alpha, 0)


@lru_cache(maxsize=8)
def _lines_alpha(court: CourtSpec, style: MinimapStyle) -> np.ndarray:  # (H, W, 1) coverage
    w, h = minimap_size(court, style)
    mask = np.zeros((h, w), np.uint8)
    for polyline in court_markings_cm(court).values():
        line = court_to_minimap(polyline[:, :2], court, style)
        cv2.polylines(mask, [_fixed(line)], False, 255, style.line_thickness, cv2.LINE_AA,
                      _SHIFT)
    return (mask.astype(np.float32) / 255.0)[:, :, None]


def draw_minimap(court: CourtSpec = FIBA, camera: Camera | None = None, points_cm=None,
                 ids=None, trails: Mapping[int, np.ndarray] | None = None,
                 style: MinimapStyle = DEFAULT_STYLE, image_size: tuple[int, int] | None = None,
                 caption: str | None = None) -> np.ndarray:
    """A new minimap image (H, W, 3) BGR uint8, (W, H) = :func:`minimap_size`.

    Args:
        court: the court whose markings (:func:`court_markings_cm`) are drawn.
        camera: when given, its field of view on the floor (translucent) and its position
            (a disk, or an arrow at the edge pointing toward it when outside the drawing).
        points_cm: (N, 2) court cm to draw as disks; NaN rows are skipped.
        ids: (N,) ints, one colour per id (:func:`id_color`); None: ``style.point_bgr``.
        trails: id → (T, 2) court cm, oldest first, drawn as fading polylines in the id's
            colour; NaN rows are dropped.
        image_size: (W, H) px of the camera's image, default ``camera.image_size``.
        caption: a line of text at the top left.
    """
    pts = _points_nan_ok(points_cm, "points_cm")
    track_ids = None if ids is None else as_array(ids, (len(pts),), "ids", dtype=np.int64)
    w, h = minimap_size(court, style)
    image = np.empty((h, w, 3), np.uint8)
    image[:] = style.margin_bgr
    corners = court_to_minimap([[0, 0], [court.length_cm, court.width_cm]], court, style)
    cv2.rectangle(image, tuple(_fixed(corners[0])), tuple(_fixed(corners[1])), style.floor_bgr,
                  -1, cv2.LINE_AA, _SHIFT)
    if camera is not None:
        _draw_fov(image, camera, court, style, image_size)
    alpha = _lines_alpha(court, style)  # drawn once per court and style, blended per frame
    image[:] = (image * (1 - alpha) + np.asarray(style.line_bgr, np.float32) * alpha).astype(
        np.uint8)
    if camera is not None:  # above the lines
        _draw_camera(image, camera, court, style)
    for track_id, trail in (trails or {}).items():
        trail_px = court_to_minimap(_points_nan_ok(trail, f"trails[{track_id}]"), court, style)
        trail_px = trail_px[np.isfinite(trail_px).all(axis=1)]
        if len(trail_px) >= 2:
            _draw_trail(image, trail_px, id_color(track_id), style)
    radius = style.point_radius << _SHIFT
    for i, uv in enumerate(court_to_minimap(pts, court, style)):
        if np.isfinite(uv).all():
            color = style.point_bgr if track_ids is None else id_color(track_ids[i])
            cv2.circle(image, tuple(_fixed(uv)), radius, color, -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(image, tuple(_fixed(uv)), radius, (0, 0, 0), 1, cv2.LINE_AA, _SHIFT)
    if caption:
        font_scale = max(0.35, w / 1200)
        text_h = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, font_scale, 1)[0][1]
        cv2.putText(image, caption, (6, text_h + 6), cv2.FONT_HERSHEY_SIMPLEX, font_scale,
                    style.text_bgr, 1, cv2.LINE_AA)
    return image


class MinimapAnnotator:
    """Draws a minimap inset onto video frames and keeps each id's trail across calls.

    Args:
        court: the court drawn.
        style: the minimap's look; ``style.trail_frames`` positions are kept per id, and an
            id absent for more than ``trail_frames`` calls is forgotten.
        position: the scene corner of the inset: one of :data:`POSITIONS`.
        scale: the inset's width as a fraction of the scene's width, in (0, 1].

    ``registration``: anything with ``.camera`` and ``image_to_court(points_px)`` (cm, NaN
    above the horizon), e.g. a Registration; ``status == "fallback"``: the court alone.
    """

    def __init__(self, court: CourtSpec = FIBA, style: MinimapStyle = DEFAULT_STYLE,
                 position: str = "top-right", scale: float = 0.3):
        check_config([(position in POSITIONS, f"position: one of {list(POSITIONS)}, got "
                       f"{position!r}"), (0.0 < float(scale) <= 1.0, f"scale: must be in (0, 1], "
                                                                      f"got {scale}")],
                     "MinimapAnnotator")
        self.court, self.style, self.position, self.scale = court, style, position, float(scale)
        self._trails: dict[int, deque] = {}
        self._last_seen: dict[int, int] = {}
        self._frame = 0

    @property
    def tracked_ids(self) -> list[int]:
        """The ids whose trails are kept, sorted."""
        return sorted(self._trails)

    def reset(self) -> None:
        """Forget every trail (e.g. at a cut)."""
        self._trails, self._last_seen, self._frame = {}, {}, 0

    def _update(self, registration, points_px, ids) -> dict:
        """Map the frame's points to the court, update the trails; draw_minimap's arguments."""
        fallback = getattr(registration, "status", "ok") == "fallback"
        pts = as_array(np.zeros((0, 2)) if points_px is None else points_px, (None, 2),
                       "points_px")
        track_ids = None if ids is None else as_array(ids, (len(pts),), "ids", dtype=np.int64)
        if fallback or len(pts) == 0:
            court_cm = np.zeros((0, 2))
        else:
            court_cm = np.asarray(registration.image_to_court(pts), float).reshape(-1, 2)
        seen = np.isfinite(court_cm).all(axis=1)
        court_cm = court_cm[seen]
        if track_ids is not None:
            track_ids = track_ids[seen] if len(seen) == len(track_ids) else track_ids[:0]
        trails = {}
        for track_id, xy in zip([] if track_ids is None else track_ids.tolist(), court_cm):
            trail = self._trails.setdefault(track_id, deque(maxlen=self.style.trail_frames))
            trail.append(xy.copy())
            self._last_seen[track_id] = self._frame
            trails[track_id] = np.array(trail)
        for track_id in [k for k, f in self._last_seen.items()
                         if self._frame - f > self.style.trail_frames]:
            del self._trails[track_id], self._last_seen[track_id]
        self._frame += 1
        return {"camera": None if fallback else registration.camera, "points_cm": court_cm,
                "ids": track_ids, "trails": trails,
                "image_size": getattr(registration, "image_size", None)
                or getattr(registration.camera, "image_size", None),
                "caption": "no camera" if fallback else None}

    def render(self, registration, points_px=None, ids=None) -> np.ndarray:
        """The minimap alone (:func:`minimap_size` of the style), updating the trails."""
        return draw_minimap(self.court, style=self.style, **self._update(registration,
                                                                         points_px, ids))

    def annotate(self, scene: np.ndarray, registration, points_px=None,
                 ids=None) -> np.ndarray:
        """A copy of ``scene`` (H, W, 3) uint8 with the minimap inset at ``position``.

        Args:
            scene: the frame; left untouched.
            registration: the frame's registration (see the class).
            points_px: (N, 2) image pixels of floor points (e.g. players' feet), or None.
            ids: (N,) track ids of the points, or None (no trails).
        """
        frame = np.asarray(scene)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise InputError(f"scene: expected an (H, W, 3) uint8 image, got shape "
                             f"{frame.shape} {frame.dtype}")
        h, w = frame.shape[:2]
        pad = max(2, round(0.01 * w))
        room_w, room_h = w - 2 * pad, h - 2 * pad
        out = frame.copy()
        if room_w < 8 or room_h < 8:
            self._update(registration, points_px, ids)
            return out
        width = min(room_w, max(8, round(self.scale * w)))
        style = dataclasses.replace(self.style, width_px=width, px_per_m=None)
        inset_h = minimap_size(self.court, style)[1]
        if inset_h > room_h:
            style = dataclasses.replace(style, width_px=max(8, int(width * room_h / inset_h)))
        arguments = self._update(registration, points_px, ids)
        if arguments["image_size"] is None:
            arguments["image_size"] = (w, h)
        inset = draw_minimap(self.court, style=style, **arguments)
        ih, iw = min(inset.shape[0], room_h), min(inset.shape[1], room_w)
        cv2.rectangle(inset, (0, 0), (iw - 1, ih - 1), (0, 0, 0), 1)
        x0 = pad if self.position.endswith("left") else w - pad - iw
        y0 = pad if self.position.startswith("top") else h - pad - ih
        out[y0:y0 + ih, x0:x0 + iw] = inset[:ih, :iw]
        return out
