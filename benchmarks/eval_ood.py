"""Out-of-distribution evaluation: the same 164 held-out real poses (dsr_val.json, never used
in training) drawn three ways — with the training appearance families (in-distribution), with
the held-out families training never draws, and harsh (beyond the training ranges) — and
registered by the bundled model under each post-processing configuration.

Usage: python benchmarks/eval_ood.py [--weights W] [--configs baseline refine ...] [--seed S]
                                     [--courts fiba nba ncaa]
Each court other than FIBA draws its own markings, the poses moved to face its centre; its
sets are named "<set> [nba]".
Writes benchmarks/results/ood_eval.json (per set × configuration: the official metric, the
fallback count, the Spearman ρ of confidence against the error, the time per frame) and
prints a Markdown table for docs/MODEL.md.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kalicalib.challenge import read_ground_truth_P
from kalicalib.files import read_image, write_json
from kalicalib.metric import per_image_errors_cm, summarize
from kalicalib.registration import Registrar, RegistrationConfig
from kalicalib.registration.calibrate import CameraConfig
from kalicalib.registration.lens import LensConfig
from kalicalib.registration.search import SearchConfig

REPO = Path(__file__).resolve().parents[1]
POSES = REPO.parent / "shared" / "data" / "poses" / "dsr_val.json"
HELD_OUT_SEED = 990001
SETS = {"in-distribution": "train", "appearance hold-out": "holdout", "harsh": "harsh"}
CONFIGS = {
    # the pipeline as it was when the out-of-distribution issue was filed
    "baseline": RegistrationConfig(voting=False, refine_lines=False, second_opinion_below=0.0),
    "refine": RegistrationConfig(voting=False, refine_lines=True),
    "vote": RegistrationConfig(voting=True, refine_lines=False),
    "vote+refine": RegistrationConfig(voting=True, refine_lines=True),  # the default
    "vote+refine, no search": RegistrationConfig(search=SearchConfig(enabled=False)),
    "vote+refine, no second opinion": RegistrationConfig(second_opinion_below=0.0),
    "vote+refine, mirror average (--tta)": RegistrationConfig(mirror_average=True),
    # the floor-exact camera without the full-camera stage: nearest the centre, no lens
    "vote+refine, floor-exact camera": RegistrationConfig(
        voting=True, refine_lines=True, lens=LensConfig(enabled=False),
        camera=CameraConfig(principal_point="free", backboards=False)),
}


def render(out: Path, families: str, seed: int, court: str = "fiba", poses: Path = POSES,
           random_frames: int = 0) -> Path:
    """``kalicalib render`` of ``poses`` (or, with ``random_frames``, of that many sampled
    poses) into ``out``, once."""
    if not (out / "ground_truth.json").is_file():
        source = ["--random", str(random_frames)] if random_frames else ["--poses", str(poses)]
        subprocess.run([sys.executable, "-m", "kalicalib.cli", "render", *source,
                        "--appearance", families, "--seed", str(seed), "--out", str(out),
                        "--court", court, "--quiet"], check=True)
    return out


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ranks = [np.argsort(np.argsort(v, kind="stable")) for v in (a, b)]
    return float(np.corrcoef(*ranks)[0, 1])


def register_folder(folder: Path, registrar: Registrar, desc: str):
    """Every frame of a folder ``kalicalib render`` wrote → (registrations, (N,) official
    metric errors cm, (N,) ms per frame)."""
    size, gt = read_ground_truth_P(folder / "ground_truth.json")
    regs, ms = [], []
    for i in tqdm(range(len(gt)), desc=desc, unit="img", leave=False):
        start = time.perf_counter()
        regs.append(registrar.register(read_image(folder / "images" / f"{i}.png")))
        ms.append(1e3 * (time.perf_counter() - start))
    return regs, per_image_errors_cm(np.stack([r.camera.P for r in regs]), gt, *size), ms


def evaluate(folder: Path, registrar: Registrar, desc: str) -> dict:
    regs, errors, ms = register_folder(folder, registrar, desc)
    reasons = [r.reason.split(":")[0] for r in regs if not r.ok]
    confidence = np.array([r.confidence for r in regs])
    return {**summarize(errors, 0).as_dict(), "fallbacks": len(reasons),
            "fallback_reasons": {r: reasons.count(r) for r in sorted(set(reasons))},
            "spearman_confidence_error": spearman(confidence, errors),
            "ms_per_frame": float(np.mean(ms)), "per_image_cm": [float(e) for e in errors]}


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the bundled model")
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--sets", nargs="+", default=list(SETS), choices=list(SETS))
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "ood_eval.json"))
    parser.add_argument("--work", default="/tmp/kalicalib-ood-eval")
    parser.add_argument("--seed", type=int, default=HELD_OUT_SEED)
    parser.add_argument("--courts", nargs="+", default=["fiba"], choices=["fiba", "nba", "ncaa"])
    args = parser.parse_args()
    if not POSES.is_file():
        sys.exit(f"{POSES}: the held-out poses are not available")
    work = Path(args.work)
    folders = {}
    for court in args.courts:
        for name in args.sets:
            key = name if court == "fiba" else f"{name} [{court}]"
            sub = SETS[name] if court == "fiba" else f"{SETS[name]}_{court}"
            folders[key] = (court, render(work / sub, SETS[name], args.seed, court))
    results = {"weights": args.weights or "bundled", "seed": args.seed, "poses": POSES.name,
               "sets": {}}
    for name, (court, folder) in folders.items():
        results["sets"][name] = {}
        for config in args.configs:
            registrar = Registrar.from_checkpoint(args.weights, config=CONFIGS[config],
                                                  court=court)
            results["sets"][name][config] = evaluate(folder, registrar, f"{name}/{config}")
            results["precision"] = registrar.network.precision  # auto's choice on this CPU
    write_json(args.out, results, indent=1)
    print("| set | post-processing | mean cm | median cm | < 50 cm | < 100 cm | fallbacks "
          "| ρ(conf, err) | ms/frame |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, rows in results["sets"].items():
        for config, r in rows.items():
            print(f"| {name} | {config} | {r['mse_cm']:.1f} | {r['median_cm']:.1f} | "
                  f"{100 * r['under_50']:.1f} % | {100 * r['under_100']:.1f} % | "
                  f"{r['fallbacks']} | {r['spearman_confidence_error']:.2f} | "
                  f"{r['ms_per_frame']:.0f} |")
    return results


if __name__ == "__main__":
    main()
