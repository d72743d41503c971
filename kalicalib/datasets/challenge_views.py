"""Challenge views: 960×540 crops of raw frames at 40–120 px/m around a random court point.

The court point has x over the far sideline's visible range and y ∈ [375, 1125] cm; the
view's camera is ``K' = A K`` with R and T unchanged (:mod:`kalicalib.views`). Views of
val/test sources are fixed per frame key (seeded from ``zlib.crc32(key)``); train views are
drawn anew every epoch from (seed, epoch, index).

``distortion``:

- ``"challenge"`` (default): the benchmark's quirk — the view is cut from the raw, still
  distorted image while its camera says kc = 0 (the challenge computed undistorted images
  but never used them). Training on these matches the test labels.
- ``"undistort"``: the view is resampled through the lens model (``cv2`` undistortion maps),
  so its kc = 0 camera is exact.
"""

from __future__ import annotations

import zlib

import cv2
import numpy as np

from ..camera import Camera
from ..challenge import CHALLENGE_SIZE
from ..court import FIBA, CourtSpec
from ..errors import DegenerateGeometryError, InputError
from ..views import crop_matrix, cut_view, visible_sideline_x_range
from .base import DerivedFrames, Frame, FrameSource

PX_PER_M_RANGE = (40.0, 120.0)
Y_RANGE_CM = (375.0, 1125.0)
DISTORTION_MODES = ("challenge", "undistort")
_MAX_TRIES = 20


def sample_view_matrix(camera: Camera, rng: np.random.Generator,
                       out_size: tuple[int, int] = CHALLENGE_SIZE,
                       px_per_m_range: tuple[float, float] = PX_PER_M_RANGE,
                       y_range_cm: tuple[float, float] = Y_RANGE_CM,
                       court: CourtSpec = FIBA) -> np.ndarray:
    """(3, 3) pixel map of a random challenge view of ``camera``'s full image.

    Raises DegenerateGeometryError when no sampled court point lies in front of the camera.
    """
    x_range = visible_sideline_x_range(camera, court) or (0.0, court.length_cm)
    for _ in range(_MAX_TRIES):
        point = np.array([rng.uniform(*x_range), rng.uniform(*y_range_cm)])
        px_per_m = rng.uniform(*px_per_m_range)
        try:
            return crop_matrix(camera, point, px_per_m, out_size)
        except DegenerateGeometryError:
            continue
    raise DegenerateGeometryError(f"no court point in front of the camera after {_MAX_TRIES} "
                                  "tries")


def cut_undistorted_view(image: np.ndarray, camera: Camera, A: np.ndarray,
                         out_size: tuple[int, int]) -> tuple[np.ndarray, Camera]:
    """Like :func:`kalicalib.views.cut_view`, but through the lens model: the view's camera
    ``(A K, R, T, kc = 0)`` is exact. One ``cv2.remap`` does undistortion, crop and resize."""
    A = np.asarray(A, float)
    src, K_src, scale = image, camera.K.copy(), A[0, 0]
    # cv2.pyrDown level pixel u' sits at source pixel 2u': K halves; avoids aliasing
    while scale <= 0.5 and min(src.shape[:2]) > 16:
        src = cv2.pyrDown(src)
        K_src = np.diag([0.5, 0.5, 1.0]) @ K_src
        scale *= 2.0
    view_camera = Camera(K=A @ camera.K, R=camera.R, T=camera.T, image_size=out_size)
    map1, map2 = cv2.initUndistortRectifyMap(K_src, camera.kc, None, view_camera.K, out_size,
                                             cv2.CV_16SC2)
    view = cv2.remap(src, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return view, view_camera


def cut_challenge_view(frame: Frame, A: np.ndarray, out_size: tuple[int, int] = CHALLENGE_SIZE,
                       distortion: str = "challenge") -> Frame:
    """The view of ``frame`` through the pixel map ``A`` in the given distortion mode."""
    if distortion == "challenge":
        view, camera = cut_view(frame.image, frame.camera, A, out_size)
        camera = camera.without_distortion()
    elif distortion == "undistort":
        view, camera = cut_undistorted_view(frame.image, frame.camera, A, out_size)
    else:
        raise InputError(f"distortion: expected one of {DISTORTION_MODES}, got {distortion!r}")
    return Frame(image=view, camera=camera, key=frame.key)


def key_seed(key: str) -> int:
    """A stable 32-bit seed of a frame key (the same in every process and Python version)."""
    return zlib.crc32(key.encode("utf-8"))


class ChallengeViews(DerivedFrames):
    """A :class:`FrameSource` of challenge views cut from the raw frames of ``source``.

    Args:
        source: raw frames (e.g. :class:`~kalicalib.datasets.dsr.DeepSportDataset`).
        out_size: (width, height) of the views.
        distortion: "challenge" (default) or "undistort"; see the module docstring.
        fixed: one fixed view per key (val/test); default: True unless ``source.split`` is
            "train", "trainval" or "all" (or absent).
        seed: base seed; views are pure functions of (seed, epoch, index) or (seed, key).
    """

    def __init__(self, source: FrameSource, out_size: tuple[int, int] = CHALLENGE_SIZE,
                 distortion: str = "challenge", fixed: bool | None = None, seed: int = 0,
                 px_per_m_range: tuple[float, float] = PX_PER_M_RANGE,
                 y_range_cm: tuple[float, float] = Y_RANGE_CM, court: CourtSpec = FIBA):
        if distortion not in DISTORTION_MODES:
            raise InputError(f"distortion: expected one of {DISTORTION_MODES}, got {distortion!r}")
        if not 0 < px_per_m_range[0] <= px_per_m_range[1]:
            raise InputError(f"px_per_m_range: expected 0 < low <= high, got {px_per_m_range}")
        super().__init__(source)
        self.out_size = (int(out_size[0]), int(out_size[1]))
        self.distortion = distortion
        split = getattr(source, "split", "train")
        self.fixed = split in ("val", "test") if fixed is None else bool(fixed)
        self.seed = int(seed)
        self.px_per_m_range = px_per_m_range
        self.y_range_cm = y_range_cm
        self.court = court

    def rng_for(self, index: int, key: str) -> np.random.Generator:
        if self.fixed:
            return np.random.default_rng([self.seed, 0, key_seed(key)])
        return np.random.default_rng([self.seed, 1, self.epoch, int(index)])

    def __getitem__(self, index: int) -> Frame:
        frame = self.source[index]
        rng = self.rng_for(index, frame.key)
        # the undistorted view's scale is measured on the camera it is exact for
        measure = frame.camera if self.distortion == "challenge" else \
            frame.camera.without_distortion()
        try:
            A = sample_view_matrix(measure, rng, self.out_size, self.px_per_m_range,
                                   self.y_range_cm, self.court)
        except DegenerateGeometryError as exc:
            raise DegenerateGeometryError(f"{frame.key}: {exc}") from None
        return cut_challenge_view(frame, A, self.out_size, self.distortion)
