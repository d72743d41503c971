"""int8 against fp32 on the appearance hold-out set: the same registration accuracy?

The frames of ``eval_ood.py``'s "appearance hold-out" set (the 164 held-out real poses drawn
with the appearance families training never draws, its seed) are registered by the bundled
model with onnxruntime in int8 (the default on CPU) and in fp32, with the default
post-processing; the official metric of both, paired per frame. The criterion: the int8 mean
and median within 3 % of fp32's.

Usage: nice -n 10 python benchmarks/eval_int8.py [--frames N] [--weights W]
→ prints the figures, writes results/int8_accuracy.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).parent))
from eval_ood import HELD_OUT_SEED, POSES, REPO, render  # noqa: E402

from kalicalib.challenge import read_ground_truth_P  # noqa: E402
from kalicalib.files import read_image, write_json  # noqa: E402
from kalicalib.metric import per_image_errors_cm, summarize  # noqa: E402
from kalicalib.registration import Registrar  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "int8_accuracy.json"


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the bundled model")
    parser.add_argument("--frames", type=int, default=164, help="the first N frames")
    parser.add_argument("--work", default="/tmp/kalicalib-ood-eval")
    args = parser.parse_args()
    if not POSES.is_file():
        sys.exit(f"{POSES}: the held-out poses are not available")
    folder = render(Path(args.work) / "holdout", "holdout", HELD_OUT_SEED)
    size, gt = read_ground_truth_P(folder / "ground_truth.json")
    n = min(args.frames, len(gt))
    registrars = {p: Registrar.from_checkpoint(args.weights, backend="auto", precision=p)
                  for p in ("int8", "fp32")}
    assert registrars["int8"].network.precision == "int8", "the int8 model was refused"
    cameras = {p: [] for p in registrars}
    for i in tqdm(range(n), desc="int8 / fp32", unit="img"):
        image = read_image(folder / "images" / f"{i}.png")
        for p, registrar in registrars.items():
            cameras[p].append(registrar.register(image).camera.P)
    errors = {p: per_image_errors_cm(np.stack(c), gt[:n], *size) for p, c in cameras.items()}
    summary = {p: summarize(e, 0).as_dict() for p, e in errors.items()}
    ratio = {stat: summary["int8"][key] / summary["fp32"][key]
             for stat, key in (("mean", "mse_cm"), ("median", "median_cm"))}
    diff = errors["int8"] - errors["fp32"]
    rng = np.random.default_rng(0)
    boot = [float(np.mean(diff[rng.integers(0, n, n)])) for _ in range(2000)]
    result = {"set": "appearance hold-out (eval_ood.py)", "seed": HELD_OUT_SEED, "frames": n,
              "weights": args.weights or "bundled", "summary": summary,
              "int8_over_fp32": ratio, "within_3_percent": bool(
                  all(abs(r - 1) <= 0.03 for r in ratio.values())),
              "paired_mean_difference_cm": float(np.mean(diff)),
              "paired_95_interval_cm": [float(np.percentile(boot, 2.5)),
                                        float(np.percentile(boot, 97.5))],
              "frames_differing_by_over_5_cm": int(np.sum(np.abs(diff) > 5)),
              "per_image_cm": {p: [float(v) for v in e] for p, e in errors.items()}}
    write_json(RESULTS, result, indent=1)
    for p in ("fp32", "int8"):
        print(f"{p}: mean {summary[p]['mse_cm']:.1f} cm, median {summary[p]['median_cm']:.2f} cm")
    print(f"int8 / fp32: mean {ratio['mean']:.3f}, median {ratio['median']:.3f}; paired mean "
          f"difference {result['paired_mean_difference_cm']:.2f} cm, 95 % "
          f"{result['paired_95_interval_cm']} → {RESULTS}")
    return result


if __name__ == "__main__":
    main()
