"""Fine-tune the bundled model at 960×540 on one GPU inside a wall-clock budget.

One device command (benchmarks/gpu/README.md): the config's synthetic engine renders the
training frames on the fly in DataLoader workers (:mod:`stream`), the network trains from
``--init`` (default the bundled weights) with bf16 autocast and channels-last at the largest
batch of ``--batch-candidates`` that fits the GPU (or ``--batch``), validates on fixed
tuning-style sets every ``--val-every-s`` seconds, and stops itself ``--reserve-s`` before
``--budget-s`` (counted from the start of this process). It then writes, under ``--out``:

- ``best.pt.partNN`` — the fp16 release file (``kalicalib-release-1``) of the weights with
  the lowest mean validation error over all validation frames (the rule chosen before any
  result, README.md), split into parts of at most ``--part-mib`` MiB;
- ``last.pt.partNN`` — the same of the last weights, when they are not the best;
- ``manifest.json`` — each file's and part's size and SHA-256 (``join.py`` checks them),
  the validation history, the batch probe, throughput and where the time went.

Usage: python benchmarks/gpu/train_960.py --out DIR [--budget-s 480] [--batch N]
       [--size 960x540] [--workers 15] [--device cuda] [--max-steps N] [--val-per-set 24]
The CPU smoke test (tests/test_gpu_driver.py) runs it with ``--device cpu --size 64x36``.
"""

from __future__ import annotations

import time

START = time.monotonic()  # the budget counts from here: imports are part of the run

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from parts import MIB, split_file  # noqa: E402
from stream import (VAL_SETS, collate, find_pool, network_batch, training_stream,  # noqa: E402
                    worker_init)
from validation import render_validation, validate  # noqa: E402

from kalicalib.camera import resize_matrix  # noqa: E402
from kalicalib.challenge import camera_from_entry, camera_to_entry  # noqa: E402
from kalicalib.errors import InputError, KalicalibError  # noqa: E402
from kalicalib.files import write_json  # noqa: E402
from kalicalib.network.loss import KaliCalibLoss  # noqa: E402
from kalicalib.network.meta import weights_path  # noqa: E402
from kalicalib.network.weights import (build_model, load_init, read_state_dict,  # noqa: E402
                                       save_release)
from kalicalib.training import load_config  # noqa: E402
from kalicalib.training.env import amp_dtype, autocast, pick_device, seed_everything  # noqa: E402

SELECTION_RULE = "lowest mean validation error (cm) over all validation frames"


def size_arg(text: str) -> tuple[int, int]:
    """``WxH`` → (W, H), both positive multiples of 4."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH (e.g. 960x540), got {text!r}") from None
    if min(w, h) <= 0 or w % 4 or h % 4:
        raise argparse.ArgumentTypeError(f"width and height must be positive multiples of 4, "
                                         f"got {text!r}")
    return w, h


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="where the parts and manifest go")
    p.add_argument("--config", default="release_gpu960")
    p.add_argument("--init", default="bundled", help="weights to start from")
    p.add_argument("--budget-s", type=float, default=480.0,
                   help="wall seconds for the whole run, from the start of this process")
    p.add_argument("--reserve-s", type=float, default=40.0,
                   help="kept back from the budget for the final validation and the files")
    p.add_argument("--size", type=size_arg, default=None,
                   help="input WxH (default the config's)")
    p.add_argument("--batch", type=int, default=None, help="skip the probe: this batch")
    p.add_argument("--batch-candidates", type=int, nargs="+", default=[32, 24, 16, 8],
                   help="tried largest first on CUDA; the largest that fits is used")
    p.add_argument("--workers", type=int, default=None,
                   help="rendering workers (default the config's, at most cores − 1)")
    p.add_argument("--device", default=None, help="cuda (default when present) or cpu")
    p.add_argument("--lr", type=float, default=None, help="default the config's")
    p.add_argument("--warmup-steps", type=int, default=50)
    p.add_argument("--val-every-s", type=float, default=75.0)
    p.add_argument("--val-per-set", type=int, default=24, help=f"frames of each of the "
                   f"{len(VAL_SETS)} validation sets")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many steps")
    p.add_argument("--poses", default=None, help="the training pose pool (dsr_val_2022-04.json)")
    p.add_argument("--part-mib", type=float, default=15.0)
    p.add_argument("--prefetch", type=int, default=8, help="items queued per worker")
    p.add_argument("--work", type=Path, default=None,
                   help="scratch folder for the whole release files (default a temporary one)")
    args = p.parse_args(argv)
    for name in ("batch", "workers", "val_per_set", "max_steps", "prefetch"):
        value = getattr(args, name)
        if value is not None and value < (0 if name == "workers" else 1):
            p.error(f"--{name.replace('_', '-')}: must be ≥ {0 if name == 'workers' else 1}, "
                    f"got {value}")
    if args.budget_s <= args.reserve_s:
        p.error(f"--budget-s ({args.budget_s}) must exceed --reserve-s ({args.reserve_s})")
    return args


def elapsed() -> float:
    return time.monotonic() - START


def log(message: str) -> None:
    print(f"[{elapsed():6.1f} s] {message}", flush=True)


# ------------------------------------------------------------------------------ setup
def build_config(args):
    overrides = {"data": {"synthetic": {"poses": str(find_pool(args.poses))}}}
    if args.size:
        overrides["input_size"] = list(args.size)
    if args.lr is not None:
        overrides["optim"] = {"lr": args.lr}
    return load_config(args.config, overrides=overrides)


def mean_camera_entry(init_path: Path, input_size) -> dict | None:
    """The init weights' mean training camera at this run's input size (the fallback)."""
    entry = (read_state_dict(init_path, "init weights").get("meta") or {}).get("mean_camera")
    if not entry:
        return None
    camera = camera_from_entry(entry, f"{init_path} mean_camera")
    size = tuple(input_size)
    return camera_to_entry(camera.transformed(resize_matrix(camera.image_size, size), size))


def probe_batch(model, criterion, config, dev, dtype, channels_last, candidates) -> tuple:
    """The largest candidate batch whose bf16 train step fits in 90 % of the GPU memory;
    returns (batch, per-candidate records). Weights are left unchanged (no optimizer step)."""
    w, h = config.input_size
    c = config.grid.n_channels
    total = torch.cuda.get_device_properties(dev).total_memory
    records = []
    for batch in sorted(set(candidates), reverse=True):
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(dev)
        try:
            x = torch.randn(batch, 3, h, w, device=dev)
            x = x.contiguous(memory_format=torch.channels_last if channels_last
                             else torch.contiguous_format)
            labels = torch.randint(0, c, (batch, h // 4, w // 4), device=dev)
            y = torch.nn.functional.one_hot(labels, c).permute(0, 3, 1, 2).float()
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                with autocast(dev, dtype):
                    logits = model(x)
                criterion(logits, y).backward()
                torch.cuda.synchronize(dev)
                times.append(time.perf_counter() - t0)
            model.zero_grad(set_to_none=True)
            peak = torch.cuda.max_memory_allocated(dev)
            fits = peak <= 0.9 * total
            records.append({"batch": batch, "peak_gib": peak / 2 ** 30, "fits": fits,
                            "step_s": min(times[1:]), "img_per_s": batch / min(times[1:])})
            log(f"probe batch {batch}: peak {peak / 2 ** 30:.1f} GiB of {total / 2 ** 30:.0f}, "
                f"fwd+bwd {min(times[1:]):.3f} s ({batch / min(times[1:]):.0f} img/s)"
                f"{'' if fits else ': over 90 %'}")
            del x, y, labels, logits
            if fits:
                return batch, records
        except torch.cuda.OutOfMemoryError:
            x = y = labels = logits = None  # noqa: F841 (freed before the next size)
            model.zero_grad(set_to_none=True)
            records.append({"batch": batch, "fits": False, "oom": True})
            log(f"probe batch {batch}: out of memory")
    raise InputError(f"--batch-candidates: none of {candidates} fits the GPU")


# ------------------------------------------------------------------------------ the run
def lr_at(step: int, train_s: float, train_budget_s: float, config, warmup: int) -> float:
    """Linear warm-up from lr/10 over ``warmup`` steps, × ``lr_drop_factor`` after
    ``lr_drop_fraction`` of the training time budget."""
    lr = config.optim.lr
    if warmup and step < warmup:
        lr *= 0.1 + 0.9 * step / warmup
    if train_s >= config.optim.lr_drop_fraction * train_budget_s:
        lr *= config.optim.lr_drop_factor
    return lr


def run(args) -> dict:
    config = build_config(args)
    dev = pick_device(args.device)
    cuda = dev.type == "cuda"
    seed_everything(config.seed, config.run.deterministic)
    if cuda:
        torch.backends.cudnn.benchmark = not config.run.deterministic
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    if config.run.threads:
        torch.set_num_threads(config.run.threads)
    workers = args.workers if args.workers is not None else config.run.num_workers
    workers = max(0, min(workers, os.cpu_count() or 1))
    pool = find_pool(args.poses)
    log(f"config {config.name}: {config.input_size[0]}x{config.input_size[1]}, device {dev}"
        f"{' (' + torch.cuda.get_device_name(dev) + ')' if cuda else ''}, {workers} workers, "
        f"torch {torch.__version__}, pose pool {pool}")

    net_config = dataclasses.replace(config.net, pretrained=None)
    model, _ = build_model(net_config)
    init_path = load_init(model, weights_path(args.init), config.grid)
    meta = config.meta()
    meta["mean_camera"] = mean_camera_entry(init_path, config.input_size)
    mean_camera = (camera_from_entry(meta["mean_camera"], "mean camera")
                   if meta["mean_camera"] else None)
    dtype = amp_dtype(config.run.amp, dev)
    channels_last = config.run.channels_last and cuda
    model = model.to(dev, memory_format=torch.channels_last if channels_last
                     else torch.contiguous_format).train()
    criterion = KaliCalibLoss(config.grid.n_channels, config.loss.keypoint_weight,
                              config.loss.background_weight).to(dev)
    log(f"init {init_path}; amp {dtype}, channels-last {channels_last}")

    val_items = render_validation(config, pool, args.val_per_set, workers)
    log(f"validation: {sum(len(v) for v in val_items.values())} frames in {len(val_items)} sets")

    stream = training_stream(config)
    loader = DataLoader(stream, batch_size=None, num_workers=workers,
                        worker_init_fn=worker_init, timeout=300 if workers else 0,
                        prefetch_factor=args.prefetch if workers else None)
    items = iter(loader)  # the workers start rendering while the probe runs

    probe = []
    if args.batch is not None:
        batch = args.batch
    elif cuda:
        batch, probe = probe_batch(model, criterion, config, dev, dtype, channels_last,
                                   args.batch_candidates)
    else:
        batch = min(args.batch_candidates)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.optim.lr,
                                  weight_decay=config.optim.weight_decay,
                                  **({"fused": True} if cuda else {}))
    log(f"batch {batch}; lr {config.optim.lr:g}, ×{config.optim.lr_drop_factor:g} after "
        f"{config.optim.lr_drop_fraction:.0%} of the training time")

    history, best, best_state = [], math.inf, None
    step, frames, wait_s = 0, 0, 0.0
    t_train = time.monotonic()
    stop_at = START + args.budget_s - args.reserve_s
    train_budget = max(stop_at - t_train, 1e-6)
    next_val = t_train + args.val_every_s
    next_print = t_train + 10.0
    loss_value = math.nan

    def record(kind: str) -> None:
        nonlocal best, best_state
        now = time.monotonic()
        v = validate(model, criterion, config, val_items, dev, dtype, channels_last,
                     mean_camera, batch)
        row = {"step": step, "frames": frames, "train_s": now - t_train, "kind": kind,
               "val_s": time.monotonic() - now, "train_loss": loss_value, **v}
        history.append(row)
        sets = ", ".join(f"{k.split(',')[0].replace('pool ', '')}{' h' if 'hold-out' in k else ' t'}"
                         f" {s['mean_cm']:.1f}" for k, s in v["sets"].items())
        improved = v["mean_cm"] < best
        if improved:
            best = v["mean_cm"]
            best_state = {k: t.detach().to("cpu", copy=True) for k, t in model.state_dict().items()}
            row["best"] = True
        log(f"validation at step {step} ({frames} frames): mean {v['mean_cm']:.2f} cm over "
            f"{v['n']} frames{' (best)' if improved else ''} [{sets}] in {row['val_s']:.1f} s")

    record("start")  # the init weights at this size: the figure to beat
    while time.monotonic() < stop_at and (args.max_steps is None or step < args.max_steps):
        t0 = time.monotonic()
        chunk = collate([next(items) for _ in range(batch)])
        wait_s += time.monotonic() - t0
        x, y = network_batch(chunk, config.grid.n_channels, dev, channels_last=channels_last)
        lr = lr_at(step, time.monotonic() - t_train, train_budget, config, args.warmup_steps)
        for group in optimizer.param_groups:
            group["lr"] = lr
        with autocast(dev, dtype):
            logits = model(x)
        loss = criterion(logits, y)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        step += 1
        frames += batch
        now = time.monotonic()
        if now >= next_print:
            loss_value = float(loss.detach())
            rate = frames / max(now - t_train, 1e-9)
            log(f"step {step}: {frames} frames, {rate:.1f} frames/s, loss {loss_value:.4g}, "
                f"lr {lr:.2e}, waiting for frames {wait_s / max(now - t_train, 1e-9):.0%}")
            next_print = now + 10.0
        if now >= next_val and now < stop_at:
            loss_value = float(loss.detach())
            record("periodic")
            next_val = time.monotonic() + args.val_every_s
    train_s = time.monotonic() - t_train
    del items, loader  # the workers stop
    if step:
        loss_value = float(loss.detach())
        if history[-1]["step"] != step:
            record("final")
    return finish(args, config, meta, model, history, best_state, batch, probe, step, frames,
                  train_s, wait_s, dev)


def finish(args, config, meta, model, history, best_state, batch, probe, step, frames,
           train_s, wait_s, dev) -> dict:
    """Write the release files' parts and the manifest (last) under ``args.out``."""
    args.out.mkdir(parents=True, exist_ok=True)
    work = Path(args.work or tempfile.mkdtemp(prefix="train_960_"))
    work.mkdir(parents=True, exist_ok=True)
    best_row = min(history, key=lambda r: r["mean_cm"])
    files = {}
    release = model.to("cpu").float()
    last_state = {k: v.detach().clone() for k, v in release.state_dict().items()}
    candidates = [("best", best_state, best_row)]
    if history[-1] is not best_row:
        candidates.append(("last", last_state, history[-1]))
    for name, state, row in candidates:
        release.load_state_dict(state)
        path = work / f"{name}.pt"
        save_release(release, {**meta, "gpu_run": {"step": row["step"], "frames": row["frames"],
                                                   "val_mean_cm": row["mean_cm"]}}, path)
        entry = split_file(path, args.out, int(args.part_mib * MIB))
        entry.update(step=row["step"], frames=row["frames"], val_mean_cm=row["mean_cm"])
        files[name] = entry
    manifest = {
        "format": "kalicalib-gpu-run-1", "files": files, "chosen": "best",
        "selection_rule": SELECTION_RULE, "config": config.raw, "args": _plain(vars(args)),
        "device": torch.cuda.get_device_name(dev) if dev.type == "cuda" else platform.processor()
        or platform.machine(), "torch": torch.__version__, "cpu_count": os.cpu_count(),
        "input_size": list(config.input_size), "batch": batch, "probe": probe, "steps": step,
        "frames": frames, "train_s": train_s, "frames_per_s": frames / max(train_s, 1e-9),
        "waiting_for_frames_share": wait_s / max(train_s, 1e-9),
        "val_sets": {k: {"court": v[0], "rezoom": list(v[1]), "families": v[2], "seed": v[3]}
                     for k, v in VAL_SETS.items()},
        "val_per_set": args.val_per_set, "history": history, "elapsed_s": elapsed(),
    }
    write_json(args.out / "manifest.json", manifest, indent=1)
    log(f"{step} steps, {frames} frames in {train_s:.0f} s ({manifest['frames_per_s']:.1f} "
        f"frames/s, waiting for frames {manifest['waiting_for_frames_share']:.0%}); best "
        f"validation {best_row['mean_cm']:.2f} cm at step {best_row['step']} (start "
        f"{history[0]['mean_cm']:.2f}); wrote {sum(len(f['parts']) for f in files.values())} "
        f"parts and manifest.json to {args.out}")
    return manifest


def _plain(values: dict) -> dict:
    return {k: str(v) if isinstance(v, Path) else v for k, v in values.items()}


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        run(args)
    except KalicalibError as exc:
        print(f"train_960: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
