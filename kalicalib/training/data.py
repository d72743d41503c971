"""Training data: frame sources → TrainingDatasets → loaders, and the training cameras.

``make_sources`` picks the frames (the real dataset's challenge views, or the synthetic
engine); ``make_datasets`` wraps them into :class:`~kalicalib.datasets.training.TrainingDataset`
(validation frames without augmentation); a failing item is reported and skipped.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ..camera import Camera
from ..court import court_named
from ..datasets.augment import AugmentConfig
from ..datasets.challenge_views import ChallengeViews
from ..datasets.dsr import DeepSportDataset
from ..datasets.training import MixedFrames, TrainingDataset
from ..errors import InputError, KalicalibError
from ..metric import per_image_errors_cm
from ..synthetic import AppearanceConfig, PoseConfig, PosePool
from ..synthetic.source import SyntheticFrames
from ..views import resize_frame
from .config import TrainConfig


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
    train = TrainingDataset(train_source, config.grid, config.input_size, config.augment,
                            config.targets, seed=config.seed)
    val = val_dataset(config, val_source) if val_source is not None else None
    return SkipBadItems(train), val


def val_dataset(config: TrainConfig, source) -> SkipBadItems:
    """Clean (no flip, no jitter) items of ``source`` at the config's input size."""
    clean = AugmentConfig(flip=False, color_jitter=False, normalize=config.augment.normalize)
    return SkipBadItems(TrainingDataset(source, config.grid, config.input_size, clean,
                                        config.targets, seed=config.seed + 1))


def constant_camera_error_cm(config: TrainConfig, source, camera) -> float:
    """Mean official error (cm) of predicting ``camera`` for every frame of ``source``
    (the challenge baseline's constant camera, at the config's input size)."""
    items = val_dataset(config, source)
    gt = np.stack([items[i]["P"].numpy() for i in range(len(items))])
    return float(per_image_errors_cm(np.repeat(camera.P[None], len(gt), axis=0), gt,
                                     *config.input_size).mean())


def collate(items: list[dict]) -> dict:
    keep = ("image", "target", "P")
    out = {k: torch.stack([it[k] for it in items]) for k in keep}
    out["key"] = [it["key"] for it in items]
    return out


def make_loader(dataset, batch_size: int, sampler, num_workers: int, drop_last: bool,
            pin: bool) -> DataLoader:
    return DataLoader(dataset, batch_size=batch_size, sampler=sampler, num_workers=num_workers,
                      collate_fn=collate, drop_last=drop_last, pin_memory=pin,
                      persistent_workers=False)


def sample_training_cameras(source, input_size: tuple[int, int], n: int) -> list[Camera]:
    """Cameras of up to ``n`` training frames (epoch 0, evenly spaced), at the input size."""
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


def make_sources(config: TrainConfig, data_root=None, synthetic: bool = False):
    """(train, val) frame sources: the real dataset's challenge views or synthetic frames."""
    if (data_root is None) == (not synthetic):
        raise InputError("training data: pass exactly one of --data ROOT or --synthetic")
    if data_root is not None:
        distortion = config.data.real.distortion
        train = ChallengeViews(DeepSportDataset(data_root, "train"), distortion=distortion,
                               seed=config.seed)
        val = ChallengeViews(DeepSportDataset(data_root, "val"), distortion=distortion,
                             seed=config.seed)
        return train, val
    return _synthetic_sources(config)


def _synthetic_sources(config: TrainConfig):
    """Synthetic train/val frames from ``data.synthetic`` (:class:`~.config.SyntheticData`)."""
    opts = config.data.synthetic
    courts = [(court_named(name), share) for name, share in opts.courts.items() if share > 0]
    val_seed = config.seed + 1_000_003
    trains, vals = [], []
    for k, (court, _) in enumerate(courts):
        seed_shift = 0 if court.name == "fiba" else 10_007 * (k + 1)  # FIBA keeps its frames
        train, val = _court_sources(config, court, config.seed + seed_shift,
                                    val_seed + seed_shift)
        trains.append(train)
        vals.append(val)
    if len(courts) == 1:
        return trains[0], vals[0]
    shares = [share for _, share in courts]
    train = MixedFrames(trains, shares, length=int(opts.train_frames), seed=config.seed)
    val = None
    if vals[0] is not None:
        val = MixedFrames(vals, shares, length=int(opts.val_frames), seed=val_seed)
    return train, val


def _court_sources(config: TrainConfig, court, seed: int, val_seed: int):
    """One court's (train, val) synthetic frames: sampler and pose-pool views mixed."""
    opts = config.data.synthetic
    size = opts.size or config.input_size

    def pool(paths, seed, multiply):
        if not paths:
            return None
        cameras = []
        for path in [paths] if isinstance(paths, (str, Path)) else paths:
            cameras += PosePool.from_file(path).cameras
        extra = dict(flip=opts.pool_flip, rezoom=opts.pool_rezoom) if multiply else {}
        return PosePool(cameras, size=size, seed=seed, court=court, config=lens, **extra)

    appearance = AppearanceConfig(families=opts.appearance)
    # the pool's real cameras get the sampler's lens distortion too (real broadcast lenses)
    lens = PoseConfig(lens_probability=appearance.lens_distortion_probability * opts.pool_lens,
                      k1_range=appearance.k1_range)
    common = dict(size=size, arena_pool=int(opts.arena_pool), court=court, appearance=appearance)
    n_train = int(opts.train_frames)
    train_pool = pool(opts.poses, seed, multiply=True)
    train = SyntheticFrames(n_train, seed=seed, poses=train_pool, **common)
    if train_pool is not None and opts.pool_share < 1.0:
        sampled = SyntheticFrames(n_train, seed=seed + 7, poses=None, **common)
        train = MixedFrames([train, sampled], [opts.pool_share, 1.0 - opts.pool_share],
                            length=n_train, seed=seed)
    val = None
    if int(opts.val_frames) > 0:
        val = SyntheticFrames(int(opts.val_frames), seed=val_seed,
                              poses=pool(opts.val_poses, val_seed, multiply=False), **common)
    return train, val


__all__ = ["SkipBadItems", "make_datasets", "val_dataset", "constant_camera_error_cm", "collate",
           "make_loader", "sample_training_cameras", "make_sources"]
