"""``kalicalib demo``: the main job on bundled defaults, offline, on a fresh install.

It renders a few broadcast-like frames with the synthetic engine (fixed seed, so the demo is
the same everywhere) — one court after another, FIBA, NBA, NCAA by default — registers each
with the bundled model set to its court, and writes to the output folder:
``frame_<k>.png`` (input), ``overlay_<k>.png`` (ground-truth court in blue, the registered
court in yellow, keypoints coloured inlier / outlier / unused), ``overview.png`` (all overlays
tiled), ``predictions.json`` (EvalAI format), ``ground_truth.json`` and ``summary.json`` (the
official metric of the registrations against the known cameras, overall and per court).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..challenge import CHALLENGE_SIZE, write_ground_truth, write_predictions
from ..court import court_named
from ..errors import InputError
from ..files import write_image, write_json
from ..metric import per_image_errors_cm, summarize
from ..network.meta import weights_path
from ..registration import Registrar
from ..synthetic.source import SyntheticFrames
from ..viz import draw_court, overlay_image, tile
from ..viz.overlay import draw_caption

DEMO_SEED = 20221010  # MMSports '22; not a training seed
DEMO_COURTS = ("fiba", "nba", "ncaa")
GT_BGR = (255, 160, 40)  # ground truth drawn in blue, under the registered court in yellow


def run_demo(out_dir: str | Path = "kalicalib-demo", n_frames: int = 4, weights=None,
             seed: int = DEMO_SEED, courts: tuple[str, ...] = DEMO_COURTS) -> dict:
    """Render, register and score ``n_frames`` frames, frame k on court ``courts[k % len]``;
    returns the summary dict."""
    out_dir = Path(out_dir)
    specs = [court_named(name) for name in courts]
    if not specs:
        raise InputError("--courts: name at least one court")
    weights = weights_path(weights)
    registrar = Registrar.from_checkpoint(weights)
    registrars = {spec.name: registrar.for_court(spec) for spec in specs}
    sources = {spec.name: SyntheticFrames(n_frames, seed=seed, size=CHALLENGE_SIZE, court=spec)
               for spec in specs}
    registrations, truths, overlays, names = [], [], [], []
    for k in range(n_frames):
        name = specs[k % len(specs)].name
        frame = sources[name][k]
        registration = registrars[name].register(frame.image)
        names.append(name)
        registrations.append(registration)
        truths.append(frame.camera)
        truth = draw_court(frame.image, frame.camera, frame.court, color=GT_BGR, thickness=3)
        overlay = overlay_image(truth, registration)
        caption = name.upper() if registration.ok else \
            f"{name.upper()} - fallback camera: {registration.reason}"
        overlay = draw_caption(overlay, caption, (255, 255, 255) if registration.ok else (0, 140, 255))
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
        "courts": names,
        "per_court": {c: summarize(errors[[n == c for n in names]], 0).as_dict()
                      for c in dict.fromkeys(names)},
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
    summary = run_demo(args.out, n_frames=args.frames, weights=args.weights,
                       courts=tuple(c.strip() for c in args.courts.split(",") if c.strip()))
    statuses = ", ".join(f"{c} {s}" for c, s in zip(summary["courts"], summary["status"]))
    print(f"registered {summary['n']} synthetic frames with {summary['weights']} ({statuses})")
    print(f"official metric against the known cameras: mean {summary['mse_cm']:.1f} cm, "
          f"median {summary['median_cm']:.1f} cm; "
          + ", ".join(f"{c} {v['mse_cm']:.1f}" for c, v in summary["per_court"].items()))
    print(f"overlays, predictions and summary written to {summary['out_dir']}/ "
          f"(start with overview.png)")
    return 0
