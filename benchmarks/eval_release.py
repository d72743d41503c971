"""Held-out evaluation of a release model (docs/MODEL.md): synthetic frames rendered from the
real poses of ../shared/data/poses/dsr_val.json (never used in training) with a seed no
training run uses, registered by `kalicalib predict`, scored by `kalicalib evaluate`, next to
the constant mean training camera of the same checkpoint.

Usage: python benchmarks/eval_release.py [--weights W] [--work DIR] [--seed S] [--post single|default]
(the out-of-distribution figures are benchmarks/eval_ood.py's)
Writes benchmarks/results/release_eval.json and docs/release_confidence.png (error against
the registration's confidence, and the mean error of the frames kept above a confidence
threshold), and prints the commands and the figures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
POSES = REPO.parent / "shared" / "data" / "poses" / "dsr_val.json"
HELD_OUT_SEED = 990001


def run(cmd: list[str]) -> str:
    print("$", " ".join(cmd), flush=True)
    start = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    print(f"  ({time.perf_counter() - start:.0f} s)", flush=True)
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the bundled model")
    parser.add_argument("--work", default="/tmp/kalicalib-release-eval")
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED)
    parser.add_argument("--post", choices=("single", "default"), default="single",
                        help="post-processing: the single RANSAC pass the training stages were "
                             "compared with (default), or predict's default (voting + refinement)")
    args = parser.parse_args()
    if not POSES.is_file():
        sys.exit(f"{POSES}: the held-out poses are not available")
    work = Path(args.work)
    cli = [sys.executable, "-m", "kalicalib.cli"]
    render_dir, pred_dir = work / "heldout", work / "pred"
    if not (render_dir / "ground_truth.json").is_file():
        run(cli + ["render", "--poses", str(POSES), "--out", str(render_dir), "--seed", str(args.seed)])
    weights = ["--weights", args.weights] if args.weights else []
    post = [] if args.post == "default" else ["--no-voting", "--no-refine"]
    run(cli + ["predict", str(render_dir / "images"), "--out", str(pred_dir)] + weights + post)
    gt = str(render_dir / "ground_truth.json")
    model = json.loads(run(cli + ["evaluate", str(pred_dir / "predictions.json"), gt, "--json"]))

    # The constant baseline: the checkpoint's own mean training camera for every frame.
    from kalicalib.challenge import read_ground_truth_P, write_predictions
    from kalicalib.registration import Registrar, mean_camera

    registrar = Registrar.from_checkpoint(args.weights)
    size, gt_P = read_ground_truth_P(gt)
    fallback = registrar.fallback_camera.resized(size) if registrar.fallback_camera \
        else mean_camera(size)
    constant_path = work / "constant_predictions.json"
    write_predictions(constant_path, [fallback] * len(gt_P))
    constant = json.loads(run(cli + ["evaluate", str(constant_path), gt, "--json"]))
    statuses = [e.get("status") for e in json.loads((pred_dir / "predictions.json").read_text())]
    result = {"weights": args.weights or "bundled", "seed": args.seed, "poses": str(POSES.name),
              "post": args.post,
              "model": model, "mean_camera": constant,
              "status_counts": {s: statuses.count(s) for s in sorted(set(map(str, statuses)))}}
    result["confidence"] = confidence_study(pred_dir, gt, REPO / "docs" / "release_confidence.png")
    print(json.dumps(result, indent=2))
    out = REPO / "benchmarks" / "results" / "release_eval.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    return result


def confidence_study(pred_dir: Path, gt: str, png: Path) -> dict:
    """How well ``confidence`` ranks the frames: Spearman ρ against the error, and the mean
    error of the most confident 100 / 90 / 80 / 70 / 50 % of the frames."""
    import numpy as np

    from kalicalib.challenge import read_ground_truth_P, read_predictions_P
    from kalicalib.metric import per_image_errors_cm
    from kalicalib.files import natural_key

    size, gt_P = read_ground_truth_P(gt)
    errors = per_image_errors_cm(read_predictions_P(pred_dir / "predictions.json"), gt_P, *size)
    records = sorted((p for p in pred_dir.glob("*.json") if p.name != "predictions.json"),
                     key=natural_key)  # predict's input order
    conf = np.array([json.loads(p.read_text()).get("confidence", 0.0) for p in records])
    order = np.argsort(-conf, kind="stable")
    kept = {f"{int(f * 100)}%": float(errors[order[:max(1, int(round(f * len(conf))))]].mean())
            for f in (1.0, 0.9, 0.8, 0.7, 0.5)}
    ranks = [np.argsort(np.argsort(v, kind="stable")) for v in (conf, errors)]
    rho = float(np.corrcoef(*ranks)[0, 1])  # Spearman (ties broken by order)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    axes[0].scatter(conf, np.minimum(errors, 1000), s=10)
    axes[0].set(xlabel="registration confidence", ylabel="error (cm, clipped at 1000)",
                yscale="log", title=f"held-out frames (Spearman ρ = {rho:.2f})")
    fractions = np.arange(1, len(conf) + 1) / len(conf)
    axes[1].plot(fractions * 100, np.cumsum(errors[order]) / np.arange(1, len(conf) + 1))
    axes[1].set(xlabel="% of frames kept (most confident first)", ylabel="mean error (cm)",
                title="keeping the confident frames")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return {"spearman_rho": rho, "mean_cm_of_most_confident": kept}


if __name__ == "__main__":
    main()
