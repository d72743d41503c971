"""A dictionary of plausible broadcast cameras, for the global search of the likelihood.

Entries are views drawn by the synthetic pose sampler (:class:`~kalicalib.synthetic.poses.PoseSampler`:
the real rigs' ranges of centre, pan, tilt and roll, both cameras of a pair, i.e. both ends)
cut as challenge-style crops over a wider zoom range than the challenge's (``DICTIONARY_POSES``:
30–260 px/m, floor points nearer both sidelines), each also mirrored (the other side of the
court's centre line). It needs no data set: it is a pure function of (seed, size).

It ships as package data (``assets/camera_dictionary.npz``, 0.9 MB: per entry the FIBA
court→image floor homography in *normalised image coordinates* ``ν = (u + 0.5) / W``, which
resizing leaves unchanged, so one dictionary serves every frame and network size), with its
seed, size and version recorded; drawing it again takes about 30 s of CPU
(``python -m kalicalib.registration.dictionary``). Another court's dictionary is the same
cameras moved to face its centre (:func:`kalicalib.views.recentred`); the grid keypoints'
projections are computed on loading, once per process.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..challenge import CHALLENGE_SIZE
from ..court import FIBA, KeypointGrid
from ..errors import DegenerateGeometryError, KalicalibError
from ..synthetic.poses import PoseConfig, PoseSampler
from .likelihood import project_floor

DICTIONARY_SEED = 20260
DICTIONARY_SIZE = 12000  # sampled views; with their mirrors twice as many entries
DICTIONARY_VERSION = 1  # bump when the drawing changes: a stale asset is drawn again
ASSET = Path(__file__).resolve().parents[1] / "assets" / "camera_dictionary.npz"
DICTIONARY_POSES = PoseConfig(px_per_m=(30.0, 260.0), view_y_cm=(150.0, 1350.0),
                              tilt_deg=(8.0, 32.0), roll_deg=(-3.0, 10.0))


def normalised_from_image(image_size) -> np.ndarray:
    """(3, 3) pixels of a (W, H) image → normalised coordinates ``(u + 0.5) / W``."""
    w, h = image_size
    return np.array([[1 / w, 0, 0.5 / w], [0, 1 / h, 0.5 / h], [0, 0, 1.0]])


@dataclass
class CameraDictionary:
    """Plausible cameras as floor homographies and projected floor keypoints.

    Attributes:
        homographies: (N, 3, 3) float32 court cm → normalised image coordinates.
        points: (N, G, 2) float32 normalised projections of the G floor keypoints (NaN
            behind the camera).
        court, seed, size: what it was built from.
    """

    homographies: np.ndarray
    points: np.ndarray
    court: str
    seed: int
    size: int

    def __len__(self) -> int:
        return len(self.homographies)

    def homographies_px(self, image_size, indices=None) -> np.ndarray:
        """(n, 3, 3) float64 court → pixels of a (W, H) image."""
        H = self.homographies if indices is None else self.homographies[indices]
        return np.linalg.inv(normalised_from_image(image_size)) @ H.astype(np.float64)

    def cells(self, input_size, stride: int) -> np.ndarray:
        """(N, G, 2) float32 projections in heatmap cells of a network with ``input_size``."""
        # u_input = ν W − 0.5 and cell x = (u_input − (stride − 1) / 2) / stride
        scale = np.asarray(input_size, np.float32) / stride
        return self.points * scale - 0.5


def draw_homographies(seed: int = DICTIONARY_SEED, size: int = DICTIONARY_SIZE,
                      config: PoseConfig = DICTIONARY_POSES) -> np.ndarray:
    """Draw ``size`` FIBA views (and their mirrors) → (N, 3, 3) float32 court cm →
    normalised image homographies, ``H[2, 2] = 1``."""
    sampler = PoseSampler(seed, CHALLENGE_SIZE, config, FIBA)
    N = normalised_from_image(CHALLENGE_SIZE)
    out = []
    for index in range(size):
        try:
            camera = sampler.view(index).camera
        except (DegenerateGeometryError, KalicalibError):
            continue
        for view in (camera, camera.flipped(FIBA.length_cm, CHALLENGE_SIZE[0])):
            H = N @ view.floor_homography
            out.append(H / H[2, 2])
    return np.stack(out).astype(np.float32)


def _shipped_homographies(seed: int, size: int) -> np.ndarray | None:
    if not ASSET.is_file():
        return None
    with np.load(ASSET) as f:
        if (int(f["version"]), int(f["seed"]), int(f["size"])) != (DICTIONARY_VERSION, seed,
                                                                      size):
            return None
        return np.asarray(f["homographies"], np.float32)


_LOADED: dict = {}


def load_dictionary(grid: KeypointGrid, seed: int = DICTIONARY_SEED,
                    size: int = DICTIONARY_SIZE) -> CameraDictionary:
    """The dictionary of ``grid``'s court: the shipped FIBA cameras (drawn anew when the
    asset is missing or of another seed, size or version), moved to face that court's
    centre, with the grid keypoints projected. Kept per process."""
    key = (grid.court, grid.rows, grid.cols, seed, size)
    if key not in _LOADED:
        H = _shipped_homographies(seed, size)
        if H is None:
            H = draw_homographies(seed, size)
        court = grid.court
        shift = np.array([[1, 0, -(court.length_cm - FIBA.length_cm) / 2],
                          [0, 1, -(court.width_cm - FIBA.width_cm) / 2], [0, 0, 1]])
        H = H.astype(np.float64) @ shift
        H /= H[:, 2:3, 2:3]
        points = project_floor(H, grid.grid_points_cm)
        with np.errstate(invalid="ignore"):
            far = (np.abs(points) > 60).any(axis=-1)  # far beyond the image: never read
        points[far] = np.nan
        _LOADED[key] = CameraDictionary(H.astype(np.float32), points.astype(np.float32),
                                        court.name, seed, size)
    return _LOADED[key]


def write_asset(path: Path = ASSET, seed: int = DICTIONARY_SEED,
                size: int = DICTIONARY_SIZE) -> Path:
    """Draw the dictionary and write it as the package asset (temporary file + rename)."""
    H = draw_homographies(seed, size)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, homographies=H, seed=seed, size=size, version=DICTIONARY_VERSION)
    os.replace(tmp, path)
    return path


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="draw the camera dictionary asset")
    parser.add_argument("--seed", type=int, default=DICTIONARY_SEED)
    parser.add_argument("--size", type=int, default=DICTIONARY_SIZE)
    parser.add_argument("--out", type=Path, default=ASSET)
    a = parser.parse_args()
    print(write_asset(a.out, a.seed, a.size))
