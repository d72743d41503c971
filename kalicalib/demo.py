"""``kalicalib demo``: the main job on bundled defaults, runnable on a fresh install."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .camera import Camera
from .court import FIBA
from .images import write_image
from .overlay import draw_court

DEMO_SIZE = (960, 540)


def broadcast_camera(image_size=DEMO_SIZE) -> Camera:
    """A typical main-camera pose: above the near sideline, looking at the left half."""
    return Camera.look_at(centre_cm=[1420, 3200, -1050], target_cm=[800, 750, 0],
                          focal_px=1.05 * image_size[0], image_size=image_size, roll_deg=1.5)


def render_blank_court(camera: Camera, image_size=DEMO_SIZE, margin_cm: float = 200.0) -> np.ndarray:
    """A flat wooden floor seen by ``camera`` (BGR), the court lines left to the overlay."""
    w, h = image_size
    court_to_px = camera.floor_homography
    # texture pixel (i, j) ↦ court (j·s − margin, i·s − margin), s = 10 cm
    s = 10.0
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
    in_front = np.sign(w_floor) == np.sign(reference)
    image[~in_front.reshape(h, w)] = (60, 60, 70)
    return image


def run_demo(out_dir: str | Path = "kalicalib-demo") -> Path:
    """Render a court, draw the camera's court model over it, write ``out_dir/overlay.png``."""
    out_dir = Path(out_dir)
    camera = broadcast_camera()
    frame = render_blank_court(camera)
    path = out_dir / "overlay.png"
    write_image(path, draw_court(frame, camera))
    return path
