"""Throughput of ``kalicalib batch`` per engine with 1 and 2 workers, and each engine's
overhead per item, on the same items.

Items: ``--items`` rendered broadcast sequences (``kalicalib render --sequence``, hold-out
appearance, ``--frames`` frames and 3 shots each, 960×540), registered with the bundled
model and ``kalicalib video``'s defaults (the ONNX export is made before timing). For each
engine (local processes; Ray actors on a local cluster of this machine's cores, started
before timing and reported apart) and each worker count, one batch into a fresh folder:

- ``wall_s``: the whole batch (workers started, networks loaded, every item, summaries);
- ``item_s``: the items' own time, as the workers measured it;
- ``frames_per_s``: frames / wall_s;
- ``overhead_per_item_s`` (1 worker): (wall_s − item_s) / items — what the engine adds to
  each item, its start-up (process or actor, network loading) spread over the items;
- ``worker_peak_rss_mb``: the largest peak resident memory of a worker;
- ``identical_outputs``: every run wrote the same cameras.jsonl and predictions.json.

The machine is shared with other work: figures are of one run, at the load it had (the
load average is recorded). Run niced: ``nice -n 10 python benchmarks/bench_batch.py``.
Writes benchmarks/results/batch.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import tempfile
import time
from pathlib import Path

from kalicalib.batch.items import collect_items
from kalicalib.batch.local import LocalEngine
from kalicalib.batch.ray_engine import RayEngine
from kalicalib.batch.runner import run_batch
from kalicalib.batch.worker import WorkerConfig
from kalicalib.cli import main
from kalicalib.network.meta import weights_path
from kalicalib.registration.backends import cached_onnx

REPO = Path(__file__).resolve().parents[1]


def one_batch(items, engine, out: Path) -> dict:
    t0 = time.perf_counter()
    rows = run_batch(items, WorkerConfig(str(out)), engine, progress=False)
    wall = time.perf_counter() - t0
    assert all(r["status"] == "done" for r in rows), rows
    frames = sum(r["frames"] for r in rows)
    item_s = sum(r["seconds"] for r in rows)
    return {"engine": engine.name, "workers": engine.workers, "items": len(rows),
            "frames": frames, "wall_s": round(wall, 2), "item_s": round(item_s, 2),
            "frames_per_s": round(frames / wall, 2),
            "item_frames_per_s": round(frames / item_s, 2),
            "worker_peak_rss_mb": max(r["worker_peak_rss_mb"] or 0 for r in rows)}


def outputs_digest(out: Path) -> str:
    """SHA-256 over every item's cameras.jsonl and predictions.json."""
    digest = hashlib.sha256()
    for path in sorted(out.glob("*/cameras.jsonl")) + sorted(out.glob("*/predictions.json")):
        digest.update(path.read_bytes())
    return digest.hexdigest()


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--items", type=int, default=4)
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--work", help="folder for the sequences and outputs (default: temp)")
    args = parser.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-batch-"))
    seqs = work / "seq"
    if not seqs.exists():
        assert main(["render", "--sequence", str(args.items), "--frames", str(args.frames),
                     "--shots", "3", "--size", "960x540", "--seed", "1200", "--out",
                     str(seqs), "--quiet"]) == 0
    cached_onnx(weights_path(None))
    items = collect_items([str(p) for p in sorted(seqs.glob("seq_*/sequence.mp4"))])
    import ray
    t0 = time.perf_counter()
    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, logging_level="ERROR")
    ray_start = time.perf_counter() - t0
    runs = []
    for workers in (1, 2):  # engines alternate, so a change of load hits both
        for engine in (LocalEngine(workers), RayEngine(workers)):
            run = one_batch(items, engine, work / f"out-{engine.name}-{workers}")
            print(json.dumps(run))
            runs.append(run)
    ray.shutdown()
    digests = {run["engine"] + str(run["workers"]): outputs_digest(
        work / f"out-{run['engine']}-{run['workers']}") for run in runs}
    overhead = {r["engine"]: round((r["wall_s"] - r["item_s"]) / r["items"], 2)
                for r in runs if r["workers"] == 1}
    result = {"machine_cores": os.cpu_count(), "load_average_at_end": os.getloadavg(),
              "shared_machine": True, "size": [960, 540], "frames_per_item": args.frames,
              "weights": "bundled", "ray_cluster_start_s": round(ray_start, 2),
              "overhead_per_item_s": overhead,
              "identical_outputs": len(set(digests.values())) == 1, "runs": runs}
    out = REPO / "benchmarks" / "results" / "batch.json"
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}))
    print(f"→ {out}")


if __name__ == "__main__":
    main_()
