"""Time the official metric on 10 000 predictions (target: under a second).

Usage: python benchmarks/bench_metric.py  → prints the figures, writes results/metric.json.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np

from kalicalib.camera import Camera
from kalicalib.metric import per_image_errors_cm

N = 10_000


def _time_cli(cams) -> float:
    import contextlib
    import io
    import tempfile

    from kalicalib.challenge import write_ground_truth, write_predictions
    from kalicalib.cli import main as cli_main

    with tempfile.TemporaryDirectory() as tmp:
        gt, pred = Path(tmp) / "gt.json", Path(tmp) / "pred.json"
        write_ground_truth(gt, [cams[i % 100] for i in range(N)])
        write_predictions(pred, [cams[(i + 1) % 100] for i in range(N)])
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            cli_main(["evaluate", str(pred), str(gt), "--json"])
        return time.perf_counter() - start


def main() -> dict:
    rng = np.random.default_rng(0)
    cams = [Camera.look_at([1400, 3000, -1000], [x, y, 0], f, (960, 540))
            for x, y, f in zip(rng.uniform(300, 2500, 100), rng.uniform(400, 1100, 100),
                               rng.uniform(900, 3000, 100))]
    gt = np.stack([cams[i % 100].P for i in range(N)])
    pred = gt * (1 + rng.normal(0, 1e-3, gt.shape))
    pred[::10] = np.nan  # 10 % missing
    timings = []
    for _ in range(5):
        start = time.perf_counter()
        errors = per_image_errors_cm(pred, gt)
        timings.append(time.perf_counter() - start)
    cli_s = _time_cli(cams)
    result = {"n_predictions": N, "cli_evaluate_s": cli_s, "best_s": min(timings), "median_s": float(np.median(timings)),
              "mean_error_cm": float(errors.mean()), "machine": platform.processor() or platform.machine()}
    print(f"official metric on {N} predictions: best {result['best_s'] * 1e3:.1f} ms, "
          f"median {result['median_s'] * 1e3:.1f} ms (target < 1000 ms)")
    print(f"kalicalib evaluate on {N} predictions (JSON parsing included): {cli_s:.2f} s")
    out = Path(__file__).parent / "results" / "metric.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
