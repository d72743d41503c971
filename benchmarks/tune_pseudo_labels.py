"""The pseudo-label thresholds of ``kalicalib adapt``, chosen on the project's own frames.

Frames are rendered from the built-in pose sampler in the appearance hold-out families
(``kalicalib render --random N --appearance holdout --seed 660001``: neither the evaluation
poses of ``eval_ood.py`` nor the adaptation frames of ``bench_adapt.py``), registered by the
bundled model as ``kalicalib adapt`` registers them, and judged (:mod:`kalicalib.adapt.pseudo`)
under a grid of (min_confidence, min_alignment). A threshold is safe when no kept frame is
off by more than ``--max-error-cm`` (a wrong label teaches the wrong thing); among the safe
ones the table shows how many frames each keeps.

Usage: python benchmarks/tune_pseudo_labels.py [--frames 200] [--work DIR]
Writes benchmarks/results/pseudo_labels.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kalicalib.adapt.pseudo import PseudoLabelConfig, judge, rejection
from kalicalib.challenge import read_ground_truth_P
from kalicalib.files import read_image
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import Registrar

REPO = Path(__file__).resolve().parents[1]
SEED = 660001


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--work", default="/tmp/adapt/tune_holdout")
    parser.add_argument("--max-error-cm", type=float, default=25.0)
    args = parser.parse_args()
    work = Path(args.work)
    if not (work / "ground_truth.json").is_file():
        subprocess.run([sys.executable, "-m", "kalicalib.cli", "render", "--random",
                        str(args.frames), "--appearance", "holdout", "--seed", str(SEED),
                        "--out", str(work), "--quiet"], check=True)
    size, gt = read_ground_truth_P(work / "ground_truth.json")
    registrar = Registrar.from_checkpoint(backend="auto")
    loose = PseudoLabelConfig(min_confidence=0.0, min_alignment=0.0)
    rows = []
    for i in tqdm(range(len(gt)), desc="register + judge", unit="frame"):
        image = read_image(work / "images" / f"{i}.png")
        reg = registrar.register(image)
        verdict = judge(reg, image, loose)
        error = float(per_image_errors_cm(reg.camera.P[None], gt[i:i + 1], *size)[0])
        rows.append({**verdict.as_dict(), "error_cm": error, "ok": reg.ok,
                     "refined": bool((reg.refinement or {}).get("accepted", False))})
    grid = []
    for min_confidence in (0.3, 0.4, 0.5, 0.6, 0.7):
        for min_alignment in (0.7, 0.8, 0.85, 0.9, 0.95):
            config = dataclasses.replace(loose, min_confidence=min_confidence,
                                         min_alignment=min_alignment)
            kept = [r for r in rows if r["ok"] and not rejection(
                r["refined"], r["confidence"], r["alignment"], r["samples"], config)]
            errors = np.array([r["error_cm"] for r in kept])
            grid.append({"min_confidence": min_confidence, "min_alignment": min_alignment,
                         "kept": len(kept), "kept_share": len(kept) / len(rows),
                         "max_error_cm": float(errors.max()) if len(kept) else None,
                         "mean_error_cm": float(errors.mean()) if len(kept) else None,
                         "over_10cm": int((errors > 10).sum()),
                         "safe": bool(len(kept) and errors.max() <= args.max_error_cm)})
    default = PseudoLabelConfig()
    chosen = next(g for g in grid if g["min_confidence"] == default.min_confidence
                  and g["min_alignment"] == default.min_alignment)
    all_errors = np.array([r["error_cm"] for r in rows])
    result = {"frames": len(rows), "seed": SEED, "appearance": "holdout",
              "max_error_cm_allowed": args.max_error_cm,
              "all_frames": {"mean_error_cm": float(all_errors.mean()),
                             "median_error_cm": float(np.median(all_errors)),
                             "over_25cm": int((all_errors > 25).sum())},
              "default": dataclasses.asdict(default), "default_row": chosen, "grid": grid,
              "per_frame": rows}
    path = REPO / "benchmarks" / "results" / "pseudo_labels.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"all {len(rows)} frames: mean {all_errors.mean():.1f} cm, "
          f"{int((all_errors > 25).sum())} over 25 cm")
    print("| min confidence | min alignment | kept | max error cm | mean error cm | > 10 cm | safe |")
    print("|---:|---:|---:|---:|---:|---:|---|")
    for g in grid:
        fmt = (lambda v: "–" if v is None else f"{v:.1f}")
        print(f"| {g['min_confidence']} | {g['min_alignment']} | {g['kept']} | "
              f"{fmt(g['max_error_cm'])} | {fmt(g['mean_error_cm'])} | {g['over_10cm']} | "
              f"{'yes' if g['safe'] else 'no'} |")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
