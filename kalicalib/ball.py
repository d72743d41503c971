"""Points above the floor: rays, horizontal planes and the ball from its apparent size.

A floor homography places feet; anything off the floor needs the full camera (K, R, T and
the lens). These functions take a :class:`~kalicalib.camera.Camera` in court cm (+z down).
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .errors import InputError, as_array

BALL_DIAMETER_CM = 24.0  # FIBA size 7: circumference 749–780 mm; NBA 29.5 in ≈ 23.9 cm


def rays(camera: Camera, points_px) -> tuple[np.ndarray, np.ndarray]:
    """Viewing rays of pixels → (camera centre (3,) cm, (N, 3) unit directions, court frame).

    Lens distortion is removed first, so a ray passes exactly through the 3-D point the
    pixel shows: ``C + s · d`` for some s > 0.
    """
    d = camera.pixels_to_rays(as_array(points_px, (None, 2), "points_px"))
    return camera.C, d / np.linalg.norm(d, axis=1, keepdims=True)


def ball_position(camera: Camera, centre_px, diameter_px, diameter_cm: float = BALL_DIAMETER_CM
                  ) -> np.ndarray:
    """3-D centres of balls from their image centres and apparent diameters.

    A sphere of radius ρ at distance D subtends a half-angle α with sin α = ρ / D in every
    direction, so D follows from the angle between the rays through the two ends of the
    ball's horizontal image diameter (which also absorbs the lens and off-axis stretch).

    Args:
        camera: the image's camera (court cm).
        centre_px: (N, 2) or (2,) image centres of the balls.
        diameter_px: (N,) or scalar apparent diameters, px (e.g. the detector box's width).
        diameter_cm: the ball's true diameter.
    Returns:
        (N, 3) or (3,) court (x, y, z) cm, z negative above the floor.
    """
    single = np.ndim(centre_px) == 1
    c = as_array(np.atleast_2d(centre_px), (None, 2), "centre_px")
    d = np.broadcast_to(np.asarray(diameter_px, float), (len(c),))
    if not np.all(np.isfinite(d) & (d > 0)):
        raise InputError(f"diameter_px: must be positive, got {np.asarray(diameter_px).tolist()}")
    if not diameter_cm > 0:
        raise InputError(f"diameter_cm: must be positive, got {diameter_cm}")
    half = np.column_stack([d / 2, np.zeros(len(c))])
    C, left = rays(camera, c - half)
    _, right = rays(camera, c + half)
    _, centre = rays(camera, c)
    half_angle = 0.5 * np.arccos(np.clip(np.sum(left * right, axis=1), -1.0, 1.0))
    distance = 0.5 * diameter_cm / np.sin(half_angle)
    out = C + distance[:, None] * centre
    return out[0] if single else out
