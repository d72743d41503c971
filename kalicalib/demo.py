"""``kalicalib demo``: the main job on bundled defaults, offline, on a fresh install.

It renders a few broadcast-like frames with the synthetic engine (fixed seed, so the demo is
the same everywhere), registers them with the bundled model, and writes to the output folder:
``frame_<k>.png`` (input), ``overlay_<k>.png`` (ground-truth court in blue, the registered
court in yellow, keypoints coloured inlier / outlier / unused), ``overview.png`` (all overlays
tiled), ``predictions.json`` (EvalAI format), ``ground_truth.json`` and ``summary.json`` (the
official metric of the registrations against the known cameras).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .camera import Camera
from .court import FIBA

DEMO_SIZE = (960, 540)
DEMO_SEED = 20221010  # MMSports '22; not a training seed
GT_BGR = (255, 160, 40)  # ground truth drawn in blue, under the registered court in yellow


def broadcast_camera(image_size=DEMO_SIZE) -> Camera:
    """A typical main-camera pose: above the near sideline, looking at the left half."""
    return Camera.look_at(centre_cm=[1420, 3200, -1050], target_cm=[800, 750, 0],
                          focal_px=1.05 * image_size[0], image_size=image_size, roll_deg=1.5)


def render_blank_court(camera: Camera, image_size=DEMO_SIZE, margin_cm: float = 200.0) -> np.ndarray:
    """A flat wooden floor seen by ``camera`` (BGR), the court lines left to an overlay.

    A minimal renderer without the synthetic engine, for tests and figures.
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


def _tile(images: list[np.ndarray], cols: int = 2, width: int = 960) -> np.ndarray:
    h, w = images[0].shape[:2]
    scale = width / (cols * w)
    small = [cv2.resize(im, (int(w * scale), int(h * scale)), interpolation=cv2.INTER_AREA)
             for im in images]
    blank = np.zeros_like(small[0])
    rows = [np.hstack(small[i:i + cols] + [blank] * (cols - len(small[i:i + cols])))
            for i in range(0, len(small), cols)]
    return np.vstack(rows)


def run_demo(out_dir: str | Path = "kalicalib-demo", n_frames: int = 4, weights=None,
             seed: int = DEMO_SEED) -> dict:
    """Render, register and score ``n_frames`` frames; returns the summary dict."""
    from .challenge import write_ground_truth, write_json, write_predictions
    from .registration import default_weights_path
    from .images import write_image
    from .metric import per_image_errors_cm, summarize
    from .overlay import draw_court
    from .predict import overlay_image
    from .registration import Registrar
    from .synthetic import SyntheticFrames

    out_dir = Path(out_dir)
    weights = Path(weights) if weights is not None else default_weights_path()
    registrar = Registrar.from_checkpoint(weights)
    frames = SyntheticFrames(n_frames, seed=seed, size=DEMO_SIZE)
    registrations, truths, overlays = [], [], []
    for k in range(n_frames):
        frame = frames[k]
        registration = registrar.register(frame.image)
        registrations.append(registration)
        truths.append(frame.camera)
        overlay = overlay_image(draw_court(frame.image, frame.camera, color=GT_BGR, thickness=3),
                                registration)
        overlays.append(overlay)
        write_image(out_dir / f"frame_{k}.png", frame.image)
        write_image(out_dir / f"overlay_{k}.png", overlay)
    write_image(out_dir / "overview.png", _tile(overlays))
    write_predictions(out_dir / "predictions.json", [r.camera for r in registrations])
    write_ground_truth(out_dir / "ground_truth.json", truths, DEMO_SIZE)
    errors = per_image_errors_cm(np.stack([r.camera.P for r in registrations]),
                                 np.stack([c.P for c in truths]), *DEMO_SIZE)
    summary = {
        **summarize(errors, 0).as_dict(),
        "per_image_cm": [float(e) for e in errors],
        "status": [r.status for r in registrations],
        "reasons": [r.reason for r in registrations],
        "weights": str(weights),
        "seed": seed,
        "out_dir": str(out_dir),
    }
    write_json(out_dir / "summary.json", summary)
    return summary
