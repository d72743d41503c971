"""``kalicalib batch``: register many videos and folders into ``DIR/<item>/`` (docs/BATCH.md).

Every item is run by a worker that loads its network once, with the code of ``kalicalib
video`` (videos, and folders with ``--folders video``) or ``kalicalib predict`` (folders of
stills), so each item's files are those the single command writes. A bad item is recorded
in ``DIR/summary.csv`` and ``summary.json`` and the batch goes on; a rerun skips finished
items.
"""

from __future__ import annotations

import os
import sys

from ..batch.items import collect_items
from ..batch.local import LocalEngine
from ..batch.ray_engine import RayEngine, import_ray
from ..batch.runner import run_batch, totals
from ..batch.worker import WorkerConfig
from ..errors import InputError


def default_workers() -> int:
    """Local workers by default: one per two cores (each worker's network runtime uses
    several threads)."""
    return max(1, (os.cpu_count() or 2) // 2)


def run(args) -> int:
    """Exit 0 when every item is done or skipped, 1 when some failed, 2 on bad input."""
    if args.address and args.engine != "ray":
        raise InputError("--address: only with --engine ray")
    if args.engine == "ray":
        import_ray()  # the missing extra is an error before anything runs
    items = collect_items(args.inputs, court=args.court, weights=args.weights,
                          folders=args.folders)
    config = WorkerConfig(out_dir=args.out, device=args.device, mode=args.mode,
                          keyframe_every=args.keyframe_every, overlay=args.overlay,
                          fps=args.fps)
    if args.engine == "ray":
        engine = RayEngine(args.workers, args.retries, args.address, args.device)
    else:
        engine = LocalEngine(args.workers or default_workers(), args.retries)
    rows = run_batch(items, config, engine, progress=not args.quiet)
    for row in rows:
        if row["status"] == "error":
            print(f"error: {row['item']}: {row['error']}", file=sys.stderr)
    count = totals(rows)
    print(f"{len(rows)} items: {count['done']} done, {count['skipped']} already done, "
          f"{count['error']} errors; {count['frames']} frames → {args.out}/summary.csv")
    return 1 if count["error"] else 0
