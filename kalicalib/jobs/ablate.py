"""``kalicalib ablate``: the paper's Table 1 rerun, one training run per config."""

from __future__ import annotations

from pathlib import Path

from ..training import make_sources
from ..training.ablate import default_configs, load_rows, run_ablation


def run(args) -> int:
    """``kalicalib ablate``."""
    overrides = {"optim": {"epochs": args.epochs}} if args.epochs else None
    paths = [Path(p) for p in args.configs] if args.configs else default_configs()
    rows = load_rows(paths, Path(args.base) if args.base else None, overrides)
    split = "real val split (folds B)" if args.data else "synthetic val frames"
    table = run_ablation(rows, args.out, lambda cfg: make_sources(cfg, args.data, args.synthetic),
                         split, progress=not args.quiet, resume=args.resume)
    failed = [r.name for r in rows if r.error]
    print(table.read_text(), end="")
    print(f"table written to {table}" + (f" ({len(failed)} runs failed: {failed})" if failed else ""))
    return 0
