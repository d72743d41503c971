"""The GPU run's frames: an endless per-worker stream of training items and fixed
validation sets of tuning-style frames.

Training items come from the config's synthetic engine exactly as ``kalicalib train``
builds them (:func:`kalicalib.training.make_sources`, :func:`~kalicalib.training.data.
make_datasets`: FIBA / NBA / NCAA mixed, the appearance hold-out families never drawn,
flip, colour jitter, style). Instead of epochs handed out by a sampler, every DataLoader
worker renders whole epochs of its own (worker ``w`` of ``n``: epochs ``w``, ``w + n``, …,
each a shuffled pass over ``data.synthetic.train_frames`` items), so a worker's arena cache
serves the frames of its epoch and no two workers render the same item. An item is still a
pure function of (seed, epoch, index); which worker renders which epoch depends on the
worker count.

Items travel compact (:class:`CompactItems`): the RGB image as uint8 and the one-hot target
as its class-index map, 1.5 MB instead of 18 MB at 960×540; :func:`network_batch` makes the
network input and the one-hot target on the device (the same arithmetic as
:func:`kalicalib.network.inputs.normalize_rgb`), so the workers skip a 50 ms normalisation.

The validation sets are frames of the *training* pose pool (``dsr_val_2022-04.json``;
``dsr_val.json`` is never read), flipped and re-zoomed like the tuning sets of
``benchmarks/eval_tuning_sets.py`` but at other seeds (201…, theirs are 101…, the held-out
set's 990001), half of them with the appearance hold-out families.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from kalicalib.court import court_named
from kalicalib.errors import InputError, KalicalibError
from kalicalib.network.inputs import IMAGENET_MEAN_RGB, IMAGENET_STD_RGB
from kalicalib.synthetic import AppearanceConfig
from kalicalib.synthetic.poses import PosePool
from kalicalib.synthetic.source import SyntheticFrames
from kalicalib.training import TrainConfig, make_sources
from kalicalib.training.data import SkipBadItems, make_datasets, val_dataset

REPO = Path(__file__).resolve().parents[2]
POOL_NAME = "dsr_val_2022-04.json"
# where the pose pool is looked for: the copy prepare.sh puts beside the wheels (it travels
# to the device machine), then the project's shared data beside the repository
POOL_PLACES = (REPO / "benchmarks" / "gpu" / "carry" / "poses" / POOL_NAME,
               REPO.parent / "shared" / "data" / "poses" / POOL_NAME)

# name: (court, re-zoom range, appearance families, seed)
VAL_SETS = {
    "fiba pool 0.8–1.25, hold-out looks": ("fiba", (0.8, 1.25), "holdout", 201),
    "fiba pool 1.4–2.2, hold-out looks": ("fiba", (1.4, 2.2), "holdout", 202),
    "fiba pool 0.8–1.25, training looks": ("fiba", (0.8, 1.25), "train", 203),
    "fiba pool 1.4–2.2, training looks": ("fiba", (1.4, 2.2), "train", 204),
    "nba pool 0.8–1.25, hold-out looks": ("nba", (0.8, 1.25), "holdout", 211),
    "ncaa pool 0.8–1.25, hold-out looks": ("ncaa", (0.8, 1.25), "holdout", 221),
}


def find_pool(path: str | None = None) -> Path:
    """The training pose pool: ``path`` when given, else the first of :data:`POOL_PLACES`."""
    if path is not None:
        if not Path(path).is_file():
            raise InputError(f"--poses: {str(path)!r} not found")
        return Path(path)
    for place in POOL_PLACES:
        if place.is_file():
            return place
    raise InputError(f"pose pool {POOL_NAME!r} not found in {[str(p) for p in POOL_PLACES]} "
                     "(run benchmarks/gpu/prepare.sh, or pass --poses)")


class CompactItems:
    """A :class:`~kalicalib.datasets.training.TrainingDataset`'s items, compact.

    Item: ``image_rgb`` (H, W, 3) uint8 (augmented, before normalising), ``labels``
    (H/4, W/4) uint8 — the channel of the one-hot target at each cell (background last) —,
    ``P`` (3, 4) float64 camera of the augmented input and ``key``.
    """

    def __init__(self, dataset):
        if dataset.grid.n_channels > 256:
            raise InputError(f"grid: {dataset.grid.n_channels} channels do not fit uint8 labels")
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def set_epoch(self, epoch: int) -> None:
        self.dataset.set_epoch(epoch)

    def __getitem__(self, index: int) -> dict:
        s = self.dataset.sample(index)
        return {"image_rgb": torch.from_numpy(np.ascontiguousarray(s["image_rgb"])),
                "labels": torch.from_numpy(s["target"].argmax(axis=0).astype(np.uint8)),
                "P": torch.from_numpy(np.asarray(s["P"], np.float64)), "key": s["key"]}


def compact(dataset: SkipBadItems) -> SkipBadItems:
    """``make_datasets``' SkipBadItems(TrainingDataset) with :class:`CompactItems` inside."""
    return SkipBadItems(CompactItems(dataset.dataset), dataset.max_tries)


def network_batch(batch: dict, n_channels: int, device, imagenet: bool = True,
                  channels_last: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """A compact batch → (network input (B, 3, H, W) float32, one-hot target (B, C, H/4,
    W/4) float32) on ``device``."""
    rgb = batch["image_rgb"].to(device, non_blocking=True)
    x = rgb.permute(0, 3, 1, 2).float() / 255.0  # NHWC memory: channels-last already
    if imagenet:
        mean = torch.tensor(IMAGENET_MEAN_RGB, device=device).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD_RGB, device=device).view(1, 3, 1, 1)
        x = (x - mean) / std
    x = x.contiguous(memory_format=torch.channels_last if channels_last
                     else torch.contiguous_format)
    labels = batch["labels"].to(device, non_blocking=True).long()
    target = torch.nn.functional.one_hot(labels, n_channels).permute(0, 3, 1, 2).float()
    return x, target


class WorkerEpochs(IterableDataset):
    """Endless training items; each DataLoader worker renders whole epochs of its own.

    Args:
        dataset: a training dataset with ``set_epoch`` and ``__getitem__`` (e.g. the
            :class:`~kalicalib.training.data.SkipBadItems` of ``make_datasets``).
        seed: the seed of each epoch's item order.
    Yields the dataset's items (dicts of tensors, see :class:`~kalicalib.datasets.training.
    TrainingDataset`); an item that fails with a KalicalibError is reported and skipped.
    """

    def __init__(self, dataset, seed: int):
        self.dataset, self.seed = dataset, int(seed)

    def __iter__(self):
        info = get_worker_info()
        worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
        epoch = worker
        while True:
            self.dataset.set_epoch(epoch)
            order = np.random.default_rng([self.seed, epoch]).permutation(len(self.dataset))
            for index in order:
                try:
                    yield self.dataset[int(index)]
                except KalicalibError as exc:  # SkipBadItems already tried the next items
                    print(f"train_960: epoch {epoch} item {index} skipped: {exc}",
                          file=sys.stderr)
            epoch += workers


def training_stream(config: TrainConfig) -> WorkerEpochs:
    """The config's synthetic training items as a :class:`WorkerEpochs` stream."""
    train_source, _ = make_sources(replace_val_frames(config, 0), synthetic=True)
    train, _ = make_datasets(config, train_source)
    return WorkerEpochs(compact(train), config.seed)


def replace_val_frames(config: TrainConfig, n: int) -> TrainConfig:
    """``config`` with ``data.synthetic.val_frames = n`` (the stream needs no val source)."""
    synthetic = replace(config.data.synthetic, val_frames=n)
    return replace(config, data=replace(config.data, synthetic=synthetic))


def validation_sets(config: TrainConfig, pool: Path, frames_per_set: int,
                    names=tuple(VAL_SETS)) -> dict:
    """Set name → clean validation items (:class:`CompactItems`) of ``frames_per_set``
    frames at the input size."""
    out = {}
    for name in names:
        court_name, rezoom, families, seed = VAL_SETS[name]
        court = court_named(court_name)
        poses = PosePool.from_file(pool, size=config.input_size, seed=seed, flip=True,
                                   rezoom=rezoom, court=court)
        source = SyntheticFrames(frames_per_set, seed=seed, size=config.input_size, poses=poses,
                                 appearance=AppearanceConfig(families=families), court=court)
        out[name] = compact(val_dataset(config, source))
    return out


def collate(items: list[dict]) -> dict:
    """A batch of compact items: ``image_rgb`` (B, H, W, 3) uint8, ``labels`` (B, H/4, W/4)
    uint8, ``P`` (B, 3, 4) and ``key`` (a list)."""
    out = {k: torch.stack([it[k] for it in items]) for k in ("image_rgb", "labels", "P")}
    out["key"] = [it["key"] for it in items]
    return out


def worker_init(_worker_id: int) -> None:
    """One thread per worker for OpenCV and torch: the workers are the parallelism."""
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
