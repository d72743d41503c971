"""Models and post-processing choices judged on the tuning sets, never on the held-out poses.

The tuning sets are frames of the *training* pose pool (``dsr_val_2022-04.json``; the
held-out ``dsr_val.json`` is never read), flipped at random and re-zoomed, 192 frames each:

- ``pool 0.8–1.25, hold-out looks`` (seed 101) and ``pool 1.4–2.2, hold-out looks`` (seed
  102): the appearance families training never draws, at challenge-like and tight zooms;
- ``pool 0.8–1.25, training looks`` (seed 103) and ``pool 1.4–2.2, training looks`` (seed
  104): the training families, for forgetting, at both zooms.

``--courts nba ncaa`` adds the two 0.8–1.25 sets drawn on those courts (the poses moved to
face the court's centre, half the frames, seeds +10 for NBA and +20 for NCAA): the models'
question there is the court, not the zoom.

Each model registers every frame through :class:`~kalicalib.registration.Registrar` with
the default post-processing and again without the second opinion. Frames are rendered once
into ``--work``. ``--paired A.json B.json`` compares two result files frame by frame: per set
and over all frames, the mean difference A − B with its 95 % bootstrap interval.

Usage: python benchmarks/eval_tuning_sets.py [--weights W ...] [--frames 192] [--sets S ...]
       [--courts fiba nba ncaa] [--default-only] [--out F]
       python benchmarks/eval_tuning_sets.py --paired A.json B.json [--out F]
→ prints a table, writes results/tuning_sets.json (per-frame errors included).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from kalicalib.court import court_named
from kalicalib.files import write_json
from kalicalib.jobs.render import render_dataset
from kalicalib.metric import compare_paired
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
COURT_SETS = ("pool 0.8–1.25, hold-out looks", "pool 0.8–1.25, training looks")
COURT_SEED_OFFSET = {"fiba": 0, "nba": 10, "ncaa": 20}


def court_sets(courts, sets, frames: int) -> dict:
    """Set name → (court, re-zoom, families, seed, frames) for the sets asked."""
    out = {}
    for court in courts:
        for name in sets if court == "fiba" else [s for s in COURT_SETS if s in sets]:
            rezoom, families, seed = SETS[name]
            key = name if court == "fiba" else f"{name} [{court}]"
            out[key] = (court, rezoom, families, seed + COURT_SEED_OFFSET[court],
                        frames if court == "fiba" else frames // 2)
    return out


def set_folder(work: Path, court: str, seed: int) -> Path:
    return work / (f"seed{seed}" if court == "fiba" else f"{court}_seed{seed}")


def render_set(folder: Path, rezoom, families: str, seed: int, frames: int,
               court: str = "fiba") -> None:
    """The set's frames as ``kalicalib render`` writes them (``images/<i>.png``,
    ``ground_truth.json``), once."""
    if (folder / "ground_truth.json").is_file():
        return
    spec = court_named(court)
    pool = PosePool.from_file(POOL, seed=seed, flip=True, rezoom=rezoom, court=spec)
    renderer = SyntheticRenderer(seed=seed, poses=pool, court=spec,
                                 appearance=AppearanceConfig(families=families))
    render_dataset(folder, renderer, frames)


def evaluate(folder: Path, registrar: Registrar, desc: str) -> dict:
    """eval_ood.py's measurement of one folder, in this file's fields."""
    r = eval_ood.evaluate(folder, registrar, desc)
    return {"mean_cm": r["mse_cm"], "median_cm": r["median_cm"], "fallbacks": r["fallbacks"],
            "per_image_cm": [round(e, 4) for e in r["per_image_cm"]]}


def paired(first: Path, second: Path) -> dict:
    """Two result files' rows (each file's first row per set) compared frame by frame."""
    rows = [{name: next(iter(models.values()))["per_image_cm"]
             for name, models in json.loads(Path(f).read_text())["sets"].items()}
            for f in (first, second)]
    names = [n for n in rows[0] if n in rows[1]]
    if not names:
        sys.exit(f"--paired: {first} and {second} share no set")
    out = {"first": str(first), "second": str(second), "sets": {}}
    everything = ("all frames", np.concatenate([rows[0][n] for n in names]),
                  np.concatenate([rows[1][n] for n in names]))
    for name, a, b in [(n, rows[0][n], rows[1][n]) for n in names] + [everything]:
        c = compare_paired(a, b)
        out["sets"][name] = {"first_mean_cm": float(np.mean(a)),
                             "second_mean_cm": float(np.mean(b)), **c.as_dict()}
        ci = "—" if c.ci95_cm is None else "{:+.2f} … {:+.2f}".format(*c.ci95_cm)
        print(f"| {name} ({c.n}) | {np.mean(a):.2f} | {np.mean(b):.2f} | "
              f"{c.mean_difference_cm:+.2f} | {ci} | {c.better} / {c.worse} |", flush=True)
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", nargs="+", default=["bundled"],
                        help="release files; 'bundled' is the bundled model")
    parser.add_argument("--frames", type=int, default=192)
    parser.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    parser.add_argument("--courts", nargs="+", default=["fiba"], choices=list(COURT_SEED_OFFSET))
    parser.add_argument("--paired", nargs=2, metavar=("A.json", "B.json"), type=Path,
                        help="compare two result files frame by frame instead")
    parser.add_argument("--default-only", action="store_true",
                        help="skip the runs without the second opinion")
    parser.add_argument("--work", default="/tmp/kalicalib-tuning-sets")
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "tuning_sets.json"))
    args = parser.parse_args()
    if args.paired:
        result = paired(*args.paired)
        write_json(args.out, result, indent=1)
        return result
    if not POOL.is_file():
        sys.exit(f"{POOL}: the training pose pool is not available")
    work = Path(args.work) / str(args.frames)
    sets = court_sets(args.courts, args.sets, args.frames)
    for court, rezoom, families, seed, frames in sets.values():
        render_set(set_folder(work, court, seed), rezoom, families, seed, frames, court)
    result = {"pool": POOL.name, "frames": args.frames, "sets": {}}
    for weights in args.weights:
        for second_opinion in (True,) if args.default_only else (True, False):
            registrar = Registrar.from_checkpoint(None if weights == "bundled" else weights)
            if not second_opinion:
                registrar.config = dataclasses.replace(registrar.config, second_opinion_below=0.0)
            row = f"{weights}{'' if second_opinion else ', no second opinion'}"
            for name, (court, _, _, seed, _) in sets.items():
                figures = evaluate(set_folder(work, court, seed), registrar.for_court(court),
                                   f"{name} / {row}")
                result["sets"].setdefault(name, {})[row] = figures
                print(f"| {name} | {row} | {figures['mean_cm']:.2f} | {figures['median_cm']:.2f} "
                      f"| {figures['fallbacks']} |", flush=True)
    write_json(args.out, result, indent=1)
    return result


if __name__ == "__main__":
    main()
