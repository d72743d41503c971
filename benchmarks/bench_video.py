"""Speed and memory of ``kalicalib video`` at 960×540 on this machine's cores.

A long broadcast-like video is made by concatenating rendered sequences (``kalicalib render
--sequence``, 200 frames, 3 shots each: every seam is one more cut). Measured, end to end as
the CLI runs (decoding, network on keyframes, tracking, shot solve, writing cameras.jsonl):

- frames/s without overlay, on the first ``--speed-frames`` frames;
- frames/s with ``--overlay --minimap`` (both passes: registration, then drawing + H.264);
- resident memory of a ``kalicalib video`` process over the whole ``--minutes`` video,
  sampled every second: it must stay flat;
- over that whole video, the cuts found against the true ones (each sequence's cuts and
  every seam between sequences).

Usage: python benchmarks/bench_video.py [--minutes 10] [--speed-frames 1500] [--work DIR]
Writes benchmarks/results/video_speed.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

from kalicalib.synthetic.sequence import SequenceConfig, write_sequence
from kalicalib.video.io import FrameSource, VideoWriter

REPO = Path(__file__).resolve().parents[1]


def long_video(work: Path, minutes: float, fps: int = 25) -> tuple[Path, list[int]]:
    """``minutes`` of video from rendered 200-frame sequences (seeds 3000 + k) played in
    turn, and its true cuts (each sequence's own, and every seam)."""
    path = work / f"long_{minutes:g}min.mp4"
    n_total = int(minutes * 60 * fps)
    parts, part_cuts = [], []
    for k in range(4):
        folder = work / f"seq_{3000 + k}"
        if not (folder / "sequence.mp4").exists():
            write_sequence(folder, 3000 + k, SequenceConfig(n_frames=200, n_shots=3))
        parts.append(folder / "sequence.mp4")
        part_cuts.append(json.loads((folder / "sequence.json").read_text())["cuts"])
    cuts, start = [], 0
    while start < n_total:
        for k in range(len(parts)):
            cuts += ([start] if start else []) + [start + c for c in part_cuts[k]]
            start += 200
    cuts = [c for c in cuts if c < n_total]
    if path.exists():
        return path, cuts
    written = 0
    with VideoWriter(path, fps, (960, 540)) as out, tqdm(total=n_total, desc="long video") as bar:
        while written < n_total:
            for part in parts:
                for frame in FrameSource(part).frames():
                    if written == n_total:
                        break
                    out.write(frame.image)
                    written += 1
                    bar.update(1)
    return path, cuts


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def run_video(video: Path, out: Path, extra: list[str], end_s: float | None = None,
              sample_memory: bool = False) -> dict:
    cmd = [sys.executable, "-m", "kalicalib.cli", "video", str(video), "--out", str(out),
           "--quiet", *extra] + (["--end", str(end_s)] if end_s else [])
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd)
    samples = []
    while proc.poll() is None:
        if sample_memory:
            rss = _rss_mb(proc.pid)
            if rss is not None:
                samples.append((round(time.perf_counter() - t0, 1), round(rss, 1)))
        time.sleep(1.0)
    assert proc.returncode == 0, cmd
    wall = time.perf_counter() - t0
    summary = json.loads((out / "summary.json").read_text())
    result = {"frames": summary["frames"], "wall_s": round(wall, 1),
              "fps_end_to_end": round(summary["frames"] / wall, 2),
              "fps_reported": summary["fps_this_run"], "shots": summary["shots"],
              "sources": summary["sources"]}
    if samples:
        rss = [s[1] for s in samples]
        n = len(rss)
        result["rss_mb"] = {"at_10%": rss[n // 10], "at_50%": rss[n // 2], "at_90%": rss[9 * n // 10],
                            "max": max(rss), "samples": samples[:: max(1, n // 60)]}
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--speed-frames", type=int, default=1500)
    parser.add_argument("--work", default="/tmp/kalicalib-video-bench")
    parser.add_argument("--parts", default="no overlay,overlay + minimap,memory",
                        help="comma-separated; the others are kept from the last results file")
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    video, true_cuts = long_video(work, args.minutes)
    end_s = args.speed_frames / 25
    path = REPO / "benchmarks" / "results" / "video_speed.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    results.update({"machine_cores": os.cpu_count(), "size": [960, 540]})
    for name, extra in {"no overlay": [], "overlay + minimap": ["--overlay", "--minimap"]}.items():
        if name not in parts:
            continue
        out = work / f"out_{name.replace(' ', '_').replace('+', 'and')}"
        subprocess.run(["rm", "-rf", str(out)], check=True)
        results[name] = run_video(video, out, extra, end_s=end_s)
        print(name, json.dumps(results[name]), flush=True)
    if "memory" not in parts:
        path.write_text(json.dumps(results, indent=1))
        print(f"wrote {path}")
        return
    results["video_minutes"] = args.minutes  # the whole video's: the memory and cuts figures
    out = work / "out_memory"
    subprocess.run(["rm", "-rf", str(out)], check=True)
    results["whole video, memory"] = run_video(video, out, [], sample_memory=True)
    print("memory", json.dumps({k: v for k, v in results["whole video, memory"].items()
                                if k != "rss_mb"}), results["whole video, memory"]["rss_mb"]
          ["at_10%"], results["whole video, memory"]["rss_mb"]["at_90%"])
    found = [json.loads(line)["frame"] for line in (out / "cameras.jsonl").read_text()
             .splitlines() if json.loads(line)["cut"]]
    hits = sum(any(abs(f - t) <= 1 for f in found) for t in true_cuts)
    false = [f for f in found if not any(abs(f - t) <= 1 for t in true_cuts)]
    n = results["whole video, memory"]["frames"]
    results["cuts over the whole video"] = {
        "true": len(true_cuts), "found_within_1": hits, "false": len(false),
        "false_per_1000_frames": round(1000 * len(false) / n, 3), "false_at": false[:50]}
    print("cuts", json.dumps(results["cuts over the whole video"]))
    path.write_text(json.dumps(results, indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
