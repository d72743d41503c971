"""Post-processing choices for a trained model, measured on a tuning set that is neither
training nor held-out data: frames from the built-in pose sampler (seed 555 by default).
The network runs once per frame; each RegistrationConfig variant re-registers the cached
heatmaps and is scored with the official metric.

Usage: python benchmarks/tune_registration.py [--weights W] [--frames N] [--seed S]
Writes benchmarks/results/tune_registration.json and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kalicalib.registration.keypoints import softmax
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import Registrar, register_heatmaps
from kalicalib.synthetic import SyntheticFrames

REPO = Path(__file__).resolve().parents[1]
VARIANTS = {
    "default": {},
    "min_score 0.2": {"min_score": 0.2},
    "min_score 0.3": {"min_score": 0.3},
    "min_score 0.4": {"min_score": 0.4},
    "min_score 0.5": {"min_score": 0.5},
    "min_score 0.6": {"min_score": 0.6},
    "min_score 0.7": {"min_score": 0.7},
    "ransac 20 px": {"ransac_threshold_px": 20.0},
    "ransac 50 px": {"ransac_threshold_px": 50.0},
    "no camera box": {"camera_box_cm": None},
    "whole-channel decoder": {"decoder": "channel"},
}


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the bundled model")
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--seed", type=int, default=555)
    args = parser.parse_args()
    registrar = Registrar.from_checkpoint(args.weights)
    frames = SyntheticFrames(args.frames, seed=args.seed)
    cached, cameras = [], []
    for frame in tqdm(frames, desc="network", unit="img"):
        probs = softmax(registrar.network(registrar.preprocess([frame.image]))[0], axis=0)
        cached.append((probs, (frame.image.shape[1], frame.image.shape[0])))
        cameras.append(frame.camera)
    size = cached[0][1]
    gt = np.stack([c.P for c in cameras])
    rows = {}
    for name, change in VARIANTS.items():
        config = dataclasses.replace(registrar.config, **change)
        regs = [register_heatmaps(p, registrar.grid, s, config, registrar.fallback_camera)
                for p, s in cached]
        err = per_image_errors_cm(np.stack([r.camera.P for r in regs]), gt, *size)
        rows[name] = {"mean_cm": float(err.mean()), "median_cm": float(np.median(err)),
                      "fallback": sum(r.status != "ok" for r in regs)}
        print(f"{name:24s} mean {err.mean():7.1f}  median {np.median(err):6.1f}  "
              f"fallback {rows[name]['fallback']}", flush=True)
    result = {"weights": args.weights or "bundled", "frames": args.frames, "seed": args.seed,
              "variants": rows}
    out = REPO / "benchmarks" / "results" / "tune_registration.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
