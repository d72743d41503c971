"""Training: the paper's recipe with exact resume, DDP, AMP and validation on the metric.

``train(config, out_dir, train_source, val_source)`` writes into ``out_dir``:

- ``last.pt`` — after every epoch, atomically: weights, optimizer, scheduler, AMP scaler,
  RNG states, metric history. ``resume=True`` continues from it exactly: items are pure
  functions of (seed, epoch, index) and the sampler's order of (seed, epoch), so a killed
  and resumed run ends with the weights of an uninterrupted one.
- ``best.pt`` — the epoch with the lowest validation error (official metric, cm).
- ``model.pt`` — a weights-only fp16 release of the best (else last) weights.
- ``metrics.csv`` (and TensorBoard events when installed), ``curves.png`` at the end.

Distributed: launched by ``torchrun --nproc_per_node N`` (``RANK``/``WORLD_SIZE`` set), each
process trains on its shard of every epoch with batch ``optim.batch_size`` (NCCL on CUDA,
gloo on CPU); rank 0 validates and writes. AMP and channels_last are used on CUDA only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from .errors import InputError, KalicalibError, atomic_output, atomic_write_bytes
from .loss import KaliCalibLoss
from .model import CHECKPOINT_FORMAT, KaliCalibNet, _read_state_dict, build_model, save_release
from .train_config import TrainConfig

CSV_FIELDS = ("epoch", "step", "lr", "train_loss", "img_per_s", "epoch_s", "val_loss",
              "val_mse_cm", "val_median_cm", "val_fallback", "val_n")


# ------------------------------------------------------------------------------ environment
@dataclass
class DistEnv:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    initialized_here: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def setup_distributed(device: torch.device) -> DistEnv:
    """Join the process group torchrun describes in the environment (no-op when alone)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistEnv()
    env = DistEnv(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        env.initialized_here = True
    return env


def pick_device(env_local_rank: int = 0, requested: str | None = None) -> torch.device:
    if requested:
        if requested.startswith("cuda") and not torch.cuda.is_available():
            raise InputError(f"device: {requested!r} asked for, but torch sees no CUDA device")
        return torch.device(requested)
    if torch.cuda.is_available():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", env_local_rank)))
    return torch.device("cpu")


def amp_dtype(config: TrainConfig, device: torch.device) -> torch.dtype | None:
    """The autocast dtype, or None for float32 (always on CPU)."""
    if device.type != "cuda" or config.run.amp == "off":
        return None
    if config.run.amp == "fp16":
        return torch.float16
    if config.run.amp == "bf16" or torch.cuda.is_bf16_supported():
        return torch.bfloat16
    return torch.float16


def seed_everything(seed: int, deterministic: bool) -> None:
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)
    if deterministic:
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True


def rng_state() -> dict:
    """Global RNG states in types ``torch.load(weights_only=True)`` accepts."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    state = {"torch": torch.get_rng_state(), "python": _to_lists(random.getstate()),
             "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss),
                       float(gauss)]}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _to_lists(value):
    return [_to_lists(v) for v in value] if isinstance(value, (tuple, list)) else value


def _to_tuples(value):
    return tuple(_to_tuples(v) for v in value) if isinstance(value, list) else value


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    random.setstate(_to_tuples(state["python"]))
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# ------------------------------------------------------------------------------ data
class SkipBadItems(Dataset):
    """Wraps a dataset: an item that fails with a KalicalibError (corrupt file, degenerate
    view) is reported on stderr and replaced by the next index, deterministically."""

    def __init__(self, dataset, max_tries: int = 8):
        self.dataset = dataset
        self.max_tries = max_tries

    def __len__(self) -> int:
        return len(self.dataset)

    def set_epoch(self, epoch: int) -> None:
        self.dataset.set_epoch(epoch)

    def __getitem__(self, index: int):
        errors = []
        for k in range(self.max_tries):
            i = (index + k) % len(self.dataset)
            try:
                return self.dataset[i]
            except KalicalibError as exc:
                errors.append(str(exc))
                print(f"kalicalib train: skipping item {i}: {exc}", file=sys.stderr)
        raise InputError(f"training data: {self.max_tries} consecutive items failed, "
                         f"last: {errors[-1]}")


def make_datasets(config: TrainConfig, train_source, val_source=None):
    """(train, val) TrainingDatasets; validation frames are not augmented."""
    from .datasets.augment import AugmentConfig
    from .datasets.training import TrainingDataset

    grid = config.keypoint_grid()
    augment = config.augment_config()
    targets = config.targets_config()
    train = TrainingDataset(train_source, grid, config.input_size, augment, targets,
                            seed=config.seed)
    val = None
    if val_source is not None:
        clean = AugmentConfig(flip=False, color_jitter=False, normalize=augment.normalize)
        val = TrainingDataset(val_source, grid, config.input_size, clean, targets,
                              seed=config.seed + 1)
    return SkipBadItems(train), (SkipBadItems(val) if val is not None else None)


def _collate(items: list[dict]) -> dict:
    keep = ("image", "target", "P")
    out = {k: torch.stack([it[k] for it in items]) for k in keep}
    out["key"] = [it["key"] for it in items]
    return out


def _loader(dataset, batch_size: int, sampler, num_workers: int, drop_last: bool,
            pin: bool) -> DataLoader:
    return DataLoader(dataset, batch_size=batch_size, sampler=sampler, num_workers=num_workers,
                      collate_fn=_collate, drop_last=drop_last, pin_memory=pin,
                      persistent_workers=False)


# ------------------------------------------------------------------------------ mean camera
def mean_camera_entry(cameras, input_size: tuple[int, int]) -> dict:
    """The fallback camera: the mean of the cameras' normalised floor homographies.

    Each ``H = P[:, [0, 1, 3]]`` (at the network input size) is scaled to unit Frobenius
    norm with the sign that gives the court centre positive depth; the element-wise mean of
    these is turned into a camera by :func:`kalicalib.homography.homography_to_camera`.
    Returns a challenge-format dict (:func:`kalicalib.challenge.camera_to_entry`).
    """
    from .challenge import camera_to_entry
    from .homography import homography_to_camera

    total = np.zeros((3, 3))
    for camera in cameras:
        H = camera.floor_homography
        depth = H[2] @ np.array([1400.0, 750.0, 1.0])
        total += np.sign(depth or 1.0) * H / np.linalg.norm(H)
    if not np.any(total):
        raise InputError("mean camera: no training cameras")
    return camera_to_entry(homography_to_camera(total / np.abs(total).max(), input_size))


def sample_training_cameras(source, input_size: tuple[int, int], n: int) -> list:
    """Cameras of up to ``n`` training frames (epoch 0, evenly spaced), at the input size."""
    from .datasets.training import resize_frame

    if len(source) == 0:
        raise InputError("training data: the frame source is empty")
    source.set_epoch(0)
    indices = np.unique(np.linspace(0, len(source) - 1, min(n, len(source))).round().astype(int))
    cameras = []
    for i in indices:
        try:
            frame = source[int(i)]
        except KalicalibError as exc:
            print(f"kalicalib train: mean camera skips frame {i}: {exc}", file=sys.stderr)
            continue
        cameras.append(resize_frame(frame.image, frame.camera, input_size)[1])
    return cameras


# ------------------------------------------------------------------------------ validation
@torch.no_grad()
def evaluate(model: torch.nn.Module, loader, criterion, config: TrainConfig, device,
             mean_camera=None, dtype=None) -> dict:
    """Validation loss and the official metric (cm) over a loader of clean val items.

    Every image is registered from its softmax heatmaps (:func:`register_heatmaps`; a failed
    registration falls back to ``mean_camera``) and scored against its true ``P``.
    """
    from .metric import per_image_errors_cm
    from .registration import register_heatmaps

    grid = config.keypoint_grid()
    model.eval()
    losses, preds, gts, fallbacks = [], [], [], 0
    for batch in loader:
        x = batch["image"].to(device)
        with _autocast(device, dtype):
            logits = model(x)
        losses.append(float(criterion(logits, batch["target"].to(device))) * len(x))
        probs = torch.softmax(logits.float(), dim=1).cpu().numpy()
        for p, P, key in zip(probs, batch["P"].numpy(), batch["key"]):
            try:
                reg = register_heatmaps(p, grid, config.input_size, fallback_camera=mean_camera)
                preds.append(reg.camera.P)
                fallbacks += reg.status != "ok"
            except KalicalibError as exc:  # scored as the official missing camera
                print(f"kalicalib train: validation {key}: {exc}", file=sys.stderr)
                preds.append(np.full((3, 4), np.nan))
                fallbacks += 1
            gts.append(P)
    if not preds:
        return {}
    errors = per_image_errors_cm(np.stack(preds), np.stack(gts), *config.input_size)
    return {"val_loss": sum(losses) / len(preds), "val_mse_cm": float(np.mean(errors)),
            "val_median_cm": float(np.median(errors)), "val_fallback": fallbacks / len(preds),
            "val_n": len(preds)}


def _autocast(device: torch.device, dtype):
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)


# ------------------------------------------------------------------------------ logging
class MetricsLog:
    """CSV (rewritten atomically from the history) and optional TensorBoard."""

    def __init__(self, out_dir: Path, tensorboard):
        self.path = out_dir / "metrics.csv"
        self.writer = None
        if tensorboard in (True, "auto", "true"):
            try:
                from torch.utils.tensorboard import SummaryWriter
                self.writer = SummaryWriter(str(out_dir / "tensorboard"))
            except ImportError:
                if tensorboard is True or tensorboard == "true":
                    print("kalicalib train: tensorboard is not installed "
                          "(pip install kalicalib[tensorboard]); logging to CSV only",
                          file=sys.stderr)

    def write(self, history: list[dict]) -> None:
        import csv

        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(history)
        with atomic_output(self.path) as handle:
            handle.write(buffer.getvalue())
        if self.writer is not None and history:
            row = history[-1]
            for key, value in row.items():
                if key not in ("epoch", "step") and isinstance(value, (int, float)):
                    self.writer.add_scalar(key, value, row["epoch"])
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def plot_curves(history: list[dict], path: Path) -> None:
    """PNG of train/val loss, the val metric and the learning rate against the epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [r["epoch"] for r in history]
    val = [r for r in history if r.get("val_mse_cm") not in (None, "")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(epochs, [r["train_loss"] for r in history], label="train")
    axes[0].plot([r["epoch"] for r in val], [r["val_loss"] for r in val], "o-", label="val")
    axes[0].set(title="loss (weighted CE)", xlabel="epoch", yscale="log")
    axes[0].legend()
    axes[1].plot([r["epoch"] for r in val], [r["val_mse_cm"] for r in val], "o-")
    axes[1].set(title="val error (official metric)", xlabel="epoch", ylabel="cm")
    axes[2].plot(epochs, [r["lr"] for r in history])
    axes[2].set(title="learning rate", xlabel="epoch", yscale="log")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


# ------------------------------------------------------------------------------ checkpoints
def _unwrap(model: torch.nn.Module) -> KaliCalibNet:
    return getattr(model, "module", model)


def save_training_state(path: Path, model, optimizer, scheduler, scaler, epoch: int, step: int,
                        history: list[dict], best: float, meta: dict, config: TrainConfig) -> None:
    state = {
        "format": CHECKPOINT_FORMAT, "model": _unwrap(model).state_dict(), "meta": meta,
        "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
        "scaler": scaler.state_dict(), "epoch": epoch, "step": step, "history": history,
        "best": best, "rng": rng_state(), "config": config.raw,
    }
    with atomic_output(path, "wb") as handle:
        torch.save(state, handle)


def _check_resumable(state: dict, config: TrainConfig, path: Path) -> None:
    saved = state.get("config") or {}
    for key in ("net", "grid", "input_size", "seed"):
        if saved.get(key) != config.raw.get(key):
            raise InputError(f"{path}: the run was started with another {key!r} "
                             f"({saved.get(key)} vs {config.raw.get(key)}); resume with its config")


# ------------------------------------------------------------------------------ the loop
@dataclass
class TrainResult:
    out_dir: Path
    epochs_done: int
    history: list[dict] = field(default_factory=list)
    best_val_mse_cm: float = math.inf
    model: KaliCalibNet | None = None


def train(config: TrainConfig, out_dir, train_source, val_source=None, resume: bool = False,
          progress: bool = True, device: str | None = None,
          step_callback: Callable[[int], None] | None = None) -> TrainResult:
    """Train a KaliCalibNet; see the module docstring for what is written.

    Args:
        train_source, val_source: :class:`~kalicalib.datasets.base.FrameSource` objects.
        resume: continue from ``out_dir/last.pt`` (a fresh start when there is none).
        step_callback: called with the global step after every optimizer step (tests use it
            to interrupt a run).
    Returns:
        a :class:`TrainResult` (on every rank; only rank 0 writes files).
    """
    out_dir = Path(out_dir)
    dev = pick_device(0, device)
    env = setup_distributed(dev)
    try:
        return _train(config, out_dir, train_source, val_source, resume, progress, dev, env,
                      step_callback)
    finally:
        if env.initialized_here:
            dist.destroy_process_group()


def _train(config, out_dir, train_source, val_source, resume, progress, dev, env,
           step_callback) -> TrainResult:
    if config.run.threads:
        torch.set_num_threads(config.run.threads)
    last_path = out_dir / "last.pt"
    if last_path.exists() and not resume:
        raise InputError(f"{out_dir}: already holds a run (last.pt); pass --resume to continue "
                         "it or choose another --out")
    seed_everything(config.seed, config.run.deterministic)
    net_config = config.net_config()
    grid = config.keypoint_grid()
    if net_config.n_channels != grid.n_channels:
        raise InputError(f"config net.n_channels: {net_config.n_channels}, but the grid has "
                         f"{grid.n_channels} channels (keypoints + background)")
    resuming = resume and last_path.exists()
    if resuming:  # the checkpoint holds the weights: no ImageNet download on resume
        net_config = dataclasses.replace(net_config, pretrained=None)
    model, report = build_model(net_config)
    if env.is_main and net_config.pretrained:
        print(f"pretrained encoder {net_config.pretrained}: {len(report['loaded'])} keys loaded, "
              f"{len(report['missing'])} missing {report['missing'][:6]}", file=sys.stderr)
        with atomic_output(out_dir / "pretrained_keys.json") as handle:
            json.dump({"source": str(net_config.pretrained), **report}, handle, indent=1)
    dtype = amp_dtype(config, dev)
    channels_last = config.run.channels_last and dev.type == "cuda"
    model = model.to(dev, memory_format=torch.channels_last if channels_last else
                     torch.contiguous_format)
    criterion = KaliCalibLoss(grid.n_channels, config.loss.keypoint_weight,
                              config.loss.background_weight).to(dev)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.optim.lr,
                                  weight_decay=config.optim.weight_decay)
    scheduler = torch.optim.lr_scheduler.MultiStepLR(
        optimizer, milestones=[config.optim.lr_drop_epoch], gamma=config.optim.lr_drop_factor)
    scaler = torch.amp.GradScaler(dev.type, enabled=dtype == torch.float16)

    train_set, val_set = make_datasets(config, train_source, val_source)
    if len(train_set) < config.optim.batch_size * env.world_size:
        raise InputError(f"training data: {len(train_set)} frames, fewer than one batch of "
                         f"{config.optim.batch_size} per process × {env.world_size}")
    meta = {"net": {**net_config.as_dict(), "pretrained": None}, "grid": config.grid_meta(),
            "input_size": list(config.input_size), "normalize": "imagenet"}

    start_epoch, step, history, best = 0, 0, [], math.inf
    if resuming:
        state = _read_state_dict(last_path, "checkpoint")
        _check_resumable(state, config, last_path)
        _unwrap(model).load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        scaler.load_state_dict(state["scaler"])
        start_epoch, step, history, best = (state["epoch"], state["step"], state["history"],
                                            state["best"])
        meta = state["meta"]
        set_rng_state(state["rng"])
    elif env.is_main and config.run.mean_camera_samples > 0:
        cameras = sample_training_cameras(train_source, config.input_size,
                                          config.run.mean_camera_samples)
        meta["mean_camera"] = mean_camera_entry(cameras, config.input_size)
    if env.distributed:
        meta = _broadcast_object(meta)
    mean_cam = _mean_camera(meta)

    if env.distributed:
        from torch.nn.parallel import DistributedDataParallel

        model = DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda"
                                        else None)
    sampler = DistributedSampler(train_set, num_replicas=env.world_size, rank=env.rank,
                                 shuffle=True, seed=config.seed, drop_last=True)
    pin = dev.type == "cuda"
    loader = _loader(train_set, config.optim.batch_size, sampler, config.run.num_workers, True,
                     pin)
    val_loader = None
    if val_set is not None and env.is_main:
        val_items = val_set
        if config.run.val_max_items:
            val_items = torch.utils.data.Subset(val_set, range(min(len(val_set),
                                                                   config.run.val_max_items)))
        val_loader = _loader(val_items, config.optim.batch_size, None, config.run.num_workers,
                             False, pin)

    epochs = config.optim.epochs
    steps_per_epoch = len(loader)
    log = MetricsLog(out_dir, config.run.tensorboard) if env.is_main else None
    bar = _progress_bar(progress and env.is_main, epochs * steps_per_epoch,
                        start_epoch * steps_per_epoch)
    imgs_per_step = config.optim.batch_size * env.world_size
    try:
        for epoch in range(start_epoch, epochs):
            train_set.set_epoch(epoch)
            sampler.set_epoch(epoch)
            model.train()
            t0, loss_sum, n_steps = time.perf_counter(), torch.zeros((), device=dev), 0
            for batch in loader:
                loss = _train_step(model, batch, criterion, optimizer, scaler, config, dev, dtype,
                                   channels_last)
                loss_sum += loss
                n_steps += 1
                step += 1
                if bar is not None:
                    rate = n_steps * imgs_per_step / max(time.perf_counter() - t0, 1e-9)
                    bar.set_postfix(epoch=epoch + 1, loss=f"{float(loss):.4g}",
                                    lr=f"{optimizer.param_groups[0]['lr']:.1e}",
                                    img_s=f"{rate:.1f}", refresh=False)
                    bar.update(1)
                if step_callback is not None:
                    step_callback(step)
            epoch_loss = _mean_across_ranks(loss_sum / max(n_steps, 1), env)
            lr = optimizer.param_groups[0]["lr"]
            scheduler.step()
            elapsed = time.perf_counter() - t0
            row = {"epoch": epoch + 1, "step": step, "lr": lr, "train_loss": epoch_loss,
                   "img_per_s": n_steps * imgs_per_step / max(elapsed, 1e-9), "epoch_s": elapsed}
            is_val_epoch = (epoch + 1) % config.run.val_every == 0 or epoch + 1 == epochs
            if env.is_main:
                if val_loader is not None and is_val_epoch:
                    row.update(evaluate(_unwrap(model), val_loader, criterion, config, dev,
                                        mean_cam, dtype))
                history.append(row)
                improved = row.get("val_mse_cm", math.inf) < best
                best = min(best, row.get("val_mse_cm", math.inf))
                save_training_state(last_path, model, optimizer, scheduler, scaler, epoch + 1,
                                    step, history, best, meta, config)
                if improved:
                    save_training_state(out_dir / "best.pt", model, optimizer, scheduler, scaler,
                                        epoch + 1, step, history, best, meta, config)
                log.write(history)
                if bar is not None and "val_mse_cm" in row:
                    bar.write(f"epoch {epoch + 1}: val {row['val_mse_cm']:.1f} cm "
                              f"(median {row['val_median_cm']:.1f}, loss {row['val_loss']:.4g})")
            if env.distributed:
                dist.barrier()
    finally:
        if bar is not None:
            bar.close()
        if log is not None:
            log.close()
    if env.is_main:
        _finish(out_dir, model, history, meta)
    return TrainResult(out_dir, epochs, history, best, _unwrap(model))


def _train_step(model, batch, criterion, optimizer, scaler, config, dev, dtype,
                channels_last) -> torch.Tensor:
    x = batch["image"].to(dev, non_blocking=True)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    y = batch["target"].to(dev, non_blocking=True)
    with _autocast(dev, dtype):
        logits = model(x)
    loss = criterion(logits, y)
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(loss).backward()
    if config.optim.grad_clip_norm:
        scaler.unscale_(optimizer)
        torch.nn.utils.clip_grad_norm_(model.parameters(), config.optim.grad_clip_norm)
    scaler.step(optimizer)
    scaler.update()
    return loss.detach()


def _finish(out_dir: Path, model, history: list[dict], meta: dict) -> None:
    """Release file of the best weights (else the last) and the curves PNG."""
    best_path = out_dir / "best.pt"
    if best_path.exists():
        weights = _read_state_dict(best_path, "checkpoint")["model"]
        release = KaliCalibNet(_unwrap(model).config)
        release.load_state_dict(weights)
    else:
        release = _unwrap(model)
    save_release(release, meta, out_dir / "model.pt")
    if history:
        plot_curves(history, out_dir / "curves.png")


def _mean_camera(meta: dict):
    if not meta.get("mean_camera"):
        return None
    from .challenge import camera_from_entry

    return camera_from_entry(meta["mean_camera"], "checkpoint mean_camera")


def _mean_across_ranks(value: torch.Tensor, env: DistEnv) -> float:
    if env.distributed:
        value = value.clone()
        dist.all_reduce(value)
        value /= env.world_size
    return float(value)


def _broadcast_object(obj):
    holder = [obj]
    dist.broadcast_object_list(holder, src=0)
    return holder[0]


def _progress_bar(enabled: bool, total: int, initial: int):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="step", desc="train", dynamic_ncols=True)


# ------------------------------------------------------------------------------ sources
def make_sources(config: TrainConfig, data_root=None, synthetic: bool = False):
    """(train, val) frame sources: the real dataset's challenge views or synthetic frames."""
    if (data_root is None) == (not synthetic):
        raise InputError("training data: pass exactly one of --data ROOT or --synthetic")
    if data_root is not None:
        from .datasets.challenge_views import ChallengeViews
        from .datasets.dsr import DeepSportDataset

        real = dict(config.data.get("real", {}))
        distortion = real.pop("distortion", "challenge")
        if real:
            raise InputError(f"config data.real: unknown keys {sorted(real)}")
        train = ChallengeViews(DeepSportDataset(data_root, "train"), distortion=distortion,
                               seed=config.seed)
        val = ChallengeViews(DeepSportDataset(data_root, "val"), distortion=distortion,
                             seed=config.seed)
        return train, val
    return _synthetic_sources(config)


SYNTHETIC_KEYS = {"train_frames": 480, "val_frames": 164, "size": None, "arena_pool": 16,
                  "poses": None, "val_poses": None}


def _synthetic_sources(config: TrainConfig):
    """Synthetic train/val frames (``data.synthetic``: train_frames, val_frames, size,
    arena_pool, poses / val_poses = a challenge-format pose JSON, or null for the built-in
    pose sampler).
    Train frames change every epoch; the val frames stay those of epoch 0, seeded apart."""
    from .synthetic import PosePool, SyntheticFrames

    opts = dict(config.data.get("synthetic") or {})
    unknown = sorted(set(opts) - set(SYNTHETIC_KEYS))
    if unknown:
        raise InputError(f"config data.synthetic: unknown keys {unknown} "
                         f"(known: {sorted(SYNTHETIC_KEYS)})")
    opts = {**SYNTHETIC_KEYS, **opts}
    size = tuple(opts["size"] or config.input_size)
    val_seed = config.seed + 1_000_003

    def pool(path, seed):
        return PosePool.from_file(path, size=size, seed=seed) if path else None

    common = dict(size=size, arena_pool=int(opts["arena_pool"]))
    train = SyntheticFrames(int(opts["train_frames"]), seed=config.seed,
                            poses=pool(opts["poses"], config.seed), **common)
    val = None
    if int(opts["val_frames"]) > 0:
        val = SyntheticFrames(int(opts["val_frames"]), seed=val_seed,
                              poses=pool(opts["val_poses"], val_seed), **common)
    return train, val


__all__ = ["train", "evaluate", "make_sources", "mean_camera_entry", "TrainResult",
           "plot_curves"]


def run_from_args(config_path, out_dir, data_root=None, synthetic: bool = False,
                  resume: bool = False, epochs: int | None = None, pretrained: str | None = None,
                  device: str | None = None, progress: bool = True) -> TrainResult:
    """What ``kalicalib train`` does: config (+ overrides) → sources → :func:`train`."""
    from .train_config import load_config

    overrides: dict = {}
    if epochs is not None:
        overrides["optim"] = {"epochs": int(epochs)}
    if pretrained is not None:
        overrides["net"] = {"pretrained": None if pretrained == "none" else pretrained}
    config = load_config(config_path, None, overrides)
    train_source, val_source = make_sources(config, data_root, synthetic)
    return train(config, out_dir, train_source, val_source, resume=resume, progress=progress,
                 device=device)
