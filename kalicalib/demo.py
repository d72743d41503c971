"""``kalicalib demo``: the main job on bundled defaults, runnable on a fresh install."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .camera import Camera
from .court import FIBA
from .images import write_image
from .overlay import draw_court, project_polyline

DEMO_SIZE = (960, 540)


def broadcast_camera(image_size=DEMO_SIZE) -> Camera:
    """A typical main-camera pose: above the near sideline, looking at the left half."""
    return Camera.look_at(centre_cm=[1420, 3200, -1050], target_cm=[800, 750, 0],
                          focal_px=1.05 * image_size[0], image_size=image_size, roll_deg=1.5)


def render_blank_court(camera: Camera, image_size=DEMO_SIZE) -> np.ndarray:
    """A flat wooden floor seen by ``camera`` (BGR), the court lines left to the overlay."""
    w, h = image_size
    image = np.full((h, w, 3), (60, 60, 70), np.uint8)
    m = 200.0
    surround = np.array([[-m, -m, 0], [FIBA.length_cm + m, -m, 0],
                         [FIBA.length_cm + m, FIBA.width_cm + m, 0], [-m, FIBA.width_cm + m, 0],
                         [-m, -m, 0]])
    for piece in project_polyline(camera, surround, image_size, step_cm=20.0):
        cv2.fillPoly(image, [np.round(piece).astype(np.int32)], (95, 155, 205), cv2.LINE_AA)
    return image


def run_demo(out_dir: str | Path = "kalicalib-demo") -> Path:
    """Render a court, draw the camera's court model over it, write ``out_dir/overlay.png``."""
    out_dir = Path(out_dir)
    camera = broadcast_camera()
    frame = render_blank_court(camera)
    path = out_dir / "overlay.png"
    write_image(path, draw_court(frame, camera))
    return path
