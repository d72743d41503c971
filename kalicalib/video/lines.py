"""Line-locked tracking: the predicted court homography pulled onto the painted lines.

Feature tracking alone drifts where the floor is plain and players crowd the view (they move
with the camera and outnumber the static corners). The court markings do not move: every
frame, the prediction ``G_t H_{t-1}`` is corrected by a few reweighted Gauss–Newton steps
on the ridge offsets of line samples along their normals (the residual of
:mod:`kalicalib.registration.refine`, without its scipy fit: a fraction of a frame's time
budget). The share of samples left within ``aligned_px`` of a ridge is the frame's line
alignment; when it drops, the view is re-registered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..court import FIBA, CourtSpec
from ..errors import check_config
from ..registration.linefit import denormalized, normalized, point_jacobians, project
from ..registration.refine import LineSearch, RefineConfig


@dataclass(frozen=True)
class LineTrackConfig:
    """Pixel lengths at 960 px wide (scaled with the image)."""

    radii_px: tuple[float, ...] = (8.0, 3.0)  # search half-lengths, coarse to fine
    step_cm: float = 40.0  # spacing of line samples along the markings
    max_samples: int = 160
    min_found: int = 16  # fewer ridges found: no correction
    soft_px: float = 1.0  # Huber scale of the residuals
    aligned_px: float = 1.5
    min_alignment: float = 0.75  # below: re-register the view
    min_contrast: float = 8.0
    min_conditioning: float = 1e-3  # below (smallest / largest eigenvalue of the normal
    # equations): the visible lines leave a motion unseen (all of one direction), the fit
    # is "degenerate" and the follower takes that motion from the feature tracker

    def __post_init__(self):
        check_config([(len(self.radii_px) >= 1 and min(self.radii_px) > 0,
                       f"radii_px must be positive, got {self.radii_px}"),
                      (self.min_found >= 8, f"min_found must be ≥ 8, got {self.min_found}")],
                     "LineTrackConfig")


@dataclass
class LineFit:
    H: np.ndarray  # court → image px, corrected (the prediction when not ``ok``)
    ok: bool
    alignment: float  # share of found samples within aligned_px after the correction
    found: int
    conditioning: float = 1.0  # of the last Gauss–Newton step's normal equations


class LineTracker:
    """``correct(image, H_predicted) -> LineFit`` on each frame of a shot."""

    def __init__(self, court: CourtSpec = FIBA, config: LineTrackConfig = LineTrackConfig()):
        self.court, self.config = court, config
        self._refine = RefineConfig(step_cm=config.step_cm, min_contrast=config.min_contrast,
                                    min_samples=config.min_found)

    def search(self, image_bgr: np.ndarray) -> LineSearch:
        return LineSearch(image_bgr, self.court, self._refine)

    def correct(self, image_bgr: np.ndarray, H: np.ndarray, search: LineSearch | None = None,
                mask: np.ndarray | None = None) -> LineFit:
        """``H`` (court → image px) corrected; ``mask`` (H, W) zero where lines are hidden
        (e.g. players)."""
        c = self.config
        search = search or self.search(image_bgr)
        H = H / H[2, 2]
        fit = LineFit(H, False, 0.0, 0)
        for radius in c.radii_px:
            r = radius * search.scale
            idx, points, normals, half = search.visible(H, r + 10 * search.scale)
            if mask is not None and len(idx):
                shown = mask[points[:, 1].astype(int), points[:, 0].astype(int)] > 0
                idx, points, normals, half = idx[shown], points[shown], normals[shown], half[shown]
            if len(idx) > c.max_samples:
                pick = np.linspace(0, len(idx) - 1, c.max_samples).round().astype(int)
                idx, points, normals, half = idx[pick], points[pick], normals[pick], half[pick]
            if len(idx) < c.min_found:
                return LineFit(fit.H, False, 0.0, 0)
            offsets, contrast = search.ridges(points, normals, half, r)
            found = contrast >= c.min_contrast
            fit.found = int(found.sum())
            if fit.found < c.min_found:
                return LineFit(fit.H, False, 0.0, fit.found)
            H_new, residual, conditioning = _gauss_newton(H, search.X[idx[found]],
                                            points[found] + offsets[found, None] * normals[found],
                                            normals[found], c.soft_px * search.scale)
            if H_new is None:
                return LineFit(fit.H, False, 0.0, fit.found)
            H = H_new
            fit = LineFit(H, True, float(np.mean(np.abs(residual) < c.aligned_px * search.scale)),
                          fit.found, conditioning)
        return fit


def _gauss_newton(H: np.ndarray, X: np.ndarray, target: np.ndarray, normals: np.ndarray,
                  soft_px: float, iterations: int = 3):
    """H moved so that court points X land on ``target`` along ``normals`` (Huber IRLS in
    normalised coordinates, H&Z §4.4) → (H or None, (N,) final residuals px, conditioning).

    Offsets along normals see no motion along the lines: where the normal equations are
    near-singular (conditioning, their smallest / largest eigenvalue, ≈ 0) a damping of
    ``1e-4`` × the largest eigenvalue keeps the unseen motion at the prediction's.
    """
    Tc, Ti, Xn, qn, h = normalized(H, X, target)
    if h is None:
        return None, None, 0.0
    unit = 1.0 / Ti[0, 0]  # px per normalised image unit
    conditioning = 0.0
    for _ in range(iterations):
        u, v, du, dv = point_jacobians(h, Xn)
        r = unit * ((u - qn[:, 0]) * normals[:, 0] + (v - qn[:, 1]) * normals[:, 1])
        J = unit * (du * normals[:, :1] + dv * normals[:, 1:])
        w = np.sqrt(np.minimum(1.0, soft_px / np.maximum(np.abs(r), 1e-9)))  # Huber
        A, b = J * w[:, None], -r * w
        normal = A.T @ A
        eig = np.linalg.eigvalsh(normal)
        conditioning = float(eig[0] / eig[-1]) if eig[-1] > 0 else 0.0
        step = np.linalg.solve(normal + (1e-4 * max(eig[-1], 0.0) + 1e-9) * np.eye(8), A.T @ b)
        h = h + step
        if not np.isfinite(h).all():
            return None, None, 0.0
    u, v, _ = project(h, Xn)
    residual = unit * ((u - qn[:, 0]) * normals[:, 0] + (v - qn[:, 1]) * normals[:, 1])
    H_new = denormalized(h, Tc, Ti)
    return H_new / H_new[2, 2], residual, conditioning
