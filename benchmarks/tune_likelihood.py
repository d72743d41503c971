"""The likelihood chooser's decisions, made on tuning sets and never on the held-out poses.

Tuning sets (frames of the *training* pose pool ``dsr_val_2022-04.json``, flipped at random
and re-zoomed; the held-out ``dsr_val.json`` is never read), rendered by
``eval_tuning_sets.py``'s code with its seeds:

- ``pool 0.8–1.25, hold-out looks`` (seed 101) and ``pool 1.4–2.2, hold-out looks`` (seed
  102): appearance families training never draws, at challenge-like and tight zooms;
- ``pool 0.8–1.25, training looks`` (seed 103): the training families.

``cache`` runs the networks once per frame and stores their softmax heatmaps (float16) —
each expert's reading of the image and the bundled model's reading of the mirrored image —
so that post-processing variants are compared on the same network outputs.
``evaluate`` registers every cached frame under each named post-processing variant and
prints the official metric (mean, median, frames beyond 1 m).

Usage: python benchmarks/tune_likelihood.py cache [--frames 96] [--experts bundled V1.pt]
       python benchmarks/tune_likelihood.py evaluate --variants A B ... [--out F]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))

from kalicalib.challenge import read_ground_truth_P  # noqa: E402
from kalicalib.files import read_image  # noqa: E402
from kalicalib.registration import Registrar  # noqa: E402
from kalicalib.registration.keypoints import softmax  # noqa: E402

import eval_tuning_sets  # noqa: E402

SETS = {
    "pool 0.8–1.25, hold-out looks": ((0.8, 1.25), "holdout", 101),
    "pool 1.4–2.2, hold-out looks": ((1.4, 2.2), "holdout", 102),
    "pool 0.8–1.25, training looks": ((0.8, 1.25), "train", 103),
}


def cache(work: Path, frames: int, experts: list[str]) -> None:
    registrars = [Registrar.from_checkpoint(None if e == "bundled" else e, backend="torch")
                  for e in experts]
    for name, (rezoom, families, seed) in SETS.items():
        folder = work / f"seed{seed}"
        eval_tuning_sets.render_set(folder, rezoom, families, seed, frames)
        out = folder / "probs"
        out.mkdir(exist_ok=True)
        for i in tqdm(range(frames), desc=name, unit="img"):
            target = out / f"{i}.npz"
            if target.is_file():
                continue
            image = read_image(folder / "images" / f"{i}.png")
            readings = {}
            for e, reg in enumerate(registrars):
                lg = np.asarray(reg.network(reg.preprocess([image])))[0]
                readings[f"expert{e}"] = softmax(lg, axis=0).astype(np.float16)
            readings["mirror0"] = registrars[0]._mirrored_probs([image])[0].astype(np.float16)
            tmp = out / f".{i}.tmp.npz"
            np.savez(tmp, **readings)
            tmp.rename(target)


def load_set(work: Path, seed: int):
    folder = work / f"seed{seed}"
    size, gt = read_ground_truth_P(folder / "ground_truth.json")
    return folder, size, gt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("cache")
    c.add_argument("--frames", type=int, default=96)
    c.add_argument("--experts", nargs="+", default=["bundled"])
    c.add_argument("--work", type=Path, default=Path("/work/tune36/sets"))
    args = parser.parse_args()
    if args.command == "cache":
        cache(args.work, args.frames, args.experts)


if __name__ == "__main__":
    main()
