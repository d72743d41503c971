"""Image evidence off the floor: how well a camera's backboards and rims lie on the image.

The floor fixes all but one parameter of the camera (:class:`~kalicalib.homography.PlanarCameras`);
what is above the floor decides the last. The painted frame of each backboard (its outline
and the target rectangle above the ring, 5 cm wide) and the orange ring are thin ridges like
the court lines, so the same ridge search (:class:`~kalicalib.registration.refine.LineSearch`)
scores them: the share of in-view samples with a ridge within ``score_radius_px``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..camera import Camera
from ..court import FIBA, CourtSpec, backboards_cm, densify, rims_cm
from .refine import LineSearch

TARGET_BOX_CM = (59.0, 45.0)  # FIBA inner rectangle: width, height; lower edge at the rim
RIM_TUBE_CM = 2.0
MIN_SAMPLES = 16


@lru_cache(maxsize=4)
def offfloor_samples_cm(court: CourtSpec = FIBA, step_cm: float = 4.0
                        ) -> tuple[tuple[np.ndarray, float], ...]:
    """((N, 3) world points, line width cm) of each backboard outline, target box and rim."""
    out = []
    for name, board in backboards_cm(court).items():
        x, y_mid = board[0, 0], court.width_cm / 2
        bottom = -court.rim_height_cm
        w, h = TARGET_BOX_CM[0] / 2, TARGET_BOX_CM[1]
        box = np.array([[x, y_mid - w, bottom], [x, y_mid + w, bottom],
                        [x, y_mid + w, bottom - h], [x, y_mid - w, bottom - h],
                        [x, y_mid - w, bottom]])
        out += [(densify(board, step_cm), court.line_width_cm),
                (densify(box, step_cm), court.line_width_cm)]
    out += [(densify(ring, step_cm), RIM_TUBE_CM) for ring in rims_cm(court).values()]
    return tuple(out)


def _in_view(search: LineSearch, camera: Camera, margin_px: float):
    """World samples in view → (world points (N, 3), px (N, 2), unit normals, half widths px)."""
    wd, ht = search.size
    worlds, points, normals, halves = [], [], [], []
    for polyline, width_cm in offfloor_samples_cm(search.court):
        uv, ok = camera.world_to_image(polyline)
        depth = (polyline - camera.C) @ camera.R[2]
        tangent = np.gradient(uv, axis=0)
        length = np.linalg.norm(tangent, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            half = 0.5 * width_cm * camera.K[0, 0] / depth
            keep = ok & np.isfinite(length) & (length > 1e-6) & (half > 0.25) & (
                half < 12 * search.scale)
            keep &= (uv[:, 0] > margin_px) & (uv[:, 0] < wd - 1 - margin_px)
            keep &= (uv[:, 1] > margin_px) & (uv[:, 1] < ht - 1 - margin_px)
        t = tangent[keep] / length[keep, None]
        worlds.append(polyline[keep])
        points.append(uv[keep])
        normals.append(np.column_stack([-t[:, 1], t[:, 0]]))
        halves.append(half[keep])
    return tuple(np.concatenate(a) for a in (worlds, points, normals, halves))


def offfloor_score(search: LineSearch, camera: Camera) -> tuple[float, int]:
    """(share of in-view backboard/rim samples on a ridge, samples in view) for ``camera``.

    Fewer than ``MIN_SAMPLES`` in view counts as none (score 0, 0 samples).
    """
    radius = search.config.score_radius_px * search.scale
    _, points, normals, halves = _in_view(search, camera, radius + 20 * search.scale)
    if len(points) < MIN_SAMPLES:
        return 0.0, 0
    _, contrast = search.ridges(points, normals, halves, radius)
    return float(np.mean(contrast >= search.config.min_contrast)), len(points)


def align_offfloor(search: LineSearch, camera_at, t: float, radius_px: float = 3.0,
                   iterations: int = 3) -> tuple[float, float | None]:
    """Sub-pixel ``t``: Gauss–Newton on the ridge offsets of the backboard/rim samples.

    ``camera_at(t)`` is the one-parameter camera family (e.g. ``PlanarCameras.camera``);
    each round finds the ridge within ±``radius_px`` (at 960 wide) of every in-view sample,
    and moves ``t`` so the samples' projections slide onto them (Huber-weighted). Returns
    the input ``t`` when too few samples find a ridge. → (t, its standard error or None)
    """
    radius = radius_px * search.scale
    std = None
    for _ in range(iterations):
        camera = camera_at(t)
        worlds, points, normals, halves = _in_view(search, camera, radius + 20 * search.scale)
        if len(points) < MIN_SAMPLES:
            return t, std
        offsets, contrast = search.ridges(points, normals, halves, radius)
        found = contrast >= search.config.min_contrast
        if found.sum() < MIN_SAMPLES // 2:
            return t, std
        dt = 1e-6 * max(abs(t), 1.0)
        moved, _ = camera_at(t + dt).world_to_image(worlds[found])
        slope = np.sum((moved - points[found]) * normals[found], axis=1) / dt
        o = offsets[found]
        w = np.minimum(1.0, search.scale / np.maximum(np.abs(o - np.median(o)), 1e-9))  # Huber
        denom = np.sum(w * slope * slope)
        if not np.isfinite(denom) or denom <= 0:
            return t, std
        step = float(np.sum(w * slope * o) / denom)
        residual = o - slope * step
        std = float(np.sqrt(np.sum(w * residual ** 2) / max(len(o) - 1, 1) / denom))
        t = t + step
    return t, std
