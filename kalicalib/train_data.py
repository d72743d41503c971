"""Training data: frame sources → TrainingDatasets → loaders, and the fallback camera.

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

from .errors import InputError, KalicalibError
from .train_config import TrainConfig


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
    from .datasets.training import TrainingDataset

    train = TrainingDataset(train_source, config.keypoint_grid(), config.input_size,
                            config.augment_config(), config.targets_config(), seed=config.seed)
    val = val_dataset(config, val_source) if val_source is not None else None
    return SkipBadItems(train), val


def val_dataset(config: TrainConfig, source) -> SkipBadItems:
    """Clean (no flip, no jitter) items of ``source`` at the config's input size."""
    from .datasets.augment import AugmentConfig
    from .datasets.training import TrainingDataset

    clean = AugmentConfig(flip=False, color_jitter=False,
                          normalize=config.augment_config().normalize)
    return SkipBadItems(TrainingDataset(source, config.keypoint_grid(), config.input_size, clean,
                                        config.targets_config(), seed=config.seed + 1))


def constant_camera_error_cm(config: TrainConfig, source, camera) -> float:
    """Mean official error (cm) of predicting ``camera`` for every frame of ``source``
    (the challenge baseline's constant camera, at the config's input size)."""
    from .metric import per_image_errors_cm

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
                  "poses": None, "val_poses": None, "pool_share": 1.0, "pool_flip": False,
                  "pool_rezoom": None}


def _synthetic_sources(config: TrainConfig):
    """Synthetic train/val frames from ``data.synthetic``:

    * ``train_frames`` / ``val_frames``: frames per epoch (train frames change every epoch;
      the val frames stay those of epoch 0, seeded apart);
    * ``poses`` / ``val_poses``: a challenge-format pose JSON or a list of them (their views
      pooled), or null for the built-in pose sampler;
    * ``pool_share``: with ``poses``, the share of train frames cut from the pose pool, the
      rest from the sampler (1.0 = pool only); ``pool_flip`` / ``pool_rezoom`` multiply the
      pool (:class:`~kalicalib.synthetic.PosePool`).
    """
    from .datasets.training import MixedFrames
    from .synthetic import PosePool, SyntheticFrames

    opts = dict(config.data.get("synthetic") or {})
    unknown = sorted(set(opts) - set(SYNTHETIC_KEYS))
    if unknown:
        raise InputError(f"config data.synthetic: unknown keys {unknown} "
                         f"(known: {sorted(SYNTHETIC_KEYS)})")
    opts = {**SYNTHETIC_KEYS, **opts}
    size = tuple(opts["size"] or config.input_size)
    val_seed = config.seed + 1_000_003
    share = float(opts["pool_share"])
    if not 0.0 <= share <= 1.0:
        raise InputError(f"config data.synthetic.pool_share: must lie in [0, 1], got {share}")

    def pool(paths, seed, multiply):
        if not paths:
            return None
        cameras = []
        for path in [paths] if isinstance(paths, (str, Path)) else paths:
            cameras += PosePool.from_file(path).cameras
        extra = dict(flip=bool(opts["pool_flip"]),
                     rezoom=tuple(opts["pool_rezoom"]) if opts["pool_rezoom"] else None)
        return PosePool(cameras, size=size, seed=seed, **(extra if multiply else {}))

    common = dict(size=size, arena_pool=int(opts["arena_pool"]))
    n_train = int(opts["train_frames"])
    train_pool = pool(opts["poses"], config.seed, multiply=True)
    train = SyntheticFrames(n_train, seed=config.seed, poses=train_pool, **common)
    if train_pool is not None and share < 1.0:
        sampled = SyntheticFrames(n_train, seed=config.seed + 7, poses=None, **common)
        train = MixedFrames([train, sampled], [share, 1.0 - share], length=n_train,
                            seed=config.seed)
    val = None
    if int(opts["val_frames"]) > 0:
        val = SyntheticFrames(int(opts["val_frames"]), seed=val_seed,
                              poses=pool(opts["val_poses"], val_seed, multiply=False), **common)
    return train, val


__all__ = ["SkipBadItems", "make_datasets", "val_dataset", "constant_camera_error_cm", "collate",
           "make_loader", "mean_camera_entry", "sample_training_cameras", "make_sources"]
