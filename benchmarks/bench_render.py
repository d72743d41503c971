"""Synthetic frames per second at 960×540 on one core (target ≥ 25 frames/s).

Renders frames 1…N in order with the default appearance (all groups on) as ``kalicalib
render`` does (arena textures are built inside the timed frames, every 32 frames), after one
warm-up frame, in ``--passes`` passes with a fresh renderer each. It writes
benchmarks/results/render.json with the wall-clock frames/s of every pass and the
"best-of-passes" figure (each frame's fastest pass: the cost without other jobs' interference
on a shared machine), plus frames per CPU second and the load average.
Run: ``python benchmarks/bench_render.py [--frames 200] [--passes 3] [--size 960x540]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from kalicalib.files import atomic_output
from kalicalib.synthetic.render import SyntheticRenderer


def one_pass(seed: int, size: tuple[int, int], frames: int) -> tuple[np.ndarray, float]:
    """(per-frame wall seconds, CPU seconds) of rendering frames 1…frames."""
    renderer = SyntheticRenderer(seed=seed, size=size)
    renderer.frame(0)
    times = []
    cpu0 = time.process_time()
    for i in range(1, frames + 1):
        t0 = time.perf_counter()
        renderer.frame(i)
        times.append(time.perf_counter() - t0)
    return np.array(times), time.process_time() - cpu0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--size", default="960x540")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    cv2.setNumThreads(1)
    runs = [one_pass(args.seed, (w, h), args.frames) for _ in range(args.passes)]
    walls = np.stack([t for t, _ in runs])
    best = walls.min(axis=0)
    result = {
        "benchmark": "synthetic render, default appearance, sequential frames",
        "size": [w, h],
        "frames": int(args.frames),
        "passes": int(args.passes),
        "threads": 1,
        "frames_per_s_per_pass": [float(args.frames / t.sum()) for t in walls],
        "frames_per_s_best_of_passes": float(args.frames / best.sum()),
        "median_ms_best": float(1000 * np.median(best)),
        "p95_ms_best": float(1000 * np.percentile(best, 95)),
        "frames_per_cpu_s_per_pass": [float(args.frames / cpu) for _, cpu in runs],
        "target_frames_per_s": 25.0,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared)",
        "load_average_1min": os.getloadavg()[0],
    }
    passes = ", ".join(f"{v:.1f}" for v in result["frames_per_s_per_pass"])
    print(f"{w}x{h} on one core: {result['frames_per_s_best_of_passes']:.1f} frames/s "
          f"(best of {args.passes} passes per frame; median {result['median_ms_best']:.1f} ms, "
          f"p95 {result['p95_ms_best']:.1f} ms); wall clock per pass: {passes} frames/s; "
          f"load average {result['load_average_1min']:.2f}")
    out = Path(__file__).parent / "results" / "render.json"
    with atomic_output(out) as handle:
        json.dump(result, handle, indent=2)
    print(f"written to {out}")


if __name__ == "__main__":
    main()
