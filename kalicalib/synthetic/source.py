"""Synthetic frames as a :class:`~kalicalib.datasets.base.FrameSource` and a torch Dataset.

``SyntheticFrames(n, seed)[i]`` is a pure function of (seed, epoch, i), so DataLoader
workers (each with its own copy and arena cache) and resumed runs see the same frames.
torch is optional: without it the class is a plain frame source.
"""

from __future__ import annotations

from ..challenge import CHALLENGE_SIZE
from ..court import FIBA, CourtSpec
from ..datasets.base import Frame
from ..errors import InputError
from .appearance import AppearanceConfig
from .poses import PosePool, PoseSampler
from .render import SyntheticRenderer

try:  # torch is an optional dependency; the engine itself never needs it
    from torch.utils.data import Dataset as _Base
except ImportError:  # pragma: no cover - exercised only without torch
    _Base = object


class SyntheticFrames(_Base):
    """``n`` synthetic frames per epoch at ``size`` (width, height).

    Args:
        n: frames per epoch.
        seed: the seed of every random choice.
        size: output (width, height) in px.
        poses: None (the built-in pose sampler) or a :class:`PosePool` of real cameras.
        appearance: which appearance groups are on.
        arena_pool: arenas per epoch that the frames draw from (cached per worker).
    """

    def __init__(self, n: int, seed: int = 0, size: tuple[int, int] = CHALLENGE_SIZE,
                 poses: PosePool | PoseSampler | None = None,
                 appearance: AppearanceConfig = AppearanceConfig(), arena_pool: int = 16,
                 court: CourtSpec = FIBA):
        if int(n) < 1:
            raise InputError(f"n: need at least one frame, got {n}")
        self.n, self.epoch = int(n), 0
        self.renderer = SyntheticRenderer(seed, size, poses, appearance,
                                          arena_pool=arena_pool, cache_size=arena_pool,
                                          court=court)

    def __len__(self) -> int:
        return self.n

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __getitem__(self, index: int) -> Frame:
        if not -self.n <= int(index) < self.n:
            raise IndexError(f"frame {index} out of range for {self.n} frames")
        index = int(index) % self.n
        result = self.renderer.frame(index, self.epoch)
        return Frame(result.image, result.camera,
                     key=f"synthetic/{self.renderer.seed}/{self.epoch}/{index}",
                     court=self.renderer.court)
