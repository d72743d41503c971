"""Synthetic frames per second at 960×540 on one core (target ≥ 25 frames/s).

Renders frames 1…N in order with the default appearance (all groups on) as ``kalicalib
render`` does, after one warm-up frame, and writes benchmarks/results/render.json: wall-clock
frames/s and frames per CPU second of this process (the two agree on an idle machine; the
load average says how busy it was).
Run: ``python benchmarks/bench_render.py [--frames 200] [--size 960x540]``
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

from kalicalib.errors import atomic_output
from kalicalib.synthetic.render import SyntheticRenderer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--size", default="960x540")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    cv2.setNumThreads(1)
    renderer = SyntheticRenderer(seed=args.seed, size=(w, h))
    renderer.frame(0)
    times = []
    cpu0 = time.process_time()
    for i in range(1, args.frames + 1):
        t0 = time.perf_counter()
        renderer.frame(i)
        times.append(time.perf_counter() - t0)
    cpu = time.process_time() - cpu0  # this process's CPU time: less sensitive to other jobs
    times = np.array(times)
    result = {
        "benchmark": "synthetic render, default appearance, sequential frames",
        "size": [w, h],
        "frames": int(args.frames),
        "threads": 1,
        "frames_per_s": float(len(times) / times.sum()),
        "frames_per_cpu_s": float(len(times) / cpu),
        "median_ms": float(1000 * np.median(times)),
        "p95_ms": float(1000 * np.percentile(times, 95)),
        "target_frames_per_s": 25.0,
        "machine": platform.processor() or platform.machine(),
        "load_average_1min": os.getloadavg()[0],  # other jobs on the machine slow it down
    }
    print(f"{w}x{h}: {result['frames_per_s']:.1f} frames/s on one core, wall clock "
          f"(median {result['median_ms']:.1f} ms, p95 {result['p95_ms']:.1f} ms); "
          f"{result['frames_per_cpu_s']:.1f} frames per CPU second; "
          f"load average {result['load_average_1min']:.2f}")
    out = Path(__file__).parent / "results" / "render.json"
    with atomic_output(out) as handle:
        json.dump(result, handle, indent=2)
    print(f"written to {out}")


if __name__ == "__main__":
    main()
