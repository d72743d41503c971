"""Challenge views per second cut from a 2456×2054 raw frame on one core (target ≥ 50).

Times :class:`kalicalib.datasets.challenge_views.ChallengeViews`-style cuts (random court
point, 40–120 px/m, 960×540) in both distortion modes with the raw image in memory, and the
whole training item (view + flip + colour jitter + normalisation + targets).

Usage: python benchmarks/bench_views.py  → prints the figures, writes results/views.json.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from kalicalib.camera import Camera
from kalicalib.datasets.base import Frame
from kalicalib.datasets.challenge_views import ChallengeViews
from kalicalib.datasets.training import TrainingDataset
from kalicalib.synthetic.blank import render_blank_court
from kalicalib.files import atomic_output
from kalicalib.viz.overlay import draw_court

RAW_SIZE = (2456, 2054)
N_VIEWS = 200
N_ITEMS = 40


class _OneRawFrame:
    """The same raw frame under ``n`` keys (the image stays in memory: decoding not timed)."""

    def __init__(self, frame: Frame, n: int):
        self.frame, self.n, self.split = frame, n, "train"

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        return Frame(self.frame.image, self.frame.camera, f"raw{i}")

    def set_epoch(self, epoch):
        pass


def raw_frame() -> Frame:
    cam = Camera.look_at([1420, 3300, -1000], [850, 700, 0], focal_px=1750.0,
                         image_size=RAW_SIZE, roll_deg=1.0)
    camera = Camera(cam.K, cam.R, cam.T, np.array([-0.09, 0.02, 0.0, 0.0, 0.0]), RAW_SIZE)
    return Frame(draw_court(render_blank_court(camera, RAW_SIZE), camera, thickness=3),
                 camera, "raw")


def _rate(fn, n: int) -> float:
    fn(0)  # warm-up
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return n / (time.perf_counter() - start)


def main() -> dict:
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import torch

    torch.set_num_threads(1)
    source = _OneRawFrame(raw_frame(), N_VIEWS)
    result = {"raw_size": list(RAW_SIZE), "view_size": [960, 540], "cores": 1,
              "machine": platform.processor() or platform.machine(), "target_views_per_s": 50}
    for mode in ("challenge", "undistort"):
        views = ChallengeViews(source, distortion=mode, fixed=False)
        result[f"views_per_s_{mode}"] = _rate(lambda i: views[i], N_VIEWS)
    items = TrainingDataset(ChallengeViews(source, fixed=False))
    result["training_items_per_s"] = _rate(lambda i: items[i], N_ITEMS)
    print(f"challenge views from a {RAW_SIZE[0]}x{RAW_SIZE[1]} raw frame, one core "
          "(target >= 50/s):")
    print(f"  distortion='challenge'  {result['views_per_s_challenge']:.0f} views/s")
    print(f"  distortion='undistort'  {result['views_per_s_undistort']:.0f} views/s")
    print(f"  full training item (view + flip + jitter + normalise + targets) "
          f"{result['training_items_per_s']:.1f} items/s")
    out = Path(__file__).parent / "results" / "views.json"
    with atomic_output(out) as handle:
        handle.write(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
