"""Models and post-processing choices judged on the tuning sets, never on the held-out poses.

The tuning sets are frames of the *training* pose pool (``dsr_val_2022-04.json``; the
held-out ``dsr_val.json`` is never read), flipped at random and re-zoomed, 192 frames each:

- ``pool 0.8–1.25, hold-out looks`` (seed 101) and ``pool 1.4–2.2, hold-out looks`` (seed
  102): the appearance families training never draws, at challenge-like and tight zooms;
- ``pool 0.8–1.25, training looks`` (seed 103) and ``pool 1.4–2.2, training looks`` (seed
  104): the training families, for forgetting, at both zooms.

Each model registers every frame through :class:`~kalicalib.registration.Registrar` with
the default post-processing and again without the second opinion. Frames are rendered once
into ``--work``.

Usage: python benchmarks/eval_tuning_sets.py [--weights W ...] [--frames 192] [--sets S ...]
       [--default-only] [--out F]
→ prints a table, writes results/tuning_sets.json (per-frame errors included).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from kalicalib.files import write_json
from kalicalib.jobs.render import render_dataset
from kalicalib.registration import Registrar
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.synthetic.poses import PosePool

import eval_ood  # the held-out evaluation beside this script: the same measurement

REPO = Path(__file__).resolve().parents[1]
POOL = REPO.parent / "shared" / "data" / "poses" / "dsr_val_2022-04.json"
SETS = {  # name: (re-zoom range, appearance families, seed)
    "pool 0.8–1.25, hold-out looks": ((0.8, 1.25), "holdout", 101),
    "pool 1.4–2.2, hold-out looks": ((1.4, 2.2), "holdout", 102),
    "pool 0.8–1.25, training looks": ((0.8, 1.25), "train", 103),
    "pool 1.4–2.2, training looks": ((1.4, 2.2), "train", 104),
}


def render_set(folder: Path, rezoom, families: str, seed: int, frames: int) -> None:
    """The set's frames as ``kalicalib render`` writes them (``images/<i>.png``,
    ``ground_truth.json``), once."""
    if (folder / "ground_truth.json").is_file():
        return
    pool = PosePool.from_file(POOL, seed=seed, flip=True, rezoom=rezoom)
    renderer = SyntheticRenderer(seed=seed, poses=pool,
                                 appearance=AppearanceConfig(families=families))
    render_dataset(folder, renderer, frames)


def evaluate(folder: Path, registrar: Registrar, desc: str) -> dict:
    """eval_ood.py's measurement of one folder, in this file's fields."""
    r = eval_ood.evaluate(folder, registrar, desc)
    return {"mean_cm": r["mse_cm"], "median_cm": r["median_cm"], "fallbacks": r["fallbacks"],
            "per_image_cm": [round(e, 4) for e in r["per_image_cm"]]}


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", nargs="+", default=["bundled"],
                        help="release files; 'bundled' is the bundled model")
    parser.add_argument("--frames", type=int, default=192)
    parser.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    parser.add_argument("--default-only", action="store_true",
                        help="skip the runs without the second opinion")
    parser.add_argument("--work", default="/tmp/kalicalib-tuning-sets")
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "tuning_sets.json"))
    args = parser.parse_args()
    if not POOL.is_file():
        sys.exit(f"{POOL}: the training pose pool is not available")
    work = Path(args.work) / str(args.frames)
    for name in args.sets:
        rezoom, families, seed = SETS[name]
        render_set(work / f"seed{seed}", rezoom, families, seed, args.frames)
    result = {"pool": POOL.name, "frames": args.frames, "sets": {}}
    for weights in args.weights:
        for second_opinion in (True,) if args.default_only else (True, False):
            registrar = Registrar.from_checkpoint(None if weights == "bundled" else weights)
            if not second_opinion:
                registrar.config = dataclasses.replace(registrar.config, second_opinion_below=0.0)
            row = f"{weights}{'' if second_opinion else ', no second opinion'}"
            for name in args.sets:
                seed = SETS[name][2]
                figures = evaluate(work / f"seed{seed}", registrar, f"{name} / {row}")
                result["sets"].setdefault(name, {})[row] = figures
                print(f"| {name} | {row} | {figures['mean_cm']:.2f} | {figures['median_cm']:.2f} "
                      f"| {figures['fallbacks']} |", flush=True)
    write_json(args.out, result, indent=1)
    return result


if __name__ == "__main__":
    main()
