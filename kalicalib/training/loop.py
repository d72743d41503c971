"""Training: the paper's recipe with exact resume, DDP, AMP and validation on the metric.

``train(config, out_dir, train_source, val_source)`` writes into ``out_dir``:

- ``last.pt`` — after every epoch, atomically: weights, optimizer, scheduler, AMP scaler,
  RNG states, metric history. ``resume=True`` continues from it exactly: items are pure
  functions of (seed, epoch, index) and the sampler's order of (seed, epoch), so a killed
  and resumed run ends with the weights of an uninterrupted one.
- ``best.pt`` — the epoch with the lowest validation error (official metric, cm).
- ``model.pt`` — a weights-only fp16 release of the best (else last) weights.
- ``metrics.csv`` (and TensorBoard events when installed), ``curves.png`` at the end,
  ``pretrained_keys.json`` (loaded / missing encoder keys) when an encoder was loaded.

Distributed: launched by ``torchrun --nproc_per_node N`` (``RANK``/``WORLD_SIZE`` set), each
process trains on its shard of every epoch with batch ``optim.batch_size`` (NCCL on CUDA,
gloo on CPU); rank 0 validates and writes. AMP and channels_last are used on CUDA only.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DistributedSampler, Subset

from ..challenge import camera_from_entry, camera_to_entry
from ..errors import InputError
from ..files import quoted, remove_stale_temporaries, write_json
from ..network.loss import KaliCalibLoss
from ..network.model import KaliCalibNet
from ..network.weights import (build_model, load_init, read_state_dict, save_checkpoint,
                               save_release)
from ..registration import average_camera
from ..viz.plots import plot_curves
from .config import TrainConfig
from .data import make_datasets, make_loader, sample_training_cameras
from .env import (DistEnv, amp_dtype, autocast, broadcast_object, mean_across_ranks,
                  pick_device, rng_state, seed_everything, set_rng_state, setup_distributed)
from .log import MetricsLog, progress_bar
from .validate import evaluate


# ------------------------------------------------------------------------------ run state
@dataclass
class TrainResult:
    out_dir: Path
    epochs_done: int
    history: list[dict] = field(default_factory=list)
    best_val_mse_cm: float = math.inf
    model: KaliCalibNet | None = None


@dataclass
class _Run:
    """Everything a checkpoint holds, plus how steps execute."""

    config: TrainConfig
    out_dir: Path
    device: torch.device
    env: DistEnv
    model: torch.nn.Module
    criterion: KaliCalibLoss
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    scaler: torch.amp.GradScaler
    meta: dict
    dtype: torch.dtype | None = None
    channels_last: bool = False
    epoch: int = 0  # epochs completed
    step: int = 0
    history: list[dict] = field(default_factory=list)
    best: float = math.inf
    best_epoch: int | None = None  # the epoch best.pt must hold

    @property
    def net(self) -> KaliCalibNet:
        return getattr(self.model, "module", self.model)

    @property
    def last_path(self) -> Path:
        return self.out_dir / "last.pt"

    @property
    def best_path(self) -> Path:
        return self.out_dir / "best.pt"

    def save(self, path: Path) -> None:
        save_checkpoint(path, self.net, self.meta, optimizer=self.optimizer.state_dict(),
                        scheduler=self.scheduler.state_dict(), scaler=self.scaler.state_dict(),
                        epoch=self.epoch, step=self.step, history=self.history, best=self.best,
                        best_epoch=self.best_epoch, rng=rng_state(), config=self.config.raw)

    def restore(self, path: Path) -> None:
        state = read_state_dict(path, "checkpoint")
        saved = state.get("config") or {}
        for key in ("net", "grid", "input_size", "seed"):
            if saved.get(key) != self.config.raw.get(key):
                raise InputError(f"{quoted(path)}: the run was started with another {key!r} "
                                 f"({saved.get(key)} vs {self.config.raw.get(key)}); resume "
                                 "with its config")
        self.net.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.scaler.load_state_dict(state["scaler"])
        self.epoch, self.step = state["epoch"], state["step"]
        self.history, self.best, self.meta = state["history"], state["best"], state["meta"]
        self.best_epoch = state.get("best_epoch")
        set_rng_state(state["rng"])
        self._repair_best()

    def _repair_best(self) -> None:
        """A kill between writing last.pt and best.pt leaves best.pt older than the best
        last.pt records; that best is last.pt's own epoch, so its weights are at hand."""
        if self.best_epoch is None or self.best_epoch != self.epoch:
            return
        held = (read_state_dict(self.best_path, "checkpoint").get("epoch")
                if self.best_path.exists() else None)
        if held != self.best_epoch:
            print(f"kalicalib train: {self.best_path} was from epoch {held}, the best is epoch "
                  f"{self.best_epoch}: rewritten from last.pt", file=sys.stderr)
            self.save(self.best_path)


def _build_run(config: TrainConfig, out_dir: Path, dev: torch.device, env: DistEnv,
               resuming: bool) -> _Run:
    seed_everything(config.seed, config.run.deterministic)
    net_config, grid = config.net, config.grid
    if net_config.n_channels != grid.n_channels:
        raise InputError(f"config net.n_channels: {net_config.n_channels}, but the grid has "
                         f"{grid.n_channels} channels (keypoints + background)")
    if resuming or config.init:  # the weights come from a file: no ImageNet download
        net_config = dataclasses.replace(net_config, pretrained=None)
    model, report = build_model(net_config)
    if env.is_main and net_config.pretrained:
        _report_pretrained(out_dir, str(net_config.pretrained), report)
    if config.init and not resuming:
        load_init(model, config.init, grid)
    dtype = amp_dtype(config.run.amp, dev)
    channels_last = config.run.channels_last and dev.type == "cuda"
    model = model.to(dev, memory_format=torch.channels_last if channels_last else
                     torch.contiguous_format)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.optim.lr,
                                  weight_decay=config.optim.weight_decay)
    return _Run(
        config=config, out_dir=out_dir, device=dev, env=env, model=model,
        criterion=KaliCalibLoss(grid.n_channels, config.loss.keypoint_weight,
                                config.loss.background_weight).to(dev),
        optimizer=optimizer,
        scheduler=torch.optim.lr_scheduler.MultiStepLR(
            optimizer, milestones=[config.optim.lr_drop_epoch], gamma=config.optim.lr_drop_factor),
        scaler=torch.amp.GradScaler(dev.type, enabled=dtype == torch.float16),
        meta=config.meta(), dtype=dtype, channels_last=channels_last)


def _report_pretrained(out_dir: Path, source: str, report: dict) -> None:
    print(f"pretrained encoder {source}: {len(report['loaded'])} keys loaded, "
          f"{len(report['missing'])} missing {report['missing'][:6]}", file=sys.stderr)
    write_json(out_dir / "pretrained_keys.json", {"source": source, **report})


# ------------------------------------------------------------------------------ the loop
def train(config: TrainConfig, out_dir, train_source, val_source=None, resume: bool = False,
          progress: bool = True, device: str | None = None,
          step_callback: Callable[[int], None] | None = None) -> TrainResult:
    """Train a KaliCalibNet; see the module docstring for what is written.

    Args:
        train_source, val_source: :class:`~kalicalib.datasets.base.FrameSource` objects.
        resume: continue from ``out_dir/last.pt`` (a fresh start when there is none).
        step_callback: called with the global step after every optimizer step (tests use it
            to kill a run at a known step).
    Returns:
        a :class:`TrainResult` (on every rank; only rank 0 writes files).
    """
    out_dir = Path(out_dir)
    dev = pick_device(device)
    env = setup_distributed(dev)
    try:
        return _train(config, out_dir, train_source, val_source, resume, progress, dev, env,
                      step_callback)
    finally:
        if env.initialized_here:
            gc.collect()  # the DDP reducer goes before its process group, not at exit
            dist.destroy_process_group()


def _train(config, out_dir, train_source, val_source, resume, progress, dev, env,
           step_callback) -> TrainResult:
    if config.run.threads:
        torch.set_num_threads(config.run.threads)
    if (out_dir / "last.pt").exists() and not resume:
        raise InputError(f"{quoted(out_dir)}: already holds a run (last.pt); pass --resume to "
                         "continue it or choose another --out")
    resuming = resume and (out_dir / "last.pt").exists()
    if resume and not resuming:
        print(f"kalicalib train: --resume: {out_dir} holds no last.pt; starting a new run",
              file=sys.stderr)
    if resuming:
        remove_stale_temporaries(out_dir)  # of writes a kill interrupted
    run = _build_run(config, out_dir, dev, env, resuming)
    train_set, val_set = make_datasets(config, train_source, val_source)
    if len(train_set) < config.optim.batch_size * env.world_size:
        raise InputError(f"training data: {len(train_set)} frames, fewer than one batch of "
                         f"{config.optim.batch_size} per process × {env.world_size}")
    if resuming:
        run.restore(run.last_path)
    elif env.is_main and config.run.mean_camera_samples > 0:
        cameras = sample_training_cameras(train_source, config.input_size,
                                          config.run.mean_camera_samples)
        run.meta["mean_camera"] = camera_to_entry(average_camera(cameras, config.input_size))
    if env.distributed:
        run.meta = broadcast_object(run.meta)
        run.model = DistributedDataParallel(run.model, device_ids=[dev.index]
                                            if dev.type == "cuda" else None)
    sampler = DistributedSampler(train_set, num_replicas=env.world_size, rank=env.rank,
                                 shuffle=True, seed=config.seed, drop_last=True)
    pin = dev.type == "cuda"
    loader = make_loader(train_set, config.optim.batch_size, sampler, config.run.num_workers,
                         True, pin)
    val_loader = _val_loader(config, val_set, pin) if env.is_main else None
    log = MetricsLog(out_dir, config.run.tensorboard) if env.is_main else None
    epochs = config.optim.epochs
    bar = progress_bar(progress and env.is_main, epochs * len(loader), run.epoch * len(loader))
    try:
        for epoch in range(run.epoch, epochs):
            train_set.set_epoch(epoch)
            sampler.set_epoch(epoch)
            row = _train_epoch(run, loader, bar, step_callback)
            if env.is_main:
                _end_epoch(run, row, val_loader, log, bar)
            if env.distributed:
                dist.barrier()
    finally:
        if bar is not None:
            bar.close()
        if log is not None:
            log.close()
    if env.is_main:
        _finish(run)
    if env.distributed:  # no rank tears the group down while rank 0 still writes
        dist.barrier()
    return TrainResult(out_dir, epochs, run.history, run.best, run.net)


def _val_loader(config: TrainConfig, val_set, pin: bool):
    if val_set is None:
        return None
    if config.run.val_max_items:
        val_set = Subset(val_set, range(min(len(val_set), config.run.val_max_items)))
    return make_loader(val_set, config.optim.batch_size, None, config.run.num_workers, False, pin)


def _train_epoch(run: _Run, loader, bar, step_callback) -> dict:
    """One pass over this rank's shard; returns the epoch's CSV row (before validation)."""
    imgs_per_step = run.config.optim.batch_size * run.env.world_size
    run.model.train()
    t0, loss_sum, n_steps = time.perf_counter(), torch.zeros((), device=run.device), 0
    lr = run.optimizer.param_groups[0]["lr"]
    for batch in loader:
        loss = _train_step(run, batch)
        loss_sum += loss
        n_steps += 1
        run.step += 1
        if bar is not None:
            rate = n_steps * imgs_per_step / max(time.perf_counter() - t0, 1e-9)
            bar.set_postfix(epoch=run.epoch + 1, loss=f"{float(loss):.4g}", lr=f"{lr:.1e}",
                            img_s=f"{rate:.1f}", refresh=False)
            bar.update(1)
        if step_callback is not None:
            step_callback(run.step)
    epoch_loss = mean_across_ranks(loss_sum / max(n_steps, 1), run.env)
    run.scheduler.step()
    run.epoch += 1
    elapsed = time.perf_counter() - t0
    return {"epoch": run.epoch, "step": run.step, "lr": lr, "train_loss": epoch_loss,
            "img_per_s": n_steps * imgs_per_step / max(elapsed, 1e-9), "epoch_s": elapsed}


def _train_step(run: _Run, batch: dict) -> torch.Tensor:
    x = batch["image"].to(run.device, non_blocking=True)
    if run.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    y = batch["target"].to(run.device, non_blocking=True)
    with autocast(run.device, run.dtype):
        logits = run.model(x)
    loss = run.criterion(logits, y)
    run.optimizer.zero_grad(set_to_none=True)
    run.scaler.scale(loss).backward()
    if run.config.optim.grad_clip_norm:
        run.scaler.unscale_(run.optimizer)
        torch.nn.utils.clip_grad_norm_(run.model.parameters(), run.config.optim.grad_clip_norm)
    run.scaler.step(run.optimizer)
    run.scaler.update()
    return loss.detach()


def _end_epoch(run: _Run, row: dict, val_loader, log: MetricsLog, bar) -> None:
    """Rank 0: validate when due, checkpoint (last, and best when improved), log."""
    cfg = run.config
    if val_loader is not None and (run.epoch % cfg.run.val_every == 0
                                   or run.epoch == cfg.optim.epochs):
        row.update(evaluate(run.net, val_loader, run.criterion, cfg.grid, cfg.input_size,
                            run.device, _mean_camera(run.meta), run.dtype))
    run.history.append(row)
    improved = row.get("val_mse_cm", math.inf) < run.best
    if improved:
        run.best, run.best_epoch = row["val_mse_cm"], run.epoch
    run.save(run.last_path)  # the resume point first: it says which epoch best.pt holds
    if improved:
        run.save(run.best_path)
    log.write(run.history)
    if bar is not None and "val_mse_cm" in row:
        bar.write(f"epoch {run.epoch}: val {row['val_mse_cm']:.1f} cm (median "
                  f"{row['val_median_cm']:.1f}, fallback {100 * row['val_fallback']:.0f} %, "
                  f"loss {row['val_loss']:.4g})")


def _finish(run: _Run) -> None:
    """Release file of the best weights (else the last) and the curves PNG."""
    best_path = run.best_path
    release = run.net
    if best_path.exists():
        release = KaliCalibNet(run.net.config)
        release.load_state_dict(read_state_dict(best_path, "checkpoint")["model"])
    save_release(release, run.meta, run.out_dir / "model.pt")
    if run.history:
        plot_curves(run.history, run.out_dir / "curves.png")


def _mean_camera(meta: dict):
    if not meta.get("mean_camera"):
        return None
    return camera_from_entry(meta["mean_camera"], "checkpoint mean_camera")


__all__ = ["train", "TrainResult"]
