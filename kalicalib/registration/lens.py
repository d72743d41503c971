"""Radial lens distortion k1 from the painted straight lines (the plumb-line constraint).

A pinhole maps straight court lines to straight image lines; barrel distortion (k1 < 0, the
real broadcast cameras have k1 ≈ −0.05 … −0.12) bends them. Along every long straight
marking in view, the ridge of the painted line is searched near its pinhole projection; k1 is
the value that makes the undistorted ridge points of every line collinear again (Brown 1971;
Devernay & Faugeras 2001), by ``scipy.optimize.least_squares`` on the point-to-line distances
(soft-L1). The distortion centre is the principal point, k2 = k3 = p1 = p2 = 0 (OpenCV's
model, :mod:`kalicalib.camera`).

Only views whose lines a real lens would bend measurably are used: with a long focal length
(the challenge's zoomed crops) the lines stay straight whatever k1 is, and k1 is assumed 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import least_squares

from ..court import FIBA, CourtSpec, court_markings_cm
from ..errors import check_config
from ..homography import apply_homography
from .refine import LineSearch


@dataclass(frozen=True)
class LensConfig:
    """Settings of the k1 estimate (pixel lengths at 960 px wide).

    Attributes:
        enabled: estimate k1; False keeps k1 = 0.
        min_lines: fewest long straight lines in view.
        min_line_px: a line counts when this much of it is in view.
        min_bend_px: a lens of ``probe_k1`` must bend each counted line by at least this
            (its sagitta), else its curvature says nothing about k1.
        probe_k1: the distortion the bend test assumes (the real cameras' typical value).
        search_px: ridge search half-length around the pinhole projection.
        k1_bounds: accepted range of the estimate.
    """

    enabled: bool = True
    min_lines: int = 3
    min_line_px: float = 150.0
    min_bend_px: float = 1.0
    probe_k1: float = -0.08
    search_px: float = 12.0
    k1_bounds: tuple[float, float] = (-0.5, 0.2)

    def __post_init__(self):
        check_config([
            (self.min_lines >= 2, f"min_lines must be ≥ 2, got {self.min_lines}"),
            (self.search_px > 0, f"search_px must be positive, got {self.search_px}"),
            (self.k1_bounds[0] < 0 < self.k1_bounds[1],
             f"k1_bounds must contain 0, got {self.k1_bounds}"),
        ], "lens config")


@dataclass
class LensEstimate:
    """k1 (0 when not estimated), its standard error, the lines used, and why.

    ``lines_cm`` / ``lines_px`` / ``lines_normal``: the ridge points found on the straight
    lines (court cm, distorted px, unit normals), for the refit after undistortion.
    """

    k1: float
    std: float | None
    n_lines: int
    source: str
    lines_cm: np.ndarray | None = None
    lines_px: np.ndarray | None = None
    lines_normal: np.ndarray | None = None

    def as_dict(self) -> dict:
        return {"value": float(self.k1), "source": self.source,
                "std": None if self.std is None else float(self.std), "lines": self.n_lines}


@lru_cache(maxsize=4)
def straight_lines_cm(court: CourtSpec = FIBA, min_length_cm: float = 300.0,
                      step_cm: float = 10.0) -> tuple[np.ndarray, ...]:
    """(N, 2) floor samples every ``step_cm`` along each straight marking ≥ ``min_length_cm``."""
    out = []
    for poly in court_markings_cm(court).values():
        for a, b in zip(poly[:-1, :2], poly[1:, :2]):
            length = float(np.linalg.norm(b - a))
            if length >= min_length_cm:
                t = np.linspace(0, 1, int(length / step_cm) + 1)[:, None]
                out.append(a + t * (b - a))
    return tuple(out)


def undistort_normalized(xd: np.ndarray, k1: float, iterations: int = 8) -> np.ndarray:
    """(N, 2) distorted normalised coordinates → undistorted, for x_d = x_u (1 + k1 |x_u|²)."""
    xu = xd.copy()
    for _ in range(iterations):
        xu = xd / (1.0 + k1 * np.sum(xu * xu, axis=1, keepdims=True))
    return xu


def undistort_px(points_px: np.ndarray, K: np.ndarray, k1: float) -> np.ndarray:
    """(N, 2) distorted pixels → the pixels a pinhole with intrinsics ``K`` would see."""
    f, pp = K[0, 0], K[:2, 2]
    return f * undistort_normalized((np.asarray(points_px, float) - pp) / f, k1) + pp


def _sagitta(points_px: np.ndarray) -> float:
    """Largest distance of a polyline's points from the chord through its ends."""
    a, b = points_px[0], points_px[-1]
    d = b - a
    n = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-12)
    return float(np.max(np.abs((points_px - a) @ n)))


def estimate_k1(search: LineSearch, H: np.ndarray, K: np.ndarray,
                config: LensConfig = LensConfig()) -> LensEstimate:
    """k1 of the image ``search`` looks at, near the pinhole homography ``H``.

    Args:
        search: the image's ridge search.
        H: (3, 3) court cm → image px homography fitted to the distorted image.
        K: (3, 3) the intrinsics (focal length, principal point) to normalise with.
    """
    scale = search.scale
    wd, ht = search.size
    f, pp = K[0, 0], K[:2, 2]
    margin = (config.search_px + 10) * scale
    lines = []
    for X in straight_lines_cm(search.court):
        uv = apply_homography(H, X)
        inside = np.isfinite(uv).all(1) & (uv[:, 0] > margin) & (uv[:, 0] < wd - 1 - margin) & (
            uv[:, 1] > margin) & (uv[:, 1] < ht - 1 - margin)
        if inside.sum() < 8 or np.linalg.norm(uv[inside][-1] - uv[inside][0]) < \
                config.min_line_px * scale:
            continue
        xd = (uv[inside] - pp) / f
        bent = f * xd * (1.0 + config.probe_k1 * np.sum(xd * xd, axis=1, keepdims=True)) + pp
        if _sagitta(bent) >= config.min_bend_px * scale:
            lines.append((X[inside], uv[inside]))
    if len(lines) < config.min_lines:
        return LensEstimate(0.0, None, len(lines), (
            f"assumed: 0 (only {len(lines)} long straight line(s) in view that a lens would bend "
            f"measurably; {config.min_lines} needed)"))
    found_cm, found_px, found_n, groups = [], [], [], []
    for X, uv in lines:
        tangent = np.gradient(uv, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        half = np.full(len(uv), 0.5 * search.court.line_width_cm) * np.linalg.norm(
            np.gradient(uv, axis=0), axis=1) / 10.0  # px per cm along the line ≈ across it
        offsets, contrast = search.ridges(uv, normal, np.clip(half, 0.3, 10 * scale),
                                          config.search_px * scale)
        ok = contrast >= search.config.min_contrast
        if ok.sum() >= 8:
            found_cm.append(X[ok])
            found_px.append(uv[ok] + offsets[ok, None] * normal[ok])
            found_n.append(normal[ok])
            groups.append(len(found_cm) - 1)
    if len(found_px) < config.min_lines:
        return LensEstimate(0.0, None, len(found_px), (
            f"assumed: 0 (the painted ridge was found on only {len(found_px)} long line(s))"))
    normalized = [(p - pp) / f for p in found_px]

    def residuals(params):
        out = []
        for xd in normalized:
            xu = undistort_normalized(xd, params[0])
            centred = xu - xu.mean(axis=0)
            direction = np.linalg.svd(centred, full_matrices=False)[2][0]
            out.append(f * (centred @ np.array([-direction[1], direction[0]])) / scale)
        return np.concatenate(out)

    straight = residuals([0.0])
    fit = least_squares(residuals, [0.0], bounds=([config.k1_bounds[0]], [config.k1_bounds[1]]),
                        loss="soft_l1", f_scale=0.5, method="trf")
    k1 = float(fit.x[0])
    dof = max(len(fit.fun) - 1 - 2 * len(normalized), 1)
    JtJ = float(fit.jac[:, 0] @ fit.jac[:, 0])
    std = float(np.sqrt(float(fit.fun @ fit.fun) / dof / JtJ)) if JtJ > 0 else None
    before = float(np.sqrt(np.mean(np.minimum(np.abs(straight), 3.0) ** 2)))
    after = float(np.sqrt(np.mean(np.minimum(np.abs(fit.fun), 3.0) ** 2)))
    if not after < before or abs(k1) >= 0.99 * max(abs(b) for b in config.k1_bounds):
        return LensEstimate(0.0, None, len(found_px), (
            f"assumed: 0 (the plumb-line fit did not straighten the lines: {before:.2f} → "
            f"{after:.2f} px)"))
    return LensEstimate(k1, std, len(found_px), (
        f"estimated: plumb-line fit on {len(found_px)} straight lines (straightness "
        f"{before:.2f} → {after:.2f} px RMS)"), np.concatenate(found_cm),
        np.concatenate(found_px), np.concatenate(found_n))
