"""Training tensors from any :class:`~kalicalib.datasets.base.FrameSource`, and source mixes.

:class:`TrainingDataset` resizes a frame to the input size (camera updated), applies the
augmentations of :mod:`kalicalib.datasets.augment` and draws the heatmap targets of
:mod:`kalicalib.targets`. Every item is a pure function of (seed, epoch, index), so
DataLoader workers and resumed runs are deterministic; call ``set_epoch`` before each epoch
(with ``persistent_workers=False`` the workers pick the new epoch up).
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from ..camera import Camera
from ..court import PAPER_GRID, KeypointGrid
from ..errors import InputError
from ..targets import TargetConfig, frame_targets
from .augment import AugmentConfig, Augmenter, normalize_rgb
from .base import Frame, FrameSource


def resize_frame(image: np.ndarray, camera: Camera,
                 size: tuple[int, int]) -> tuple[np.ndarray, Camera]:
    """Resize an image to ``size`` (width, height) and update its camera (per-axis scale,
    ``cv2.resize``'s pixel-centre model ``u' = s (u + 0.5) − 0.5``)."""
    h, w = image.shape[:2]
    if (w, h) == tuple(size):
        return image, camera
    sx, sy = size[0] / w, size[1] / h
    A = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    shrink = sx < 1 and sy < 1
    resized = cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA if shrink
                         else cv2.INTER_LINEAR)
    return resized, camera.transformed(A, tuple(size))


class TrainingDataset(Dataset):
    """A ``torch`` Dataset of training items built from a frame source.

    Item (a dict):
        ``image``: (3, H, W) float32 RGB, ImageNet-normalised (``augment.normalize``),
        ``target``: (K + 1, H/4, W/4) float32 disk heatmaps, background last,
        ``keypoints_px``: (K, 2) float32 keypoint pixels of the input (NaN behind the camera),
        ``visible``: (K,) bool, ``disk_complete``: (K,) bool (disk not cut; see
        :func:`kalicalib.targets.draw_targets`), ``flipped``: bool,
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
                 input_size: tuple[int, int] = (960, 540),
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
        self._augmenter = Augmenter(augment, grid.court)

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
        image_rgb, camera, flipped = self._augmenter(image, camera, rng)
        out = frame_targets(camera, self.grid, self.input_size, self.targets)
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


def _channel_colours_bgr(n: int) -> np.ndarray:
    """(n, 3) uint8 distinct colours, one per keypoint channel."""
    hues = (np.arange(n) * 37 % 180).astype(np.uint8)  # 37 is coprime to 180: spread hues
    hsv = np.stack([hues, np.full(n, 220, np.uint8), np.full(n, 255, np.uint8)], axis=1)
    return cv2.cvtColor(hsv[None], cv2.COLOR_HSV2BGR)[0]


def sample_figure(sample: dict, grid: KeypointGrid = PAPER_GRID,
                  stride: int = 4) -> np.ndarray:
    """A BGR figure of one :meth:`TrainingDataset.sample`: left, the augmented input with its
    target disks blended in and the keypoint labels; right, the target label map (each cell's
    channel, background black) at heatmap resolution, enlarged ``stride`` times.

    ``docs/augmented_sample.png`` is ``kalicalib render --random 8 --seed 11 --write-instants
    --out R`` then ``kalicalib dataset sample R/instants --split all --index 1 --out ...``.
    """
    from ..overlay import draw_points

    image = cv2.cvtColor(sample["image_rgb"], cv2.COLOR_RGB2BGR)
    h, w = image.shape[:2]
    target = sample["target"]
    colours = _channel_colours_bgr(target.shape[0] - 1)
    labels_hm = np.where(target[-1] > 0.5, -1, target[:-1].argmax(axis=0))
    label_map = np.where(labels_hm[..., None] >= 0, colours[np.maximum(labels_hm, 0)], 0)
    label_map = cv2.resize(label_map.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    disks = labels_hm >= 0
    disks = cv2.resize(disks.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
    left = image.copy()
    left[disks] = (0.35 * left[disks] + 0.65 * label_map[disks]).astype(np.uint8)
    visible = sample["visible"]
    names = [f"{k}" if k < grid.n_grid else ("rimL" if k == grid.n_grid else "rimR")
             for k in range(len(visible))]
    points = np.where(visible[:, None], sample["keypoints_px"], np.nan)
    left = draw_points(left, points, (255, 255, 255), radius=1, labels=names)
    canvas = np.concatenate([left, label_map], axis=1)
    caption = (f"{sample['key']}   flipped: {'yes' if sample['flipped'] else 'no'}   "
               f"visible keypoints: {int(visible.sum())}   disk radius and label map at 1/{stride}")
    bar = np.full((28, canvas.shape[1], 3), 30, np.uint8)
    cv2.putText(bar, caption, (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (230, 230, 230), 1,
                cv2.LINE_AA)
    return np.concatenate([canvas, bar], axis=0)
