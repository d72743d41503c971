"""int8 against fp32 on the appearance hold-out set: the same registration accuracy?

The frames of ``eval_ood.py``'s "appearance hold-out" set (the 164 held-out real poses drawn
with the appearance families training never draws, its seed) are registered by the bundled
model with onnxruntime in int8 (the default on CPU) and in fp32, with the default
post-processing; the official metric of both, paired per frame. The criterion: the int8 mean
and median within 3 % of fp32's.

Usage: nice -n 10 python benchmarks/eval_int8.py [--frames N] [--weights W]
       python benchmarks/eval_int8.py --rescore results/int8_accuracy.json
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
from kalicalib.files import load_json, read_image, write_json  # noqa: E402
from kalicalib.metric import per_image_errors_cm, summarize  # noqa: E402
from kalicalib.registration import Registrar  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "int8_accuracy.json"


def compare(errors: dict) -> dict:
    """The paired comparison of int8 and fp32 per-frame errors (cm)."""
    from scipy.stats import wilcoxon

    f, i = (np.asarray(errors[p], float) for p in ("fp32", "int8"))
    n = len(f)
    summary = {p: summarize(np.asarray(e, float), 0).as_dict() for p, e in errors.items()}
    ratio = {stat: summary["int8"][key] / summary["fp32"][key]
             for stat, key in (("mean", "mse_cm"), ("median", "median_cm"))}
    diff = i - f
    rng = np.random.default_rng(0)
    boot = [float(np.mean(diff[rng.integers(0, n, n)])) for _ in range(2000)]
    worst = int(np.argmax(np.maximum(f, i)))
    return {"frames": n, "summary": summary, "int8_over_fp32": ratio,
            "within_3_percent": bool(all(abs(r - 1) <= 0.03 for r in ratio.values())),
            "paired_mean_difference_cm": float(np.mean(diff)),
            "paired_95_interval_cm": [float(np.percentile(boot, 2.5)),
                                      float(np.percentile(boot, 97.5))],
            "frames_differing_by_over_5_cm": int(np.sum(np.abs(diff) > 5)),
            "frames_int8_better_by_0_5_cm": int(np.sum(diff < -0.5)),
            "frames_int8_worse_by_0_5_cm": int(np.sum(diff > 0.5)),
            "frames_within_0_5_cm": int(np.sum(np.abs(diff) <= 0.5)),
            "wilcoxon_p": float(wilcoxon(i, f).pvalue),
            "without_the_worst_frame": {"frame": worst,
                                        "fp32_mean_cm": float(np.delete(f, worst).mean()),
                                        "int8_mean_cm": float(np.delete(i, worst).mean())},
            "per_image_cm": {p: [float(v) for v in e] for p, e in errors.items()}}


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the bundled model")
    parser.add_argument("--frames", type=int, default=164, help="the first N frames")
    parser.add_argument("--work", default="/tmp/kalicalib-ood-eval")
    parser.add_argument("--rescore", metavar="RESULTS",
                        help="recompute the comparison from a results file's per-image errors")
    args = parser.parse_args()
    if args.rescore:
        result = load_json(args.rescore)
        result.update(compare(result["per_image_cm"]))
        write_json(RESULTS, result, indent=1)
        return _report(result)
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
    result = {"set": "appearance hold-out (eval_ood.py)", "seed": HELD_OUT_SEED,
              "weights": args.weights or "bundled", **compare(errors)}
    write_json(RESULTS, result, indent=1)
    return _report(result)


def _report(result: dict) -> dict:
    summary, ratio = result["summary"], result["int8_over_fp32"]
    for p in ("fp32", "int8"):
        print(f"{p}: mean {summary[p]['mse_cm']:.1f} cm, median {summary[p]['median_cm']:.2f} cm")
    print(f"int8 / fp32: mean {ratio['mean']:.3f}, median {ratio['median']:.3f}; paired mean "
          f"difference {result['paired_mean_difference_cm']:.2f} cm, 95 % "
          f"{result['paired_95_interval_cm']}; better / worse / same: "
          f"{result['frames_int8_better_by_0_5_cm']} / {result['frames_int8_worse_by_0_5_cm']}"
          f" / {result['frames_within_0_5_cm']}; Wilcoxon p {result['wilcoxon_p']:.2f}; "
          f"without the worst frame {result['without_the_worst_frame']} → {RESULTS}")
    return result


if __name__ == "__main__":
    main()
