"""Video registration against per-frame ``predict`` on rendered camera-motion sequences.

Sequences come from ``kalicalib render --sequence`` (a fixed head panning, tilting and
zooming after the play, players moving, cuts between cameras, appearance hold-out families:
the bundled model never saw their look). The evaluation seeds (1100 + k) were never used for
tuning, nor looked at (the tuning seeds are 2000 + k, ``--tuning``; ``--seed-base 1000``
draws another evaluation set, 1000 + k).

Per sequence the decoded MP4 frames are registered (1) one by one as ``kalicalib predict``
does, (2) the same, then smoothed as homographies directly (court positions of the lower
half's corners, two-pass constant-velocity smoother, within the true shots), (3) by
``VideoRegistrar`` offline, (4) offline without the shot camera (fused homographies smoothed
directly), (5) online. Reported: the official metric (mean / median cm), jitter (mean over
consecutive frames of one shot and the four corners of the lower half of the image of
‖Δ estimated court position − Δ true court position‖, cm), cuts found within ±1 frame and
false cuts per 1000 frames, network calls, frames/s.

Usage: python benchmarks/eval_video.py [--sequences 5] [--frames 200] [--work DIR] [--tuning]
Writes benchmarks/results/video.json and prints a Markdown table (``--tuning``:
video_tuning.json, a tuning output that is not kept in the repository).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kalicalib.challenge import read_ground_truth_P
from kalicalib.metric import floor_points_cm, per_image_errors_cm
from kalicalib.registration import Registrar, RegistrationConfig
from kalicalib.registration.calibrate import CameraConfig
from kalicalib.registration.lens import LensConfig
from kalicalib.synthetic.sequence import SequenceConfig, write_sequence
from kalicalib.video.io import Frame, FrameSource
from kalicalib.video.registrar import VideoConfig, VideoRegistrar
from kalicalib.video.shot import smooth_homographies

REPO = Path(__file__).resolve().parents[1]
SIZE = (960, 540)


def jitter_points(size=SIZE) -> np.ndarray:
    w, h = size
    return np.array([[0, h / 2], [w, h / 2], [0, h], [w, h]], float)


def jitter_cm(P: np.ndarray, gt: np.ndarray, shots: np.ndarray) -> tuple[float, float]:
    """(mean ‖Δest − Δgt‖, mean ‖Δest‖ − mean ‖Δgt‖) in cm over consecutive same-shot frames."""
    est, true = floor_points_cm(P, jitter_points()), floor_points_cm(gt, jitter_points())
    same = shots[1:] == shots[:-1]
    d_est, d_true = np.diff(est, axis=0)[same], np.diff(true, axis=0)[same]
    vec = np.linalg.norm(d_est - d_true, axis=2)
    literal = np.linalg.norm(d_est, axis=2).mean() - np.linalg.norm(d_true, axis=2).mean()
    return float(np.nanmean(vec)), float(literal)


def cut_scores(found: list[int], truth: list[int], n_frames: int) -> dict:
    hit = [any(abs(f - t) <= 1 for f in found) for t in truth]
    false = [f for f in found if not any(abs(f - t) <= 1 for t in truth)]
    return {"true": len(truth), "found_within_1": int(sum(hit)), "false": len(false),
            "frames": n_frames}


def _P(H: np.ndarray) -> np.ndarray:
    P = np.zeros((3, 4))
    P[:, [0, 1, 3]] = H
    return P


def evaluate_sequence(folder: Path, registrar: Registrar, video_registrar: Registrar,
                      keyframe_every: int, keyframe_voting: str = "unfollowed") -> dict:
    meta = json.loads((folder / "sequence.json").read_text())
    _, gt = read_ground_truth_P(folder / "ground_truth.json")
    shots = np.array([f["shot"] for f in meta["frames"]])
    frames = list(FrameSource(folder / "sequence.mp4").frames())
    assert len(frames) == len(gt), (len(frames), len(gt))
    rows = {}
    cache = folder / "per_frame_P.npy"
    if cache.exists():
        P_single, t_single = np.load(cache), json.loads((folder / "per_frame.json").read_text())
    else:
        t0 = time.perf_counter()
        P_single = np.stack([r.camera.P for r in (registrar.register(f.image) for f in tqdm(
            frames, desc=f"{folder.name} per-frame", leave=False))])
        t_single = {"fps": len(frames) / (time.perf_counter() - t0)}
        np.save(cache, P_single)
        (folder / "per_frame.json").write_text(json.dumps(t_single))
    rows["predict, per frame"] = (P_single, {"network_calls": len(frames), **t_single}, None)
    smoothed = []
    for s in np.unique(shots):
        idx = np.flatnonzero(shots == s)
        Hs = [P_single[i][:, [0, 1, 3]] for i in idx]
        smoothed += [_P(H) for H in smooth_homographies(Hs, SIZE)]
    rows["predict + homographies smoothed"] = (np.stack(smoothed), {}, None)
    common = {"keyframe_every": keyframe_every, "keyframe_voting": keyframe_voting}
    variants = {"video offline": VideoConfig(mode="offline", **common),
                "video offline, no shot camera": VideoConfig(
                    mode="offline", shot_camera=False, **common),
                "video online": VideoConfig(mode="online", **common)}
    for name, config in variants.items():
        video = VideoRegistrar(video_registrar, config)
        t0 = time.perf_counter()
        regs = list(video.run(Frame(f.index, f.time_s, f.image) for f in frames))
        fps = len(regs) / (time.perf_counter() - t0)
        P = np.stack([r.camera.P for r in regs])
        sources = {s: sum(r.source == s for r in regs) for s in ("keyframe", "tracked", "fallback")}
        rows[name] = (P, {"network_calls": video.stats["keyframes"], "fps": fps,
                          "sources": sources}, [r.frame for r in regs if r.cut])
    out = {}
    for name, (P, extra, cuts) in rows.items():
        e = per_image_errors_cm(P, gt, *SIZE)
        jit, literal = jitter_cm(P, gt, shots)
        out[name] = {"mean_cm": float(e.mean()), "median_cm": float(np.median(e)),
                     "jitter_cm": jit, "jitter_literal_cm": literal, **extra}
        if cuts is not None:
            out[name]["cuts"] = cut_scores(cuts, meta["cuts"], len(gt))
    return out


def aggregate(per_sequence: list[dict]) -> dict:
    total = {}
    for name in per_sequence[0]:
        rows = [s[name] for s in per_sequence]
        agg = {k: float(np.mean([r[k] for r in rows])) for k in ("mean_cm", "median_cm",
                                                                  "jitter_cm", "jitter_literal_cm")}
        agg["network_calls"] = int(sum(r.get("network_calls", 0) for r in rows))
        if "cuts" in rows[0]:
            c = {k: sum(r["cuts"][k] for r in rows) for k in rows[0]["cuts"]}
            agg["cuts"] = {**c, "recall": c["found_within_1"] / max(1, c["true"]),
                           "false_per_1000_frames": 1000 * c["false"] / c["frames"]}
        total[name] = agg
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sequences", type=int, default=5)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--shots", type=int, default=3)
    parser.add_argument("--keyframe-every", type=int, default=25)
    parser.add_argument("--keyframe-voting", default="unfollowed",
                        choices=("unfollowed", "always", "never"))
    parser.add_argument("--weights")
    parser.add_argument("--work", default="/tmp/kalicalib-video-eval")
    parser.add_argument("--tuning", action="store_true", help="the tuning seeds (2000 + k)")
    parser.add_argument("--seed-base", type=int, default=1100, help="evaluation seeds base")
    args = parser.parse_args()
    base = 2000 if args.tuning else args.seed_base
    work = Path(args.work)
    registrar = Registrar.from_checkpoint(args.weights)  # exactly what `kalicalib predict` runs
    video_registrar = Registrar.from_checkpoint(args.weights, config=RegistrationConfig(
        camera=CameraConfig(principal_point="centre"), lens=LensConfig(enabled=False)))
    per_sequence = []
    for k in range(args.sequences):
        folder = work / f"seq_{base + k}_{args.frames}x{args.shots}"
        if not (folder / "sequence.json").exists():
            write_sequence(folder, base + k, SequenceConfig(n_frames=args.frames,
                                                            n_shots=args.shots))
        per_sequence.append(evaluate_sequence(folder, registrar, video_registrar,
                                              args.keyframe_every, args.keyframe_voting))
        print(folder.name, json.dumps({n: round(r["mean_cm"], 1) for n, r in
                                       per_sequence[-1].items()}), flush=True)
    total = aggregate(per_sequence)
    result = {"sequences": args.sequences, "frames_per_sequence": args.frames,
              "shots_per_sequence": args.shots, "seeds": [base + k for k in range(args.sequences)],
              "keyframe_every": args.keyframe_every, "keyframe_voting": args.keyframe_voting,
              "appearance": "holdout",
              "aggregate": total, "per_sequence": per_sequence}
    name = "video_tuning" if args.tuning else (
        "video" if base == 1100 else f"video_seeds{base}")
    name += "" if args.keyframe_every == 25 else f"_k{args.keyframe_every}"
    name += "" if args.keyframe_voting == "unfollowed" else f"_voting_{args.keyframe_voting}"
    name += ".json"
    path = REPO / "benchmarks" / "results" / name
    path.write_text(json.dumps(result, indent=1))
    base_row = total["predict, per frame"]
    print("| registration | mean cm | median cm | jitter cm | vs predict: error, jitter | "
          "network calls | cuts ±1 | false cuts /1000 |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in total.items():
        cuts = r.get("cuts")
        print(f"| {name} | {r['mean_cm']:.1f} | {r['median_cm']:.1f} | {r['jitter_cm']:.2f} | "
              f"{r['mean_cm'] / base_row['mean_cm']:.2f}×, "
              f"{r['jitter_cm'] / base_row['jitter_cm']:.2f}× | {r['network_calls']} | "
              + (f"{cuts['found_within_1']}/{cuts['true']} | {cuts['false_per_1000_frames']:.1f} |"
                 if cuts else "– | – |"))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
