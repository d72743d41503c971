"""Crash test of `kalicalib predict`: 500 frames, 5 % of them corrupt, a kill -9 at a random
point, then a rerun into the same folder.

Checks (the script exits 1 when one fails): after the kill, predictions.json parses and has
one entry per input; after the rerun, every input has exactly one entry, in input order (each
entry's P is that of the input's own record), the corrupt frames and only they are errors,
and every item finished before the kill was reused, not registered again.

Usage: python benchmarks/bench_predict_crash.py [--frames 500] [--corrupt 0.05] [--seed 0]
Writes benchmarks/results/predict_crash.json and prints the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "predict_crash.json"
CLI = [sys.executable, "-m", "kalicalib.cli"]


def finished_records(out: Path) -> set[str]:
    """Stems whose per-item record is a finished registration (ok or fallback)."""
    done = set()
    for path in out.glob("*.json"):
        if path.name == "predictions.json":
            continue
        try:
            if json.loads(path.read_text()).get("status") in ("ok", "fallback"):
                done.add(path.stem)
        except (OSError, ValueError):
            pass
    return done


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--corrupt", type=float, default=0.05)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", default="/tmp/kalicalib-predict-crash")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    subprocess.run(CLI + ["render", "--random", str(args.frames), "--seed", str(args.seed),
                          "--out", str(work / "render"), "--quiet"], check=True)
    images = work / "render" / "images"
    corrupt = sorted(rng.choice(args.frames, int(round(args.corrupt * args.frames)),
                                replace=False).tolist())
    for i in corrupt:  # half garbage, half a truncated PNG
        path = images / f"{i}.png"
        data = path.read_bytes()
        path.write_bytes(rng.bytes(64) if i % 2 else data[: len(data) // 3])
    out = work / "pred"
    kill_after = int(rng.integers(args.frames // 5, 4 * args.frames // 5))
    start = time.perf_counter()
    proc = subprocess.Popen(CLI + ["predict", str(images), "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while len(list(out.glob("*.json"))) < kill_after and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first_s = time.perf_counter() - start
    finished_at_kill = finished_records(out)
    after_kill = json.loads((out / "predictions.json").read_text())
    start = time.perf_counter()
    rerun = subprocess.run(CLI + ["predict", str(images), "--out", str(out), "--quiet"],
                           capture_output=True, text=True)
    rerun_s = time.perf_counter() - start
    skipped = int(re.search(r"\((\d+) already done\)", rerun.stdout).group(1))
    entries = json.loads((out / "predictions.json").read_text())
    errors = [i for i, e in enumerate(entries) if e.get("status") == "error"]
    in_order = all(
        e.get("status") == "error" or np.allclose(
            e["P"], json.loads((out / f"{i}.json").read_text())["camera"]["P"])
        for i, e in enumerate(entries))
    checks = {
        "after_kill_one_entry_per_input": len(after_kill) == args.frames,
        "after_rerun_one_entry_per_input": len(entries) == args.frames,
        "entries_in_input_order": in_order,
        "errors_are_the_corrupt_frames": errors == corrupt,
        "finished_items_reused": skipped == len(finished_at_kill),
        "rerun_exit_0": rerun.returncode == 0,
        "no_temporary_files_left": not list(out.glob(".*.tmp")),
    }
    result = {
        "frames": args.frames, "corrupt": len(corrupt), "seed": args.seed,
        "killed_after_records": kill_after, "finished_at_kill": len(finished_at_kill),
        "entries_finished_in_predictions_json_at_kill": sum(
            e.get("status") in ("ok", "fallback") for e in after_kill),
        "first_run_s": round(first_s, 1), "rerun_s": round(rerun_s, 1),
        "rerun_registered": args.frames - skipped,
        "rerun_img_per_s": round((args.frames - skipped) / rerun_s, 2),
        "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg()),
        "checks": checks,
    }
    print(json.dumps(result, indent=2))
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
