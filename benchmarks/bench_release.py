"""The release file's size, its load time, and `kalicalib demo` from a fresh cache.

Targets: fp16 release ≤ 30 MB, loads in < 2 s, `kalicalib demo` < 60 s on a fresh
install (a new process, an empty onnx cache: what a user's first run does).

Usage: python benchmarks/bench_release.py [--weights W] → prints the figures, writes
results/release.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from kalicalib.network.meta import weights_path
from kalicalib.registration import Registrar

RESULTS = Path(__file__).resolve().parent / "results" / "release.json"


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=None, help="default: the bundled model")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    path = weights_path(args.weights)
    start = time.perf_counter()
    import torch  # noqa: F401  (timed apart: every torch program pays it once)
    torch_import_s = time.perf_counter() - start
    loads = []
    for _ in range(3):
        start = time.perf_counter()
        registrar = Registrar.from_checkpoint(path, backend="torch")
        loads.append(time.perf_counter() - start)
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "KALICALIB_CACHE": str(Path(tmp) / "cache")}
        command = [sys.executable, "-c", "import sys; from kalicalib.cli import main; "
                   "sys.exit(main())", "demo", "--out", str(Path(tmp) / "demo")]
        if args.weights:
            command += ["--weights", str(path)]
        start = time.perf_counter()
        subprocess.run(command, check=True, env=env, capture_output=True)
        demo_s = time.perf_counter() - start
        summary = json.loads((Path(tmp) / "demo" / "summary.json").read_text())
    result = {
        "weights": str(path), "size_mb": round(path.stat().st_size / 2 ** 20, 2),
        "torch_import_s": round(torch_import_s, 2),
        "load_s": [round(t, 3) for t in loads], "load_s_best": round(min(loads), 3),
        "trained_courts": list(registrar.trained_courts),
        "demo_s": round(demo_s, 1), "demo_frames": summary["n"],
        "demo_per_court_cm": {c: round(v["mse_cm"], 1) for c, v in summary["per_court"].items()},
        "cpu_count": os.cpu_count(),
    }
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
