"""``kalicalib train``: a config (+ command-line overrides) → frame sources → training."""

from __future__ import annotations

import os

from ..training import TrainResult, load_config, make_sources, train


def run_from_args(config_path, out_dir, data_root=None, synthetic: bool = False,
                  resume: bool = False, epochs: int | None = None, pretrained: str | None = None,
                  device: str | None = None, progress: bool = True,
                  init: str | None = None) -> TrainResult:
    """What ``kalicalib train`` does: config (+ overrides) → sources → :func:`train`."""
    overrides: dict = {}
    if epochs is not None:
        overrides["optim"] = {"epochs": int(epochs)}
    if pretrained is not None:
        overrides["net"] = {"pretrained": None if pretrained == "none" else pretrained}
    if init is not None:
        overrides["init"] = None if init == "none" else init
    config = load_config(config_path, None, overrides)
    train_source, val_source = make_sources(config, data_root, synthetic)
    return train(config, out_dir, train_source, val_source, resume=resume, progress=progress,
                 device=device)


def run(args) -> int:
    """``kalicalib train``."""
    result = run_from_args(args.config, args.out, args.data, args.synthetic, args.resume,
                           args.epochs, args.pretrained, args.device, not args.quiet,
                           args.init)
    if int(os.environ.get("RANK", "0")) != 0:  # torchrun: rank 0 reports
        return 0
    best = result.best_val_mse_cm
    print(f"trained {result.epochs_done} epochs into {args.out}/ (best val "
          f"{best:.2f} cm)" if best < float("inf") else
          f"trained {result.epochs_done} epochs into {args.out}/")
    return 0
