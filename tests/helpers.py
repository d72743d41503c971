"""Helpers shared by the tests: a tiny Kaggle-layout dataset, blank-court frame sources and
hypothesis strategies for broadcast cameras. No test lives here.

- ``write_kaggle_fixture(root)`` writes three arenas (folds A, B, C: one instant each, two
  distorted cameras, offsets 0 and 40) with 490×410 images and returns the cameras it wrote,
  keyed by view key, so readers can be checked against them.
- ``BlankCourtFrames``: a frame source of a blank court with its lines drawn, seen by seeded
  broadcast-like cameras (no dependence on the synthetic engine or real data).
- ``ListFrames``: an in-memory frame source that records the epochs it is given.
- ``broadcast_cameras``: cameras in the ranges of the 344 public calibrations (centre x
  1300–1500, y 2400–4200, z −1600…−600 cm; roll ±7°; principal point anywhere they put it).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

from kalicalib.camera import Camera
from kalicalib.datasets.base import Frame
from kalicalib.files import write_image
from kalicalib.synthetic.blank import render_blank_court
from kalicalib.viz.overlay import draw_court

SIZE = (960, 540)
FIXTURE_SIZE = (490, 410)
FIXTURE_ARENAS = {"KS-FR-CAEN": 24330, "KS-FR-NANTES": 24101, "KS-FR-LEMANS": 23958}
OFFSETS = (0, 40)
KC = np.array([-0.09, 0.015, 0.0004, -0.0003, 0.0])


def fixture_camera(arena_number: int, camera_index: int) -> Camera:
    """A distorted main camera over the near sideline looking at the left or right half."""
    target_x = 800.0 if camera_index == 0 else 2000.0
    camera = Camera.look_at([1400 + 20 * arena_number, 3100, -1000 - 50 * arena_number],
                            [target_x, 700, 0], focal_px=430.0 + 10 * camera_index,
                            image_size=FIXTURE_SIZE, roll_deg=1.0 - camera_index)
    return Camera(camera.K, camera.R, camera.T, KC, FIXTURE_SIZE)


def calibration_json(camera: Camera) -> dict:
    w, h = camera.image_size
    return {"calibration": {
        "KK": camera.K.ravel().tolist(), "R": camera.R.ravel().tolist(),
        "T": camera.T.tolist(), "kc": camera.kc.tolist(), "poscam": camera.C.tolist(),
        "img_width": w, "img_height": h}}


def write_kaggle_fixture(root: Path) -> dict[str, Camera]:
    """Write the fixture under ``root``; returns {view key: camera written}."""
    root = Path(root)
    instants, cameras = [], {}
    for number, (arena, game_id) in enumerate(FIXTURE_ARENAS.items()):
        timestamp = 1513714964263 + 1000 * number
        instants.append({"arena_label": arena, "num_cameras": 2, "game_id": game_id,
                         "league_id": 1, "rule_type": "FIBA", "sport": "basketball",
                         "timestamp": timestamp, "offsets": list(OFFSETS), "format": "png",
                         "annotations": []})
        folder = root / arena / str(game_id)
        folder.mkdir(parents=True, exist_ok=True)
        for c in range(2):
            camera = fixture_camera(number, c)
            (folder / f"camcourt{c + 1}_{timestamp}.json").write_text(
                json.dumps(calibration_json(camera)))
            image = draw_court(render_blank_court(camera, FIXTURE_SIZE), camera)
            for offset in OFFSETS:
                write_image(folder / f"camcourt{c + 1}_{timestamp}_{offset}.png", image)
            cameras[f"{arena}/{game_id}/camcourt{c + 1}_{timestamp}"] = camera
    (root / "basketball-instants-dataset.json").write_text(json.dumps(instants))
    return cameras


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


@st.composite
def broadcast_cameras(draw, centred=True, distortion=False):
    centre = [draw(st.floats(1300, 1500)), draw(st.floats(2400, 4200)), draw(st.floats(-1600, -600))]
    target = [draw(st.floats(200, 2600)), draw(st.floats(300, 1200)), 0.0]
    focal = draw(st.floats(800, 4000))
    roll = draw(st.floats(-7, 7))
    pp = None if centred else (draw(st.floats(-900, 1300)), draw(st.floats(-250, 630)))
    cam = Camera.look_at(centre, target, focal, SIZE, roll_deg=roll, principal_point=pp)
    if distortion:
        k1 = draw(st.floats(-0.12, -0.0))
        cam = Camera(K=cam.K, R=cam.R, T=cam.T, kc=[k1, 0, 0, 0, 0], image_size=SIZE)
    return cam


TINY_INPUT_SIZE = [128, 64]


def write_tiny_release(path: Path) -> Path:
    """A real KaliCalibNet, tiny and untrained (seed 0), saved as a release file."""
    import torch

    from kalicalib.network.model import KaliCalibNet, NetConfig
    from kalicalib.network.weights import save_release

    torch.manual_seed(0)
    model = KaliCalibNet(NetConfig(width=8, nonlocal_stages=(4,)))
    meta = {"net": model.config.as_dict(), "grid": {}, "input_size": TINY_INPUT_SIZE}
    save_release(model, meta, path, fp16=False)
    return path


def write_pickle_bomb(path: Path, marker: Path) -> Path:
    """A torch file whose unpickling would run code (create ``marker``): a planted file."""
    import torch

    class Bomb:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    torch.save({"model": Bomb(), "format": "kalicalib-release-1"}, path)
    return path


def tiny_raw(**over) -> dict:
    """A training config mapping small enough to train in seconds on CPU, with ``over``
    merged in."""
    from kalicalib.training.config import deep_merge

    raw = {"seed": 3, "input_size": [64, 48], "net": {"width": 8},
           "targets": {"radius_hm": 1.0}, "augment": {"color_jitter": False},
           "optim": {"batch_size": 2, "epochs": 2, "lr": 1e-3},
           "run": {"val_every": 1, "num_workers": 0, "mean_camera_samples": 4,
                   "tensorboard": False}}
    return deep_merge(raw, over)


def tiny_sources(n_train=4, n_val=2, size=(64, 48)):
    """(train, val) blank-court frame sources for :func:`tiny_raw` runs."""
    return BlankCourtFrames(n_train, size, seed=1), BlankCourtFrames(n_val, size, seed=2)


class ListFrames:
    """A tiny in-memory FrameSource that records the epochs it is given."""

    def __init__(self, frames, split="train"):
        self.frames, self.split, self.epochs = frames, split, []

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]

    def set_epoch(self, epoch):
        self.epochs.append(epoch)
