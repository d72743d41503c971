"""Floor textures in court coordinates: wood or paint, painted areas, logos, lines.

A texture pixel (i, j) has its centre at court ``x = x_min + j · cm_per_px``,
``y = y_min + i · cm_per_px`` (cm); :attr:`FloorTexture.court_from_texture` is that map, so
``camera.floor_homography @ court_from_texture`` warps the texture into the image.
Court lines are drawn centred on the polylines of :func:`kalicalib.court.court_markings_cm`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from ..court import FIBA, CourtSpec, court_markings_cm
from .appearance import (HOLDOUT_LINES_BGR, AppearanceConfig, jitter, luminance, palettes,
                         random_colour)

CM_PER_PX = 2.0
MARGIN_X_CM = 700.0
MARGIN_Y_CM = 600.0
_SHIFT = 3  # sub-pixel bits of cv2 drawing
LINE_WIDTHS_CM = {"train": (4.5, 8.0), "holdout": (3.5, 4.5), "harsh": (2.0, 3.5)}
WORDS = ["KALI", "ARENA", "BASKET", "SPORT", "CLUB", "LIGUE", "PRO A", "ENERGY", "BANK",
         "AUTO", "MOBILE", "AIR", "HOTEL", "CITY", "TV", "CUP", "STAR", "NOVA"]


@dataclass
class FloorTexture:
    """A floor image (H, W, 3) BGR and its pixel → court cm map; colour and width of the
    court lines."""

    image: np.ndarray
    x_min_cm: float
    y_min_cm: float
    cm_per_px: float
    line_bgr: tuple
    border_bgr: tuple
    line_width_cm: float = 5.0

    @property
    def court_from_texture(self) -> np.ndarray:
        """(3, 3) texture pixel (u, v, 1) → court (x, y, 1) in cm."""
        c = self.cm_per_px
        return np.array([[c, 0, self.x_min_cm], [0, c, self.y_min_cm], [0, 0, 1.0]])

    @cached_property
    def half(self) -> "FloorTexture":
        """The texture one Gaussian pyramid level down (for strongly minified views)."""
        # pyrDown puts level pixel u' at source pixel 2u'
        return FloorTexture(cv2.pyrDown(self.image), self.x_min_cm, self.y_min_cm,
                            2 * self.cm_per_px, self.line_bgr, self.border_bgr,
                            self.line_width_cm)


class _Canvas:
    """Drawing in court cm on the texture image."""

    def __init__(self, image, x_min, y_min, cm_per_px):
        self.image, self.x0, self.y0, self.c = image, x_min, y_min, cm_per_px

    def px(self, pts_cm) -> np.ndarray:
        pts = (np.asarray(pts_cm, float)[:, :2] - [self.x0, self.y0]) / self.c
        return np.round(pts * (1 << _SHIFT)).astype(np.int32)

    def width(self, cm: float) -> int:
        return max(1, int(round(cm / self.c)))

    def polyline(self, pts_cm, colour, width_cm, closed=False):
        cv2.polylines(self.image, [self.px(pts_cm)], closed, colour, self.width(width_cm),
                      cv2.LINE_AA, _SHIFT)

    def fill(self, pts_cm, colour):
        cv2.fillPoly(self.image, [self.px(pts_cm)], colour, cv2.LINE_AA, _SHIFT)

    def text(self, text, centre_cm, height_cm, colour, angle_deg=0.0, thickness_cm=None):
        """Text centred on ``centre_cm`` with letters ``height_cm`` tall, rotated in the floor."""
        font = cv2.FONT_HERSHEY_DUPLEX
        scale = height_cm / self.c / 22.0
        thick = self.width(thickness_cm or height_cm / 8)
        (tw, th), base = cv2.getTextSize(text, font, scale, thick)
        pad = thick + 2
        patch = np.zeros((th + base + 2 * pad, tw + 2 * pad), np.uint8)
        cv2.putText(patch, text, (pad, pad + th), font, scale, 255, thick, cv2.LINE_AA)
        cx, cy = (np.asarray(centre_cm, float) - [self.x0, self.y0]) / self.c
        M = cv2.getRotationMatrix2D((patch.shape[1] / 2, patch.shape[0] / 2), angle_deg, 1.0)
        half = int(np.ceil(np.hypot(*patch.shape) / 2)) + 1
        h, w = self.image.shape[:2]
        r0, c0 = int(cy) - half, int(cx) - half
        r1, c1 = min(h, r0 + 2 * half), min(w, c0 + 2 * half)
        r0c, c0c = max(0, r0), max(0, c0)
        if r1 <= r0c or c1 <= c0c:
            return
        M[:, 2] += [cx - patch.shape[1] / 2 - c0c, cy - patch.shape[0] / 2 - r0c]
        alpha = cv2.warpAffine(patch, M, (c1 - c0c, r1 - r0c)).astype(np.float32)[..., None] / 255.0
        sl = np.s_[r0c:r1, c0c:c1]
        roi = self.image[sl].astype(np.float32)
        self.image[sl] = (roi * (1 - alpha) + np.float32(colour) * alpha).astype(np.uint8)


def _wood(rng, h, w, base_bgr, planks_along_x: bool) -> np.ndarray:
    """Planks ~7 cm wide with per-plank tone and lengthwise grain."""
    plank_px = max(2, int(round(7.0 / CM_PER_PX)))
    n = (h if planks_along_x else w) // plank_px + 1
    tone = rng.normal(0.0, 0.045, n).astype(np.float32)
    tone = np.repeat(tone, plank_px)[: (h if planks_along_x else w)]
    gh, gw = (max(2, h // plank_px), max(2, w // 40)) if planks_along_x else (
        max(2, h // 40), max(2, w // plank_px))
    grain = cv2.resize(rng.normal(0.0, 0.05, (gh, gw)).astype(np.float32), (w, h),
                       interpolation=cv2.INTER_LINEAR)
    gain = grain + (tone[:, None] if planks_along_x else tone[None, :]) + 1.0
    return _tint(gain, base_bgr)


def _tint(gain: np.ndarray, bgr) -> np.ndarray:
    """(H, W) float gain × a BGR colour → (H, W, 3) uint8 (saturated)."""
    return cv2.merge([cv2.convertScaleAbs(gain, alpha=float(c)) for c in bgr])


def _painted(rng, h, w, base_bgr) -> np.ndarray:
    """A painted surface with faint low-frequency unevenness (built at 1/4, resized)."""
    small = rng.normal(0.0, 0.025, (max(2, h // 30), max(2, w // 30))).astype(np.float32)
    quarter = (max(2, w // 4), max(2, h // 4))
    gain = 1.0 + cv2.resize(small, quarter, interpolation=cv2.INTER_LINEAR)
    return cv2.resize(_tint(gain, base_bgr), (w, h), interpolation=cv2.INTER_LINEAR)


def _contrasting_line_colour(rng, surfaces: list[tuple], holdout: bool = False) -> tuple:
    """A line colour whose luma differs by ≥ 45 from every surface it crosses."""
    candidates = HOLDOUT_LINES_BGR if holdout else (
        [(245, 245, 245)] * 6 + [(20, 20, 20), (40, 200, 240), (200, 60, 30), (30, 30, 170)])
    first = [candidates[i] for i in rng.permutation(len(candidates))]
    for c in first + [(255, 255, 255), (0, 0, 0)]:
        c = jitter(c, rng, 8)
        if min(abs(luminance(c) - luminance(s)) for s in surfaces) >= 45:
            return c
    lum = np.mean([luminance(s) for s in surfaces])
    return (0, 0, 0) if lum > 128 else (255, 255, 255)


def _distractor_lines(canvas: _Canvas, rng, court: CourtSpec, colour):
    """Lines of other sports: volleyball, handball/futsal, badminton-like grids."""
    L, W = court.length_cm, court.width_cm
    kind = rng.integers(3)
    width = rng.uniform(4, 6)
    if kind == 0:  # volleyball 18 × 9 m centred
        x0, y0 = L / 2 - 900, W / 2 - 450
        canvas.polyline(np.array([[x0, y0], [x0 + 1800, y0], [x0 + 1800, y0 + 900],
                                  [x0, y0 + 900]]), colour, width, closed=True)
        for x in (L / 2 - 300, L / 2, L / 2 + 300):
            canvas.polyline(np.array([[x, y0], [x, y0 + 900]]), colour, width)
    elif kind == 1:  # handball 40 × 20 m with 6 m arcs, clipped by the texture
        x0, y0 = L / 2 - 2000, W / 2 - 1000
        canvas.polyline(np.array([[x0, y0], [x0 + 4000, y0], [x0 + 4000, y0 + 2000],
                                  [x0, y0 + 2000]]), colour, width, closed=True)
        for xg, sign in ((x0, 1), (x0 + 4000, -1)):
            t = np.linspace(-np.pi / 2, np.pi / 2, 40)
            arc = np.stack([xg + sign * 600 * np.cos(t), W / 2 + 600 * np.sin(t) * 1.25], 1)
            canvas.polyline(arc, colour, width)
    else:  # badminton-like boxes across the court
        for i in range(int(rng.integers(2, 5))):
            x0 = rng.uniform(0, L - 670)
            y0 = rng.uniform(0, W - 610)
            canvas.polyline(np.array([[x0, y0], [x0 + 670, y0], [x0 + 670, y0 + 610],
                                      [x0, y0 + 610]]), colour, width, closed=True)
            canvas.polyline(np.array([[x0 + 335, y0], [x0 + 335, y0 + 610]]), colour, width)


def _key_polygon(court: CourtSpec, left: bool) -> np.ndarray:
    m = court_markings_cm(court)
    return m["restricted_area_left" if left else "restricted_area_right"][:, :2]


def _three_point_polygon(court: CourtSpec, left: bool) -> np.ndarray:
    return court_markings_cm(court)["three_point_line_left" if left else "three_point_line_right"][:, :2]


def build_floor(rng: np.random.Generator, appearance: AppearanceConfig,
                court: CourtSpec = FIBA) -> FloorTexture:
    """A random floor texture covering the court and ``MARGIN_*`` around it."""
    L, W = court.length_cm, court.width_cm
    x0, y0 = -MARGIN_X_CM, -MARGIN_Y_CM
    w = int(round((L + 2 * MARGIN_X_CM) / CM_PER_PX)) + 1
    h = int(round((W + 2 * MARGIN_Y_CM) / CM_PER_PX)) + 1
    woods, paints = palettes(appearance)
    wood = rng.uniform() < 0.75
    if wood:
        base = jitter(woods[rng.integers(len(woods))], rng, 12)
        image = _wood(rng, h, w, base, planks_along_x=bool(rng.uniform() < 0.7))
    else:
        base = jitter(paints[rng.integers(len(paints))], rng, 15)
        image = _painted(rng, h, w, base)
    canvas = _Canvas(image, x0, y0, CM_PER_PX)
    surfaces = [base]
    border = base

    if appearance.out_of_bounds and rng.uniform() < (0.85 if appearance.holdout else 0.65):
        band = jitter(paints[rng.integers(len(paints))], rng, 20)
        # the band starts this far outside the lines (held out: right at the boundary)
        inset = rng.uniform(0, 15) if appearance.holdout else rng.uniform(80, 200)
        outside = np.ones((h, w), np.uint8)
        cx0, cy0 = (np.array([-inset, -inset]) - [x0, y0]) / CM_PER_PX
        cx1, cy1 = (np.array([L + inset, W + inset]) - [x0, y0]) / CM_PER_PX
        outside[int(cy0):int(cy1), int(cx0):int(cx1)] = 0
        cv2.copyTo(_painted(rng, h, w, band), outside, image)
        border = band
        if inset < 120:
            surfaces.append(band)

    if appearance.painted_areas:
        key_colour = jitter(paints[rng.integers(len(paints))], rng, 20)
        if rng.uniform() < 0.3:  # three-point area in another tone
            tone = jitter(base, rng, 30) if rng.uniform() < 0.6 else jitter(key_colour, rng, 30)
            for left in (True, False):
                poly = _three_point_polygon(court, left)
                canvas.fill(poly, tone)
            surfaces.append(tone)
        if rng.uniform() < 0.75:
            for left in (True, False):
                canvas.fill(_key_polygon(court, left), key_colour)
            surfaces.append(key_colour)
        if rng.uniform() < 0.5:
            t = np.linspace(0, 2 * np.pi, 90)
            r = court.centre_circle_radius_cm
            canvas.fill(np.stack([L / 2 + r * np.cos(t), W / 2 + r * np.sin(t)], 1), key_colour)
            surfaces.append(key_colour)

    if appearance.floor_logos:
        if rng.uniform() < 0.7:  # centre logo
            colour = random_colour(rng)
            r = rng.uniform(80, 170)
            t = np.linspace(0, 2 * np.pi, 60)
            sx = rng.uniform(1.0, 1.8)
            canvas.fill(np.stack([L / 2 + sx * r * np.cos(t), W / 2 + r * np.sin(t)], 1), colour)
            canvas.text(WORDS[rng.integers(len(WORDS))], (L / 2, W / 2), r * 0.5,
                        random_colour(rng, value=(0.8, 1.0)))
        for _ in range(int(rng.integers(0, 5))):  # sponsor text on the floor
            x = rng.uniform(-400, L + 400)
            y = rng.choice([rng.uniform(-450, -60), rng.uniform(W + 60, W + 450),
                            rng.uniform(300, W - 300)])
            angle = 0.0 if rng.uniform() < 0.7 else 90.0
            canvas.text(" ".join(rng.choice(WORDS, int(rng.integers(1, 3)))), (x, y),
                        rng.uniform(40, 110), random_colour(rng), angle)

    line = _contrasting_line_colour(rng, surfaces, appearance.holdout)
    if appearance.distractor_lines and rng.uniform() < 0.5:
        other = random_colour(rng, value=(0.5, 1.0))
        _distractor_lines(canvas, rng, court, other)

    width_cm = rng.uniform(*LINE_WIDTHS_CM[appearance.families])
    for poly in court_markings_cm(court).values():
        canvas.polyline(poly, line, width_cm)
    return FloorTexture(image, x0, y0, CM_PER_PX, line, border, width_cm)
