"""Training tensors from any :class:`~kalicalib.datasets.base.FrameSource`, and source mixes.

:class:`TrainingDataset` resizes a frame to the input size (camera updated), applies the
augmentations of :mod:`kalicalib.datasets.augment` and draws the heatmap targets of
:mod:`kalicalib.datasets.targets`. Every item is a pure function of (seed, epoch, index), so
DataLoader workers and resumed runs are deterministic; call ``set_epoch`` before each epoch
(with ``persistent_workers=False`` the workers pick the new epoch up).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from ..challenge import CHALLENGE_SIZE
from ..court import PAPER_GRID, KeypointGrid
from ..errors import InputError
from ..network.inputs import normalize_rgb
from ..views import resize_frame
from .augment import AugmentConfig, Augmenter
from .base import Frame, FrameSource
from .targets import TargetConfig, frame_targets


class TrainingDataset(Dataset):
    """A ``torch`` Dataset of training items built from a frame source.

    Item (a dict):
        ``image``: (3, H, W) float32 RGB, ImageNet-normalised (``augment.normalize``),
        ``target``: (K + 1, H/4, W/4) float32 disk heatmaps, background last,
        ``keypoints_px``: (K, 2) float32 keypoint pixels of the input (NaN behind the camera),
        ``visible``: (K,) bool, ``disk_complete``: (K,) bool (disk not cut; see
        :func:`kalicalib.datasets.targets.draw_targets`), ``flipped``: bool,
        ``P``: (3, 4) float64 camera of the augmented input, ``key``: str.

    Args:
        source: any FrameSource (real views, synthetic frames, a mix).
        grid: the keypoint grid (K = ``grid.n_keypoints``).
        input_size: (width, height) of the network input, a multiple of the stride.
        augment: which augmentations to apply.
        targets: target drawing (disk radius, stride).
        seed: base seed.
    """

    def __init__(self, source: FrameSource, grid: KeypointGrid = PAPER_GRID,
                 input_size: tuple[int, int] = CHALLENGE_SIZE,
                 augment: AugmentConfig = AugmentConfig(),
                 targets: TargetConfig = TargetConfig(), seed: int = 0):
        w, h = (int(s) for s in input_size)
        if w % targets.stride or h % targets.stride:
            raise InputError(f"input_size: {w}x{h} is not a multiple of the heatmap stride "
                             f"{targets.stride}")
        self.source = source
        self.grid = grid
        self.input_size = (w, h)
        self.augment = augment
        self.targets = targets
        self.seed = int(seed)
        self.epoch = 0
        self._augmenter = Augmenter(augment)

    def __len__(self) -> int:
        return len(self.source)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        self.source.set_epoch(epoch)

    def sample(self, index: int) -> dict:
        """The item as numpy arrays, plus ``image_rgb`` (H, W, 3) uint8 before normalising."""
        frame = self.source[index]
        rng = np.random.default_rng([self.seed, self.epoch, int(index)])
        image, camera = resize_frame(frame.image, frame.camera, self.input_size)
        image_rgb, camera, flipped = self._augmenter(image, camera, rng, frame.court)
        # one channel layout for every court: each frame's targets come from its own court
        grid = self.grid if frame.court == self.grid.court else replace(self.grid, court=frame.court)
        out = frame_targets(camera, grid, self.input_size, self.targets)
        out.update(image_rgb=image_rgb, P=camera.P, key=frame.key, flipped=flipped,
                   camera=camera)
        return out

    def __getitem__(self, index: int) -> dict:
        s = self.sample(index)
        image = normalize_rgb(s["image_rgb"], imagenet=self.augment.normalize)
        return {
            "image": torch.from_numpy(image),
            "target": torch.from_numpy(s["target"]),
            "keypoints_px": torch.from_numpy(s["keypoints_px"]),
            "visible": torch.from_numpy(s["visible"]),
            "disk_complete": torch.from_numpy(s["disk_complete"]),
            "flipped": s["flipped"],
            "P": torch.from_numpy(np.asarray(s["P"], np.float64)),
            "key": s["key"],
        }


class ConcatFrames:
    """The frames of several sources one after the other (a FrameSource)."""

    def __init__(self, sources: Sequence[FrameSource]):
        if not sources:
            raise InputError("sources: at least one frame source is needed")
        self.sources = list(sources)
        self._ends = np.cumsum([len(s) for s in self.sources])

    def __len__(self) -> int:
        return int(self._ends[-1])

    def set_epoch(self, epoch: int) -> None:
        for source in self.sources:
            source.set_epoch(epoch)

    def __getitem__(self, index: int) -> Frame:
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} frames")
        which = int(np.searchsorted(self._ends, index, side="right"))
        start = 0 if which == 0 else int(self._ends[which - 1])
        return self.sources[which][index - start]


class MixedFrames:
    """``length`` frames per epoch, each drawn from source i with probability ∝ weights[i].

    Item ``index`` of epoch ``e`` is a pure function of (seed, e, index): e.g.
    ``MixedFrames([real, synthetic], [0.5, 0.5])`` trains on half real, half synthetic
    frames whatever the sizes of the two sources.
    """

    def __init__(self, sources: Sequence[FrameSource], weights: Sequence[float],
                 length: int | None = None, seed: int = 0):
        if not sources or len(sources) != len(weights):
            raise InputError(f"sources/weights: need as many weights as sources, got "
                             f"{len(sources)} and {len(weights)}")
        w = np.asarray(weights, float)
        if np.any(w < 0) or not w.sum() > 0 or any(len(s) == 0 for s in sources):
            raise InputError(f"weights: must be >= 0 with a positive sum over non-empty "
                             f"sources, got {list(weights)}")
        self.sources = list(sources)
        self.probabilities = w / w.sum()
        self.length = int(length) if length is not None else sum(len(s) for s in sources)
        self.seed = int(seed)
        self.epoch = 0

    def __len__(self) -> int:
        return self.length

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        for source in self.sources:
            source.set_epoch(epoch)

    def locate(self, index: int) -> tuple[int, int]:
        """(source number, index in that source) of item ``index`` this epoch."""
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} frames")
        rng = np.random.default_rng([self.seed, self.epoch, int(index)])
        which = int(rng.choice(len(self.sources), p=self.probabilities))
        return which, int(rng.integers(len(self.sources[which])))

    def __getitem__(self, index: int) -> Frame:
        which, inner = self.locate(index)
        return self.sources[which][inner]
