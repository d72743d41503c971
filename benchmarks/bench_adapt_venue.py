"""Venue adaptation on video of one arena: adapt on one game, evaluate on another game there.

A user's venue is one arena: one floor, one set of lines, boards and kits, seen again game
after game. Per venue (an arena seed, fixed before any result was seen):

1. two games rendered in it (``kalicalib render --sequence 1 --arena-seed A``, appearance
   hold-out families, other seeds: other cameras, shots and players): game A (600 frames,
   8 shots) is the user's footage, game B (300 frames, 6 shots) the evaluation;
2. ``kalicalib adapt`` on game A's video (its labels are never read), default budget;
3. game B registered frame by frame (every ``--every``-th frame, default post-processing)
   by the bundled and by the adapted model, against its exact cameras; and game B through
   ``kalicalib video`` (every frame: keyframes, tracking, shot cameras) with each model;
4. the adapted model on the in-distribution set of ``eval_ood.py`` (the 164 dsr_val poses in
   the training families), against the bundled model's figure there, for forgetting;
5. game C (300 frames, 6 shots, another seed) in tight zooms, 100–200 px/m instead of
   40–120 (the views the bundled model reads worst), bundled against adapted — the
   adaptation saw only game A's default zooms.

Usage: python benchmarks/bench_adapt_venue.py [--venues 424242 515151 606060]
       [--budget-minutes 15] [--every 3] [--work DIR] [--skip-tight] [--skip-in-distribution]
Writes benchmarks/results/adapt_venue.json and docs/adapt_venue.png (game B's error frame by
frame) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from tqdm import tqdm

from kalicalib.challenge import camera_from_entry, read_ground_truth_P
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import Registrar
from kalicalib.synthetic.sequence import SequenceConfig, write_sequence
from kalicalib.video.io import FrameSource
from kalicalib.viz.plots import save_figure

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
VENUES = (424242, 515151, 606060)
GAMES = {"A": (71000, 600, 8), "B": (72000, 300, 6)}  # seed base, frames, shots
TIGHT = (73000, 300, 6, (100.0, 200.0))  # game C: seed base, frames, shots, px/m at 960 wide
IN_DISTRIBUTION = "in-distribution"


def cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "kalicalib.cli", *args], check=True)


def render_game(out: Path, venue: int, k: int, game: str) -> Path:
    seed, frames, shots = GAMES[game]
    folder = out / f"game{game}"
    if not (folder / "seq_000" / "ground_truth.json").is_file():
        cli("render", "--sequence", "1", "--arena-seed", str(venue), "--seed", str(seed + k),
            "--frames", str(frames), "--shots", str(shots), "--out", str(folder), "--quiet")
    return folder / "seq_000"


def render_tight_game(out: Path, venue: int, k: int) -> Path:
    """Game C: the venue in tight zooms (100–200 px/m instead of the default 40–120), the
    views where the bundled model is weakest. The CLI has no zoom option: the Python API."""
    seed, frames, shots, px_per_m = TIGHT
    folder = out / "gameC_tight" / "seq_000"
    if not (folder / "ground_truth.json").is_file():
        config = SequenceConfig(n_frames=frames, n_shots=shots, px_per_m=px_per_m,
                                arena_seed=venue)
        write_sequence(folder, seed + k, config, progress=False)
    return folder


def evaluate_game(sequence: Path, weights: str | None, every: int,
                  cache: Path | None = None) -> dict:
    """Frame-by-frame registration of every ``every``-th frame against the exact cameras
    (kept in ``cache``, a JSON file, so that a rerun does not register them again)."""
    if cache is not None and cache.is_file():
        return json.loads(cache.read_text())
    registrar = Registrar.from_checkpoint(weights)
    size, gt = read_ground_truth_P(sequence / "ground_truth.json")
    P, frames, fallbacks = [], [], 0
    for frame in tqdm(FrameSource(sequence / "sequence.mp4").frames(), total=len(gt),
                      desc=f"{sequence.parent.name} {'adapted' if weights else 'bundled'}",
                      leave=False):
        if frame.index % every == 0:
            reg = registrar.register(frame.image)
            P.append(reg.camera.P)
            frames.append(frame.index)
            fallbacks += reg.status == "fallback"
    errors = per_image_errors_cm(np.stack(P), gt[frames], *size)
    result = {"n": len(errors), "mean_cm": float(errors.mean()),
              "median_cm": float(np.median(errors)), "p90_cm": float(np.percentile(errors, 90)),
              "fallbacks": fallbacks, "frames": frames,
              "per_frame_cm": [round(float(e), 2) for e in errors]}
    if cache is not None:
        cache.write_text(json.dumps(result))
    return result


def evaluate_video(sequence: Path, weights: str | None, out: Path) -> dict:
    """Every frame of the game through ``kalicalib video`` (offline, defaults) against the
    exact cameras."""
    if not (out / "summary.json").is_file():
        cli("video", str(sequence / "sequence.mp4"), "--out", str(out), "--quiet",
            *(["--weights", weights] if weights else []))
    size, gt = read_ground_truth_P(sequence / "ground_truth.json")
    records = [json.loads(line) for line in open(out / "cameras.jsonl")]
    P = np.stack([camera_from_entry(r["camera"], f"frame {r['frame']}").P for r in records])
    errors = per_image_errors_cm(P, gt[[r["frame"] for r in records]], *size)
    summary = json.loads((out / "summary.json").read_text())
    return {"n": len(errors), "mean_cm": float(errors.mean()),
            "median_cm": float(np.median(errors)), "p90_cm": float(np.percentile(errors, 90)),
            "sources": summary["sources"], "shots": summary["shots"]}


def plot(result: dict, out: Path) -> None:
    """Game B's error frame by frame, bundled against adapted, one panel per venue."""
    venues = result["venues"]
    fig = Figure(figsize=(9, 2.4 * len(venues)))
    axes = fig.subplots(len(venues), 1, squeeze=False)[:, 0]
    for ax, (venue, row) in zip(axes, venues.items()):
        for name, colour in (("bundled", "tab:red"), ("adapted", "tab:green")):
            r = row[name]
            ax.semilogy(r["frames"], np.maximum(r["per_frame_cm"], 0.05), ".-", ms=3, lw=0.7,
                        color=colour, label=f"{name}: mean {r['mean_cm']:.1f} cm")
        ax.set_title(f"arena {venue}: game B, another game than the one adapted on", fontsize=9)
        ax.set_ylabel("error cm")
        ax.legend(fontsize=8, loc="upper left")
    axes[-1].set_xlabel("frame of game B")
    save_figure(fig, out, dpi=110)


def in_distribution(weights: str | None, out: Path) -> dict:
    if not out.is_file():
        cmd = [sys.executable, str(REPO / "benchmarks" / "eval_ood.py"), "--configs",
               "vote+refine", "--sets", IN_DISTRIBUTION, "--out", str(out)]
        subprocess.run(cmd + (["--weights", weights] if weights else []), check=True)
    row = json.loads(out.read_text())["sets"][IN_DISTRIBUTION]["vote+refine"]
    return {"mean_cm": row["mse_cm"], "median_cm": row["median_cm"], "fallbacks": row["fallbacks"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--venues", type=int, nargs="+", default=list(VENUES))
    parser.add_argument("--budget-minutes", type=float, default=15.0)
    parser.add_argument("--every", type=int, default=3)
    parser.add_argument("--work", default="/tmp/kalicalib-adapt-venue")
    parser.add_argument("--skip-tight", action="store_true", help="no game C")
    parser.add_argument("--skip-in-distribution", action="store_true",
                        help="no forgetting check on the in-distribution set")
    args = parser.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    base_in = (None if args.skip_in_distribution
               else in_distribution(None, work / "in_distribution_bundled.json"))
    result = {"budget_minutes": args.budget_minutes, "every": args.every, "games": GAMES,
              "bundled_in_distribution": base_in, "venues": {}}
    for k, venue in enumerate(args.venues):
        out = work / f"venue_{venue}"
        game_a, game_b = render_game(out, venue, k, "A"), render_game(out, venue, k, "B")
        run = out / "adapted"
        if not (run / "model.pt").is_file():
            cli("adapt", str(game_a / "sequence.mp4"), "--out", str(run), "--budget-minutes",
                str(args.budget_minutes), "--quiet")
        report = json.loads((run / "report.json").read_text())
        model = str(run / "model.pt")
        row = {"bundled": evaluate_game(game_b, None, args.every, out / "per_frame_bundled.json"),
               "adapted": evaluate_game(game_b, model, args.every, out / "per_frame_adapted.json"),
               "video_bundled": evaluate_video(game_b, None, out / "video_bundled"),
               "video_adapted": evaluate_video(game_b, model, out / "video_adapted"),
               "blend": report.get("blend", 1.0),  # a report without the key: no blend
               "kept": [r["kept"] for r in report["rounds"]],
               "training_images": [r["training_images"] for r in report["rounds"]],
               "sources": report.get("sources"), "seconds": report.get("seconds")}
        row["game_b_change"] = row["adapted"]["mean_cm"] / row["bundled"]["mean_cm"] - 1
        row["video_change"] = (row["video_adapted"]["mean_cm"] / row["video_bundled"]["mean_cm"]
                               - 1)
        if not args.skip_tight:
            game_c = render_tight_game(out, venue, k)
            row["tight_bundled"] = evaluate_game(game_c, None, args.every)
            row["tight_adapted"] = evaluate_game(game_c, model, args.every)
            row["tight_change"] = (row["tight_adapted"]["mean_cm"]
                                   / row["tight_bundled"]["mean_cm"] - 1)
        if base_in is not None:
            row["in_distribution"] = in_distribution(model, out / "in_distribution_adapted.json")
            row["in_distribution_change"] = (row["in_distribution"]["mean_cm"]
                                             / base_in["mean_cm"] - 1)
        result["venues"][str(venue)] = row
        (RESULTS / "adapt_venue.json").write_text(json.dumps(result, indent=1) + "\n")
    plot(result, REPO / "docs" / "adapt_venue.png")
    print("| arena seed | game B per frame: bundled → adapted mean / median cm | change | "
          "game B `kalicalib video`: bundled → adapted mean / median cm | change | "
          "in-distribution change | kept per round | game C (tight) bundled → adapted mean cm, "
          "fallbacks |")
    print("|---|---|---|---|---|---|---|---|")
    for venue, r in result["venues"].items():
        vb, va = r["video_bundled"], r["video_adapted"]
        tight = "–"
        if "tight_bundled" in r:
            b, a = r["tight_bundled"], r["tight_adapted"]
            tight = (f"{b['mean_cm']:.1f} → {a['mean_cm']:.1f} ({100 * r['tight_change']:+.1f} %)"
                     f", {b['fallbacks']} → {a['fallbacks']}")
        forgetting = (f"{100 * r['in_distribution_change']:+.1f} %"
                      if "in_distribution_change" in r else "–")
        print(f"| {venue} | {r['bundled']['mean_cm']:.1f} / {r['bundled']['median_cm']:.2f} → "
              f"{r['adapted']['mean_cm']:.1f} / {r['adapted']['median_cm']:.2f} | "
              f"{100 * r['game_b_change']:+.1f} % | "
              f"{vb['mean_cm']:.1f} / {vb['median_cm']:.2f} → "
              f"{va['mean_cm']:.1f} / {va['median_cm']:.2f} | {100 * r['video_change']:+.1f} % | "
              f"{forgetting} | {r['kept']} | {tight} |")


if __name__ == "__main__":
    main()
