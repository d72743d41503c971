"""Training items per second on one core at 960×540: what the GPU run's renderer can feed.

Renders the compact items one DataLoader worker of ``train_960.py`` renders (the config's
engine: frame, resize, flip, colour jitter, style, targets as class indices; the network
input is normalised on the GPU), in one process with one OpenCV / torch thread. A worker
builds each of its epoch's arenas once (6 renderers × ``arena_pool`` per epoch of
``train_frames`` items, then cached) but the first ``--items`` items of an epoch build
them far more often, so the arena builds are timed apart and the steady state is
(time without arenas + arenas per epoch × mean build time) / items per epoch; it is
extrapolated to the device machine's 15 rendering workers by frames per CPU second. It
also times the validation's registration of one frame's heatmaps (``register_heatmaps``
without the image, as the run validates). Writes benchmarks/gpu/item_rate.json.

Run: ``python benchmarks/gpu/bench_items.py [--items 120] [--size 960x540] [--workers 15]``
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stream import find_pool, training_stream, worker_init  # noqa: E402

import kalicalib.synthetic.render as render_module  # noqa: E402
from kalicalib.files import write_json  # noqa: E402
from kalicalib.registration import register_heatmaps  # noqa: E402
from kalicalib.training import load_config  # noqa: E402

RESULT = Path(__file__).resolve().parent / "item_rate.json"


class ArenaTimer:
    """Wraps the renderer's ``build_arena``: how many were built, their wall and CPU s."""

    def __init__(self):
        self.count, self.wall_s, self.cpu_s = 0, 0.0, 0.0
        self.build = render_module.build_arena
        render_module.build_arena = self

    def __call__(self, *args, **kwargs):
        wall0, cpu0 = time.perf_counter(), time.process_time()
        try:
            return self.build(*args, **kwargs)
        finally:
            self.count += 1
            self.wall_s += time.perf_counter() - wall0
            self.cpu_s += time.process_time() - cpu0


def registration_ms(config, item: dict, repeats: int) -> float:
    """Median ms of registering one frame's heatmaps: the item's own target, softened."""
    target = np.eye(config.grid.n_channels, dtype=np.float32)[item["labels"].numpy().astype(int)]
    target = target.transpose(2, 0, 1)
    logits = 8.0 * target + np.random.default_rng(0).normal(0, 0.5, target.shape)
    probs = torch.softmax(torch.from_numpy(logits), dim=0).numpy().astype(np.float32)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        register_heatmaps(probs, config.grid, config.input_size)
        times.append(1e3 * (time.perf_counter() - start))
    return float(np.median(times))


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--items", type=int, default=120)
    parser.add_argument("--size", default="960x540")
    parser.add_argument("--workers", type=int, default=15, help="rendering workers to "
                        "extrapolate to")
    parser.add_argument("--config", default="release_gpu960")
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    config = load_config(args.config, overrides={
        "input_size": [w, h], "data": {"synthetic": {"poses": str(find_pool())}}})
    worker_init(0)
    stream = iter(training_stream(config))
    first = next(stream)  # imports
    arenas = ArenaTimer()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(args.items):
        next(stream)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    opts = config.data.synthetic
    renderers = sum(1 for s in opts.courts.values() if s > 0) * (2 if opts.pool_share < 1 else 1)
    per_epoch = renderers * opts.arena_pool
    steady_cpu_s = ((cpu - arenas.cpu_s) / args.items
                    + per_epoch * arenas.cpu_s / max(arenas.count, 1) / opts.train_frames)
    steady_wall_s = ((wall - arenas.wall_s) / args.items
                     + per_epoch * arenas.wall_s / max(arenas.count, 1) / opts.train_frames)
    result = {
        "benchmark": "compact training items (render + augment + targets) of release_gpu960, "
                     "one core",
        "size": [w, h], "items": args.items, "threads": 1,
        "measured_items_per_s": args.items / wall, "measured_items_per_cpu_s": args.items / cpu,
        "arenas_built": arenas.count, "arena_build_ms_mean": 1e3 * arenas.wall_s / max(arenas.count, 1),
        "arenas_per_epoch": per_epoch, "items_per_epoch": opts.train_frames,
        "steady_ms_per_item": 1e3 * steady_wall_s, "steady_cpu_ms_per_item": 1e3 * steady_cpu_s,
        "steady_items_per_s": 1 / steady_wall_s, "steady_items_per_cpu_s": 1 / steady_cpu_s,
        "extrapolated_workers": args.workers,
        "extrapolated_items_per_s": args.workers / steady_cpu_s,
        "val_registration_ms_per_frame": registration_ms(config, first, 5),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared)",
        "load_average_1min": os.getloadavg()[0],
    }
    print(f"{w}x{h}, one core: measured {result['measured_items_per_s']:.1f} items/s "
          f"({result['measured_items_per_cpu_s']:.1f} per CPU s; {arenas.count} arenas built, "
          f"{result['arena_build_ms_mean']:.0f} ms each); steady state "
          f"{result['steady_ms_per_item']:.0f} ms ({result['steady_cpu_ms_per_item']:.0f} CPU ms)"
          f" an item → about {result['extrapolated_items_per_s']:.0f} items/s from "
          f"{args.workers} workers; validation registration "
          f"{result['val_registration_ms_per_frame']:.0f} ms a frame; load average "
          f"{result['load_average_1min']:.2f}")
    write_json(RESULT, result, indent=2)
    print(f"written to {RESULT}")
    return result


if __name__ == "__main__":
    main()
