"""A dictionary of plausible broadcast cameras, for the global search of the likelihood.

Entries are views drawn by the synthetic pose sampler (:class:`~kalicalib.synthetic.poses.PoseSampler`:
the real rigs' ranges of centre, pan, tilt and roll, both cameras of a pair, i.e. both ends)
cut as challenge-style crops over a wider zoom range than the challenge's (``DICTIONARY_POSES``:
30–260 px/m, floor points nearer both sidelines), each also mirrored (the other side of the
court's centre line). It needs no data set: it is a pure function of (court, seed, size),
built once (a few seconds) and cached in ``$KALICALIB_CACHE`` under those three.

Stored compactly: per entry the court→image homography and the floor keypoints' projections,
both in *normalised image coordinates* ``ν = (u + 0.5) / W`` (invariant under resizing, so
one dictionary serves every frame and network size), the projections as float16.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..challenge import CHALLENGE_SIZE
from ..court import CourtSpec, KeypointGrid
from ..errors import DegenerateGeometryError, KalicalibError
from ..synthetic.poses import PoseConfig, PoseSampler
from .likelihood import project_floor

DICTIONARY_SEED = 20260
DICTIONARY_SIZE = 12000  # sampled views; with their mirrors twice as many entries
DICTIONARY_VERSION = 1  # bump when the drawing changes: the cache key includes it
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
        points: (N, G, 2) float16 normalised projections of the G floor keypoints (NaN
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
        return self.points.astype(np.float32) * scale - 0.5


def build_dictionary(grid: KeypointGrid, seed: int = DICTIONARY_SEED,
                     size: int = DICTIONARY_SIZE, config: PoseConfig = DICTIONARY_POSES
                     ) -> CameraDictionary:
    """Draw ``size`` views of ``grid.court`` (and their mirrors) → the dictionary."""
    court: CourtSpec = grid.court
    sampler = PoseSampler(seed, CHALLENGE_SIZE, config, court)
    N = normalised_from_image(CHALLENGE_SIZE)
    homographies = []
    for index in range(size):
        try:
            camera = sampler.view(index).camera
        except (DegenerateGeometryError, KalicalibError):
            continue
        for view in (camera, camera.flipped(court.length_cm, CHALLENGE_SIZE[0])):
            H = N @ view.floor_homography
            homographies.append(H / H[2, 2])
    H = np.stack(homographies)
    points = project_floor(H, grid.grid_points_cm)
    with np.errstate(invalid="ignore"):
        far = ~np.all(np.isfinite(points), axis=-1) | (np.abs(points) > 60).any(axis=-1)
    points[far] = np.nan
    return CameraDictionary(H.astype(np.float32), points.astype(np.float16), court.name,
                            int(seed), int(size))


def cache_path(grid: KeypointGrid, seed: int, size: int) -> Path:
    from .backends import cache_dir  # the cache the exported networks share
    return cache_dir() / (f"dictionary-v{DICTIONARY_VERSION}-{grid.court.name}-"
                          f"{grid.rows}x{grid.cols}-seed{seed}-n{size}.npz")


def load_dictionary(grid: KeypointGrid, seed: int = DICTIONARY_SEED,
                    size: int = DICTIONARY_SIZE) -> CameraDictionary:
    """The dictionary from the cache, built (and cached, when the cache is writable) on
    first use; a damaged cache file is rebuilt."""
    path = cache_path(grid, seed, size)
    if path.is_file():
        try:
            with np.load(path) as f:
                found = CameraDictionary(f["homographies"], f["points"], grid.court.name,
                                         seed, size)
            if found.points.shape[1:] == (grid.n_grid, 2) and len(found):
                return found
        except (OSError, ValueError, KeyError):
            pass
    dictionary = build_dictionary(grid, seed, size)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
        np.savez(tmp, homographies=dictionary.homographies, points=dictionary.points)
        os.replace(tmp, path)
    except OSError as exc:
        print(f"kalicalib: the camera dictionary cannot be cached ({exc}); it is rebuilt "
              "each run", file=sys.stderr)
    return dictionary
