"""Tiny frame sources for the training tests: a blank court with its lines drawn, seen by
seeded broadcast-like cameras (no dependence on the synthetic engine or real data)."""

from __future__ import annotations

import numpy as np

from kalicalib.camera import Camera
from kalicalib.datasets.base import Frame
from kalicalib.synthetic.blank import render_blank_court
from kalicalib.viz.overlay import draw_court


def court_camera(rng: np.random.Generator, size: tuple[int, int]) -> Camera:
    """A camera above the near sideline looking at a random floor point, most of the court
    in view (focal ∝ width, so any ``size`` frames the same scene)."""
    centre = [rng.uniform(1300, 1500), rng.uniform(2900, 3300), rng.uniform(-1300, -1000)]
    target = [rng.uniform(1000, 1800), rng.uniform(600, 900), 0.0]
    return Camera.look_at(centre, target, focal_px=rng.uniform(1.6, 2.0) * size[0],
                          image_size=size, roll_deg=rng.uniform(-3, 3))


class BlankCourtFrames:
    """``n`` frames of ``size`` (W, H); frame i is a pure function of (seed, i)."""

    def __init__(self, n: int, size: tuple[int, int] = (128, 96), seed: int = 0,
                 thickness: int = 1):
        self.n, self.size, self.seed, self.thickness = n, tuple(size), seed, thickness
        self.epoch = 0
        self._cache: dict[int, Frame] = {}  # frames are pure functions of (seed, index)

    def __len__(self) -> int:
        return self.n

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def camera(self, index: int) -> Camera:
        return court_camera(np.random.default_rng([self.seed, index]), self.size)

    def __getitem__(self, index: int) -> Frame:
        if not 0 <= index < self.n:
            raise IndexError(index)
        if index in self._cache:
            frame = self._cache[index]
            return Frame(frame.image.copy(), frame.camera, frame.key)
        camera = self.camera(index)
        image = draw_court(render_blank_court(camera, self.size), camera,
                           thickness=self.thickness)
        self._cache[index] = Frame(image=image, camera=camera, key=f"blank-{self.seed}-{index}")
        return self[index]
