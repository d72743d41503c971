"""A person's correction of one frame → homography, camera and line alignment.

Court landmarks (cm, on the floor) and where they were placed in the image (px) give the
floor homography by least-squares DLT (:func:`~kalicalib.homography.estimate_homography`,
all points, no RANSAC: a person's points are not outliers), the camera by
:func:`~kalicalib.registration.calibrate.estimate_camera` (principal point at the image
centre, square pixels: broadcast frames), and the line alignment of the result by the line
refinement's ridge search (:class:`~kalicalib.registration.refine.LineSearch`): the share
of the visible painted-line samples that sit on a ridge of the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..challenge import camera_to_entry
from ..court import FIBA, CourtSpec
from ..errors import DegenerateGeometryError, InputError, as_array
from ..homography import apply_homography, estimate_homography
from ..registration.calibrate import CameraConfig, Observations, estimate_camera
from ..registration.refine import LineSearch

MIN_POINTS = 4


@dataclass
class CorrectionFit:
    """The fit of one correction: ``H`` court cm → image px, the camera, each point's
    reprojection error (px) and the alignment of ``H`` with the image's painted lines."""

    H: np.ndarray
    camera: Camera
    residuals_px: np.ndarray
    alignment: float | None
    visible_samples: int

    def as_dict(self) -> dict:
        return {"homography_court_to_image": self.H.tolist(),
                "camera": camera_to_entry(self.camera),
                "residuals_px": [round(float(r), 3) for r in self.residuals_px],
                "line_alignment": None if self.alignment is None else round(self.alignment, 4),
                "visible_line_samples": int(self.visible_samples)}


def check_points(court_points_cm, image_points_px) -> tuple[np.ndarray, np.ndarray]:
    """((N, 2), (N, 2)) finite arrays of the same length N ≥ 4, else InputError."""
    court = as_array(court_points_cm, (None, 2), "court_points_cm")
    image = as_array(image_points_px, (None, 2), "image_points_px")
    if len(court) != len(image):
        raise InputError(f"court_points_cm has {len(court)} points, image_points_px "
                         f"{len(image)}: one image point per court point")
    if len(court) < MIN_POINTS:
        raise InputError(f"a correction needs at least {MIN_POINTS} points, got {len(court)}")
    if not (np.isfinite(court).all() and np.isfinite(image).all()):
        raise InputError("court_points_cm and image_points_px must be finite numbers")
    on_line = most_on_one_line(court)
    if on_line >= len(court) - 1:
        raise InputError(f"{on_line} of the {len(court)} court points lie on one line: a "
                         "homography needs 4 points with no 3 on a line; add a point off it")
    return court, image


def most_on_one_line(points: np.ndarray, tolerance: float = 1e-3) -> int:
    """The largest number of (N, 2) ``points`` on one straight line (2 for N = 2): a
    triangle whose area is below ``tolerance`` × its longest side² counts as flat."""
    n = len(points)
    if n < 3:
        return n
    best = 2
    for i in range(n):
        for j in range(i + 1, n):
            d = points[j] - points[i]
            length = float(d @ d)
            if length == 0:
                continue
            rest = points - points[i]
            cross = np.abs(d[0] * rest[:, 1] - d[1] * rest[:, 0])  # twice the areas
            spread = np.maximum(length, (rest ** 2).sum(axis=1))
            best = max(best, int((cross <= 2 * tolerance * spread).sum()))
    return best


def fit_correction(court_points_cm, image_points_px, image_size: tuple[int, int],
                   search: LineSearch | None = None) -> CorrectionFit:
    """Fit one correction; ``search`` (of the frame's image) adds the line alignment.

    Raises InputError for malformed points and for points that give no camera (collinear,
    a mirrored court, a camera below the floor): the message says which.
    """
    court, image = check_points(court_points_cm, image_points_px)
    try:
        H, _ = estimate_homography(court, image, ransac=False)
        camera, _ = estimate_camera(H, tuple(image_size), Observations(court, image),
                                    CameraConfig(principal_point="centre"))
    except DegenerateGeometryError as exc:
        raise InputError(f"these points give no camera: {exc}") from None
    residuals = np.linalg.norm(apply_homography(camera.floor_homography, court) - image, axis=1)
    alignment, visible = (None, 0)
    if search is not None:
        alignment, visible = search.score(H)
    return CorrectionFit(H, camera, residuals, alignment, visible)


def line_alignment(image_bgr: np.ndarray, H: np.ndarray, court: CourtSpec = FIBA
                   ) -> float:
    """Share of the visible painted-line samples of ``H`` on a ridge of ``image_bgr``."""
    return LineSearch(image_bgr, court).score(np.asarray(H, float))[0]
