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

import numpy as np

from ..challenge import CHALLENGE_SIZE, write_ground_truth, write_predictions
from ..files import write_image, write_json
from ..metric import per_image_errors_cm, summarize
from ..network.meta import weights_path
from ..registration import Registrar
from ..synthetic.source import SyntheticFrames
from ..viz import draw_court, overlay_image, tile

DEMO_SEED = 20221010  # MMSports '22; not a training seed
GT_BGR = (255, 160, 40)  # ground truth drawn in blue, under the registered court in yellow


def run_demo(out_dir: str | Path = "kalicalib-demo", n_frames: int = 4, weights=None,
             seed: int = DEMO_SEED) -> dict:
    """Render, register and score ``n_frames`` frames; returns the summary dict."""
    out_dir = Path(out_dir)
    weights = weights_path(weights)
    registrar = Registrar.from_checkpoint(weights)
    frames = SyntheticFrames(n_frames, seed=seed, size=CHALLENGE_SIZE)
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
    write_image(out_dir / "overview.png", tile(overlays))
    write_predictions(out_dir / "predictions.json", [r.camera for r in registrations])
    write_ground_truth(out_dir / "ground_truth.json", truths, CHALLENGE_SIZE)
    errors = per_image_errors_cm(np.stack([r.camera.P for r in registrations]),
                                 np.stack([c.P for c in truths]), *CHALLENGE_SIZE)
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


def run(args) -> int:
    """``kalicalib demo``."""
    summary = run_demo(args.out, n_frames=args.frames, weights=args.weights)
    statuses = ", ".join(summary["status"])
    print(f"registered {summary['n']} synthetic frames with {summary['weights']} ({statuses})")
    print(f"official metric against the known cameras: mean {summary['mse_cm']:.1f} cm, "
          f"median {summary['median_cm']:.1f} cm")
    print(f"overlays, predictions and summary written to {summary['out_dir']}/ "
          f"(start with overview.png)")
    return 0
