"""The fallback camera: what a registration returns when the keypoints give no plausible fit.

A checkpoint carries the mean camera of its training frames (:func:`average_camera`); without
one, the challenge baseline's constant camera (:data:`MEAN_P_960x540`) is used.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..challenge import CHALLENGE_SIZE
from ..errors import InputError
from ..homography import homography_to_camera

# The challenge baseline's constant camera for 960×540 views (DeepSportRadar challenge kit,
# the mean of the training calibrations; it scores 489.13 cm on the validation split).
MEAN_P_960x540 = np.array([
    [1.94421059e+03, -2.34553735e+02, 1.61330395e+02, -1.89485410e+06],
    [-1.72322461e+01, 5.88543639e+02, 1.93678628e+03, 2.69150981e+05],
    [4.89042879e-02, -8.25861073e-01, 4.17496411e-01, 2.73299170e+03],
])
COURT_CENTRE_CM = (1400.0, 750.0)  # FIBA; only the sign of its depth is used


def mean_camera(image_size=CHALLENGE_SIZE) -> Camera:
    """The constant fallback camera, rescaled from 960×540 to ``image_size`` (W, H)."""
    return Camera.from_projection(MEAN_P_960x540, CHALLENGE_SIZE).resized(image_size)


def camera_at_size(camera: Camera, image_size) -> Camera:
    """``camera`` for the same view at ``image_size`` (a camera without a size is 960×540)."""
    if camera.image_size is None:
        camera = Camera(camera.K, camera.R, camera.T, camera.kc, CHALLENGE_SIZE)
    return camera.resized(image_size)


def average_camera(cameras, image_size: tuple[int, int]) -> Camera:
    """The mean of the cameras' normalised floor homographies, as a camera.

    Each ``H = P[:, [0, 1, 3]]`` (at ``image_size``) is scaled to unit Frobenius norm with
    the sign that gives the court centre positive depth; the element-wise mean of these is
    turned into a camera by :func:`kalicalib.homography.homography_to_camera`.
    """
    total = np.zeros((3, 3))
    for camera in cameras:
        H = camera.floor_homography
        depth = H[2] @ np.array([*COURT_CENTRE_CM, 1.0])
        total += np.sign(depth or 1.0) * H / np.linalg.norm(H)
    if not np.any(total):
        raise InputError("mean camera: no training cameras")
    return homography_to_camera(total / np.abs(total).max(), image_size)
