"""A blank court: one fixed broadcast camera and a flat floor drawn without the engine."""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import Camera
from ..challenge import CHALLENGE_SIZE
from ..court import FIBA


def broadcast_camera(image_size=CHALLENGE_SIZE) -> Camera:
    """A typical main-camera pose: above the near sideline, looking at the left half."""
    return Camera.look_at(centre_cm=[1420, 3200, -1050], target_cm=[800, 750, 0],
                          focal_px=1.05 * image_size[0], image_size=image_size, roll_deg=1.5)


def render_blank_court(camera: Camera, image_size=CHALLENGE_SIZE, margin_cm: float = 200.0) -> np.ndarray:
    """A flat wooden floor seen by ``camera`` (BGR), the court lines left to an overlay.

    A minimal renderer without the engine's arena, players or photometry, for tests and
    figures; lens distortion is ignored.
    """
    w, h = image_size
    court_to_px = camera.floor_homography
    s = 10.0  # texture pixel (i, j) ↦ court (j·s − margin, i·s − margin)
    tex_to_court = np.array([[s, 0, -margin_cm], [0, s, -margin_cm], [0, 0, 1.0]])
    tex_w = int((FIBA.length_cm + 2 * margin_cm) / s)
    tex_h = int((FIBA.width_cm + 2 * margin_cm) / s)
    floor = np.full((tex_h, tex_w, 3), (95, 155, 205), np.uint8)
    image = cv2.warpPerspective(floor, court_to_px @ tex_to_court, (w, h), flags=cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(60, 60, 70))
    # warpPerspective also maps the floor behind the camera above the horizon: mask it
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    w_floor = np.linalg.inv(court_to_px)[2] @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    reference = camera.P[2] @ [FIBA.length_cm / 2, FIBA.width_cm / 2, 0, 1]  # court centre depth
    image[~(np.sign(w_floor) == np.sign(reference)).reshape(h, w)] = (60, 60, 70)
    return image
