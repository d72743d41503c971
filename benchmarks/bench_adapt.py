"""Venue adaptation where the bundled model has never been: the appearance hold-out families.

1. The "venue's footage": ``kalicalib render --random N --appearance holdout --seed 550001``
   (the pose sampler, so neither the evaluation poses nor their seed; its labels are never
   read).
2. ``kalicalib adapt`` on those frames (``--budget-minutes``, ``--rounds``; defaults as the
   CLI's), timed end to end.
3. The bundled and the adapted model through ``eval_ood.py`` with the default
   post-processing (vote+refine): the hold-out set (dsr_val.json poses in the hold-out
   families, seed 990001) and the in-distribution set (the same poses, training families).
4. Video where it will be used: ``--sequences N`` (default 2) hold-out sequences that
   adaptation did not see (``kalicalib render --sequence N --seed 560001``, each its own
   arena of the hold-out families, 200 frames, 3 shots), registered frame by frame (every
   third frame) and through ``kalicalib video`` by each model (``bench_adapt_venue.py``'s
   measures). The footage here is stills of many arenas, so no sequence shares its arena;
   ``bench_adapt_venue.py`` measures one venue.

Usage: python benchmarks/bench_adapt.py [--frames 400] [--budget-minutes 15] [--rounds 2]
       [--work DIR] [--skip-adapt] [--tag T] [--sequences 2]
Writes benchmarks/results/adapt.json; the two eval_ood files it reads are cached in WORK
(``eval_bundled.json``, ``eval_adapted.json``). With ``--tag T`` the results go to
adapt_T.json and the caches to eval_*_T.json, so that a run under other settings or another
post-processing measures the bundled model afresh.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
TARGET_SEED = 550001
SEQUENCE_SEED = 560001
SETS = ["appearance hold-out", "in-distribution"]


def evaluate(weights: str | None, out: Path) -> dict:
    if not out.exists():
        cmd = [sys.executable, str(REPO / "benchmarks" / "eval_ood.py"), "--configs",
               "vote+refine", "--sets", *SETS, "--out", str(out)]
        subprocess.run(cmd + (["--weights", weights] if weights else []), check=True)
    data = json.loads(out.read_text())["sets"]
    return {name: {k: data[name]["vote+refine"][k] for k in ("mse_cm", "median_cm", "fallbacks")}
            for name in SETS}


def evaluate_sequences(work: Path, n: int, weights: str | None, name: str) -> list[dict]:
    """Per-frame and ``kalicalib video`` errors of each hold-out sequence (step 4)."""
    from bench_adapt_venue import evaluate_game, evaluate_video

    folder = work / "sequences"
    if n and not (folder / f"seq_{n - 1:03d}" / "ground_truth.json").is_file():
        subprocess.run([sys.executable, "-m", "kalicalib.cli", "render", "--sequence", str(n),
                        "--seed", str(SEQUENCE_SEED), "--out", str(folder), "--quiet"],
                       check=True)
    rows = []
    for k in range(n):
        sequence = folder / f"seq_{k:03d}"
        per_frame = evaluate_game(sequence, weights, 3)
        video = evaluate_video(sequence, weights, work / f"video_{name}_{k:03d}")
        rows.append({"sequence": k, "per_frame": {key: per_frame[key] for key in (
            "n", "mean_cm", "median_cm", "p90_cm", "fallbacks")}, "video": video})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--budget-minutes", type=float, default=15.0)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--work", default="/tmp/adapt")
    parser.add_argument("--skip-adapt", action="store_true", help="reuse WORK/run")
    parser.add_argument("--tag", default="", help="suffix of the result files")
    parser.add_argument("--sequences", type=int, default=2,
                        help="hold-out sequences registered per frame and as video (0: none)")
    args = parser.parse_args()
    work = Path(args.work)
    target = work / "target_holdout"
    if not (target / "images").is_dir():
        subprocess.run([sys.executable, "-m", "kalicalib.cli", "render", "--random",
                        str(args.frames), "--appearance", "holdout", "--seed", str(TARGET_SEED),
                        "--out", str(target), "--quiet"], check=True)
    run = work / "run"
    if not args.skip_adapt:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "kalicalib.cli", "adapt", str(target / "images"),
                        "--out", str(run), "--max-frames", str(args.frames), "--rounds",
                        str(args.rounds), "--budget-minutes", str(args.budget_minutes)],
                       check=True)
        wall = time.perf_counter() - start
    else:
        wall = None
    report = json.loads((run / "report.json").read_text())
    tag = f"_{args.tag}" if args.tag else ""
    base = evaluate(None, work / f"eval_bundled{tag}.json")
    adapted = evaluate(str(run / "model.pt"), work / f"eval_adapted{tag}.json")
    change = {name: adapted[name]["mse_cm"] / base[name]["mse_cm"] - 1 for name in SETS}
    rounds = report["rounds"]
    result = {"target": {"frames": args.frames, "seed": TARGET_SEED, "appearance": "holdout"},
              "budget_minutes": args.budget_minutes, "wall_s": wall,
              "rounds": [{k: r[k] for k in ("round", "kept", "training_images", "labelling_s",
                                            "seconds")} for r in rounds],
              "labelling_frames_per_s": [round(r["frames"] / r["labelling_s"], 2)
                                         for r in rounds],
              "kept_after_of_checked": [report["kept_after"], report["check_frames"]],
              "blend": report.get("blend", 1.0),
              "bundled": base, "adapted": adapted, "mean_change": change,
              "sequences": {"seed": SEQUENCE_SEED,
                            "bundled": evaluate_sequences(work, args.sequences, None, "bundled"),
                            "adapted": evaluate_sequences(work, args.sequences,
                                                          str(run / "model.pt"), "adapted")}}
    (RESULTS / f"adapt{tag}.json").write_text(json.dumps(result, indent=1) + "\n")
    print("| set | bundled mean / median cm | adapted mean / median cm | mean change |")
    print("|---|---|---|---|")
    for name in SETS:
        print(f"| {name} | {base[name]['mse_cm']:.1f} / {base[name]['median_cm']:.1f} | "
              f"{adapted[name]['mse_cm']:.1f} / {adapted[name]['median_cm']:.1f} | "
              f"{100 * change[name]:+.1f} % |")
    print("| hold-out sequence | per frame: bundled → adapted mean cm | "
          "`kalicalib video`: bundled → adapted mean cm |")
    print("|---|---|---|")
    for b, a in zip(result["sequences"]["bundled"], result["sequences"]["adapted"]):
        print(f"| {b['sequence']} | {b['per_frame']['mean_cm']:.1f} → "
              f"{a['per_frame']['mean_cm']:.1f} | {b['video']['mean_cm']:.1f} → "
              f"{a['video']['mean_cm']:.1f} |")
    print(json.dumps(result["rounds"]), result["labelling_frames_per_s"])


if __name__ == "__main__":
    main()
