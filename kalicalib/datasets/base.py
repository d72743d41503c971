"""The interface every frame source implements (real data, synthetic engine, mixes).

A frame source is a map-style collection of :class:`Frame`: ``len(source)`` and
``source[i]``. Sources whose views change every epoch (random training crops, synthetic
frames) take the epoch through ``set_epoch(epoch)``; the result of ``source[i]`` is a pure
function of (seed, epoch, i), so DataLoader workers and resumed runs see the same frames.
Training tensors (augmentation, normalisation, heatmap targets) are built from frames by
:mod:`kalicalib.datasets.training`, the same way whatever the source.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..camera import Camera
from ..court import FIBA, CourtSpec


@dataclass
class Frame:
    """One view: ``image`` (H, W, 3) BGR uint8, its exact ``camera`` (image_size = (W, H))
    and the ``court`` it shows (whose frame the camera is in)."""

    image: np.ndarray
    camera: Camera
    key: str
    court: CourtSpec = FIBA


@runtime_checkable
class FrameSource(Protocol):
    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Frame: ...

    def set_epoch(self, epoch: int) -> None: ...


class DerivedFrames:
    """Base of a frame source whose items are computed one by one from ``source``'s: the
    same length, and the epoch passed on (kept in ``self.epoch`` for seeding)."""

    def __init__(self, source: FrameSource):
        self.source, self.epoch = source, 0

    def __len__(self) -> int:
        return len(self.source)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)
        self.source.set_epoch(epoch)
