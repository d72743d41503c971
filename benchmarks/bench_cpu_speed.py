"""`kalicalib predict` and `kalicalib video` speed on CPU: the defaults against the former ones.

- ``predict`` on a folder of rendered 960 × 540 frames (held-out looks), end to end (one
  process per run, start-up included): the defaults (onnxruntime int8 where its check
  passed, batches of 4, decoding / network / post-processing pipelined) against the former
  defaults (``--backend torch --precision fp32 --batch-size 1 --no-pipeline``). Runs
  alternate A B B A …, so that a shared machine's drifting load falls on both alike.
  Per-stage times come from the per-image records (``timings_ms``).
- the network alone, int8 against fp32 (onnxruntime, batches of 4 of those frames,
  alternating rounds, median ms per frame).
- ``video`` on a rendered broadcast sequence, without overlay, defaults against
  ``--precision fp32`` (alternating).

The cache is warmed first (export and quantisation are not timed). Figures of a shared
machine are noisy: the results file records the load average.

Usage: nice -n 10 python benchmarks/bench_cpu_speed.py [--frames 84] [--rounds 2]
[--video-frames 150] → prints the figures, writes results/cpu_speed.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results" / "cpu_speed.json"
CLI = [sys.executable, "-m", "kalicalib.cli"]
FORMER = ["--backend", "torch", "--precision", "fp32", "--batch-size", "1", "--no-pipeline"]


def _cli(*args, quiet: bool = True) -> float:
    """Run a kalicalib command; its wall time in seconds."""
    t0 = time.perf_counter()
    subprocess.run([*CLI, *map(str, args), *(["--quiet"] if quiet else [])], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _stages(out: Path) -> dict:
    """Mean ms per frame of each stage recorded in the per-image records."""
    totals: dict[str, float] = {}
    n = 0
    for path in out.glob("*.json"):
        record = json.loads(path.read_text())
        if not isinstance(record, dict) or "timings_ms" not in record:
            continue
        n += 1
        for stage, ms in record["timings_ms"].items():
            totals[stage] = totals.get(stage, 0.0) + ms
    return {stage: total / n for stage, total in totals.items()} if n else {}


def bench_predict(images: Path, n: int, rounds: int, work: Path) -> dict:
    configs = {"defaults": [], "former_defaults": FORMER}
    runs: dict[str, list[float]] = {name: [] for name in configs}
    stages: dict[str, dict] = {}
    order = list(configs)
    for r in range(rounds):
        for name in (order if r % 2 == 0 else order[::-1]):
            out = work / f"predict-{name}-{r}"
            runs[name].append(n / _cli("predict", images, "--out", out, *configs[name]))
            stages[name] = _stages(out)
    result = {name: {"frames_per_s_runs": v, "frames_per_s_median": float(np.median(v)),
                     "mean_stage_ms": stages[name]} for name, v in runs.items()}
    result["speedup"] = (result["defaults"]["frames_per_s_median"]
                         / result["former_defaults"]["frames_per_s_median"])
    return result


def bench_network(images: Path, rounds: int) -> dict:
    from kalicalib.files import read_image
    from kalicalib.network.meta import bundled_weights_path
    from kalicalib.registration import Registrar
    from kalicalib.registration.backends import OnnxBackend, cached_model

    path = bundled_weights_path()
    nets = {p: OnnxBackend(path, data=cached_model(path, p).data) for p in ("fp32", "int8")}
    frames = [read_image(p) for p in sorted(images.glob("*.png"))[:8]]
    x = Registrar.from_meta(None, nets["fp32"].meta).preprocess(frames)
    batches = [x[i:i + 4] for i in range(0, len(x), 4)]
    times: dict[str, list[float]] = {p: [] for p in nets}
    for p in nets:
        nets[p](batches[0])  # warm-up
    for r in range(rounds * 2):
        for p in (("fp32", "int8") if r % 2 == 0 else ("int8", "fp32")):
            t0 = time.perf_counter()
            for batch in batches:
                nets[p](batch)
            times[p].append(1e3 * (time.perf_counter() - t0) / len(x))
    result = {f"{p}_ms_per_frame_runs": v for p, v in times.items()}
    result.update({f"{p}_ms_per_frame_median": float(np.median(v)) for p, v in times.items()})
    result["int8_speedup"] = (result["fp32_ms_per_frame_median"]
                              / result["int8_ms_per_frame_median"])
    return result


def bench_video(frames: int, rounds: int, work: Path) -> dict:
    _cli("render", "--sequence", 1, "--frames", frames, "--out", work / "seq", "--seed", 7)
    (video,) = (work / "seq").glob("seq_*/sequence.mp4")
    configs = {"defaults": [], "fp32": ["--precision", "fp32"]}
    runs: dict[str, list[float]] = {name: [] for name in configs}
    for r in range(rounds):
        for name in (list(configs) if r % 2 == 0 else list(configs)[::-1]):
            runs[name].append(frames / _cli("video", video, "--out", work / f"video-{name}-{r}",
                                            *configs[name]))
    return {name: {"frames_per_s_runs": v, "frames_per_s_median": float(np.median(v))}
            for name, v in runs.items()} | {"frames": frames,
                                             "stages": profile_video(video, work)}


VIDEO_STAGES = {  # (file suffix, function): the stage it is
    "decode": ("video/io.py", "_video_frames"),
    "cut detection": ("video/cuts.py", "update"),
    "following the lines": ("video/follow.py", "step"),
    "keyframes: preprocess + network": ("registration/registrar.py", "read_batch"),
    "keyframes: post-processing": ("registration/registrar.py", "register_reading"),
    "keyframes: anchoring to the followed view": ("video/follow.py", "anchor"),
    "shot solve (fuse + camera)": ("video/registrar.py", "_finish"),
}


def profile_video(video: Path, work: Path) -> dict:
    """Where ``kalicalib video`` spends its time (defaults, no overlay): cumulative seconds of
    each stage's function under cProfile (which slows Python code more than native code)."""
    import cProfile
    import pstats

    from kalicalib.jobs.video import video as run_video

    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    summary = run_video(video, work / "video-profiled", progress=False)
    profiler.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(profiler).stats
    stages = {}
    for stage, (suffix, name) in VIDEO_STAGES.items():
        stages[stage] = sum(v[3] for (file, _, func), v in stats.items()
                            if file.endswith(suffix) and func == name)
    frames = summary["frames"]
    return {"frames": frames, "wall_s_profiled": wall,
            "keyframes": summary.get("sources", {}).get("keyframe"),
            "ms_per_frame": {k: 1e3 * v / frames for k, v in stages.items()},
            "ms_per_frame_total": 1e3 * wall / frames}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=84, help="predict: frames (960x540)")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    parser.add_argument("--video-frames", type=int, default=150, help="0: no video figure")
    args = parser.parse_args()

    result = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                          "load_average_at_start": os.getloadavg()},
              "note": ("the 2-core machine was shared with other engineers' jobs (load "
                       "average in the figures' records) while this ran: frames/s are noisy "
                       "lower bounds; each pair of configurations ran alternately")}
    with tempfile.TemporaryDirectory(prefix="kalicalib-speed-") as tmp:
        work = Path(tmp)
        _cli("render", "--random", args.frames, "--appearance", "holdout", "--seed", 11,
             "--out", work / "frames")
        images = work / "frames" / "images"
        _cli("predict", sorted(images.glob("*.png"))[0], "--out", work / "warm")  # the cache
        result["network"] = bench_network(images, args.rounds)
        print(f"network: int8 {result['network']['int8_ms_per_frame_median']:.0f} ms, fp32 "
              f"{result['network']['fp32_ms_per_frame_median']:.0f} ms per frame "
              f"({result['network']['int8_speedup']:.2f}×)")
        result["predict"] = bench_predict(images, args.frames, args.rounds, work)
        result["predict"]["frames"] = args.frames
        p = result["predict"]
        print(f"predict ({args.frames} frames): defaults "
              f"{p['defaults']['frames_per_s_median']:.2f} frames/s, former defaults "
              f"{p['former_defaults']['frames_per_s_median']:.2f} ({p['speedup']:.2f}×)")
        if args.video_frames:
            result["video"] = bench_video(args.video_frames, args.rounds, work)
            v = result["video"]
            print(f"video ({args.video_frames} frames): defaults "
                  f"{v['defaults']['frames_per_s_median']:.1f} frames/s, fp32 "
                  f"{v['fp32']['frames_per_s_median']:.1f}")
    result["machine"]["load_average_at_end"] = os.getloadavg()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=1) + "\n")
    print(f"→ {RESULTS}")


if __name__ == "__main__":
    main()
