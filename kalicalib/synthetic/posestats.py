"""Statistics of view cameras, to check the pose sampler against real pose pools.

Per camera: focal length fx (px), tilt of the optical axis below horizontal (degrees), the
number of :data:`kalicalib.court.PAPER_GRID` floor points inside the image, and the court
share (fraction of the image whose pixels back-project inside the court rectangle).
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..court import FIBA, PAPER_GRID, CourtSpec, KeypointGrid

STAT_NAMES = ("focal_px", "tilt_deg", "visible_grid_points", "court_share")


def visible_grid_points(camera: Camera, grid: KeypointGrid = PAPER_GRID) -> int:
    """Grid floor points that project inside the image (camera.image_size required)."""
    w, h = camera.image_size
    px, ok = camera.court_to_image(grid.grid_points_cm)
    with np.errstate(invalid="ignore"):
        ok &= (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
    return int(ok.sum())


def court_share(camera: Camera, court: CourtSpec = FIBA, samples: tuple[int, int] = (48, 27)) -> float:
    """Fraction of an evenly spread ``samples`` pixel grid that lands on the court."""
    w, h = camera.image_size
    xs = (np.arange(samples[0]) + 0.5) * w / samples[0] - 0.5
    ys = (np.arange(samples[1]) + 0.5) * h / samples[1] - 0.5
    xx, yy = np.meshgrid(xs, ys)
    floor, ok = camera.image_to_floor(np.stack([xx.ravel(), yy.ravel()], 1))
    with np.errstate(invalid="ignore"):
        ok &= (floor[:, 0] >= 0) & (floor[:, 0] <= court.length_cm)
        ok &= (floor[:, 1] >= 0) & (floor[:, 1] <= court.width_cm)
    return float(ok.mean())


def tilt_deg(camera: Camera) -> float:
    """Angle of the optical axis below the horizontal (+z is down)."""
    return float(np.degrees(np.arcsin(np.clip(camera.R[2, 2], -1, 1))))


def pose_statistics(cameras: list[Camera]) -> dict[str, np.ndarray]:
    """Each of :data:`STAT_NAMES` → (N,) array over ``cameras``."""
    return {
        "focal_px": np.array([c.K[0, 0] for c in cameras]),
        "tilt_deg": np.array([tilt_deg(c) for c in cameras]),
        "visible_grid_points": np.array([visible_grid_points(c) for c in cameras], float),
        "court_share": np.array([court_share(c) for c in cameras]),
    }
