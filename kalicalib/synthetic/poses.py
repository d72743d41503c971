"""Camera poses for synthetic frames: a sampler of physical broadcast cameras and real pools.

The sampler reproduces the real DeepSportRadar rigs. The 344 public calibrations have
camera centres at x 1376–1502, y 2417–4257, z −1593…−598 cm; tilt 10.5–27° below
horizontal; pan in two clusters near −113° and −65° (the two cameras of a pair, each looking
at one half; −90° faces the far sideline); roll ±7° leaning with the pan side; crop fx
828–4730 px at 960×540 with principal points often far outside the image. Challenge views are then cut from the full raw frame with
:mod:`kalicalib.views` at 40–120 px/m around a random court point, so the view cameras have
the same off-centre principal points as the real ones (``K' = A K``, R and T unchanged).

Angles in degrees; world cm (+z down); sizes (width, height) in px.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import Camera, crop_scale_matrix
from ..challenge import CHALLENGE_SIZE, read_ground_truth
from ..court import FIBA, CourtSpec
from ..errors import DegenerateGeometryError, InputError
from ..views import crop_matrix, px_per_m_at, recentred, visible_sideline_x_range
from .seeding import stream_rng


@dataclass(frozen=True)
class PoseConfig:
    """Ranges of the physical rig and of the challenge crops (real ranges by default).

    Uniform draws, except centre y (crowded toward the court: u²) and tilt (crowded toward
    steep: u^0.25), which reproduce the real medians (tests/test_synthetic_poses.py).
    """

    raw_sizes: tuple[tuple[int, int], ...] = ((2456, 2054), (1624, 1234))
    centre_x_cm: tuple[float, float] = (1376.0, 1502.0)
    centre_y_cm: tuple[float, float] = (2417.0, 4257.0)
    centre_z_cm: tuple[float, float] = (-1593.0, -598.0)
    tilt_deg: tuple[float, float] = (10.5, 28.5)
    pan_left_deg: tuple[float, float] = (-118.0, -103.0)  # camcourt1 looks at the left half
    pan_right_deg: tuple[float, float] = (-77.0, -62.0)
    roll_deg: tuple[float, float] = (-1.0, 8.0)  # signed toward the pan side
    raw_hfov_deg: tuple[float, float] = (34.0, 50.0)
    px_per_m: tuple[float, float] = (40.0, 120.0)
    view_y_cm: tuple[float, float] = (375.0, 1125.0)
    lens_probability: float = 0.0
    k1_range: tuple[float, float] = (-0.12, -0.05)


@dataclass(frozen=True)
class View:
    """One synthetic view: its camera at the output size and where it comes from.

    ``raw`` is the physical camera of the full frame (None for pool poses) and ``crop`` the
    (3, 3) pixel map raw → view (``camera = raw.transformed(crop, size)``).
    """

    camera: Camera
    raw: Camera | None = None
    crop: np.ndarray | None = field(default=None, repr=False)
    instant: int = 0
    camera_index: int = 0


def _rotation(pan_deg: float, tilt_deg: float, roll_deg: float) -> np.ndarray:
    """World→camera rotation: optical axis at ``pan`` (from +x toward +y) and ``tilt`` down."""
    pan, tilt = np.deg2rad(pan_deg), np.deg2rad(tilt_deg)
    z = np.array([np.cos(tilt) * np.cos(pan), np.cos(tilt) * np.sin(pan), np.sin(tilt)])
    x = np.array([-z[1], z[0], 0.0]) / np.hypot(z[0], z[1])  # (0, 0, 1) × z: image right
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]])
    roll = np.deg2rad(roll_deg)
    Rz = np.array([[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1.0]])
    return Rz @ np.stack([x, y, z])


def _skewed(rng: np.random.Generator, bounds: tuple[float, float], power: float = 2.0) -> float:
    """A value in ``bounds``, crowded toward the lower end for ``power`` > 1, the upper < 1."""
    return bounds[0] + (bounds[1] - bounds[0]) * rng.uniform() ** power


def sample_lens_kc(rng: np.random.Generator, probability: float,
                   k1_range: tuple[float, float]) -> np.ndarray:
    """(5,) distortion: radial k1 in ``k1_range`` with ``probability``, else zeros."""
    kc = np.zeros(5)
    use, k1 = rng.uniform(), rng.uniform(*k1_range)  # both drawn: poses do not shift with it
    if use < probability:
        kc[0] = k1
    return kc


def sample_raw_camera(rng: np.random.Generator, camera_index: int, config: PoseConfig,
                      centre_cm=None, raw_size=None, court: CourtSpec = FIBA) -> Camera:
    """A physical broadcast camera (full raw frame, centred principal point).

    ``camera_index`` 0 looks at the left half, 1 at the right half. The pose is redrawn until
    the optical axis meets the floor near the court and the frame shows ≥ 3 m of the far
    sideline.
    """
    size = tuple(raw_size or config.raw_sizes[rng.integers(len(config.raw_sizes))])
    kc = sample_lens_kc(rng, config.lens_probability, config.k1_range)
    for _ in range(200):
        C = centre_cm if centre_cm is not None else np.array(
            [rng.uniform(*config.centre_x_cm), _skewed(rng, config.centre_y_cm),
             rng.uniform(*config.centre_z_cm)])
        pan = rng.uniform(*(config.pan_left_deg if camera_index == 0 else config.pan_right_deg))
        tilt = _skewed(rng, config.tilt_deg, power=0.25)  # most rigs look steeply down
        roll = rng.uniform(*config.roll_deg) * (1 if camera_index == 0 else -1)
        hfov = np.deg2rad(rng.uniform(*config.raw_hfov_deg))
        R = _rotation(pan, tilt, roll)
        hit = C + (-C[2] / R[2, 2]) * R[2]
        if not (-300 < hit[0] < court.length_cm + 300 and -150 < hit[1] < court.width_cm):
            continue
        f = size[0] / 2 / np.tan(hfov / 2)
        K = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1.0]])
        camera = Camera(K=K, R=R, T=-R @ C, kc=kc, image_size=size)
        span = visible_sideline_x_range(camera, court)
        if span is not None and span[1] - span[0] >= 300:
            return camera
    raise DegenerateGeometryError("sample_raw_camera: no pose of the configured ranges sees the "
                                  "far sideline")


def sample_rig(rng: np.random.Generator, config: PoseConfig) -> tuple[Camera, Camera]:
    """The two cameras of one instant (left half, right half), mounted close together."""
    offset = np.array([30.0, 0.0, 0.0])  # the two bodies sit side by side
    size = config.raw_sizes[rng.integers(len(config.raw_sizes))]
    for _ in range(50):
        C = np.array([rng.uniform(*config.centre_x_cm), _skewed(rng, config.centre_y_cm),
                      rng.uniform(*config.centre_z_cm)])
        try:
            return (sample_raw_camera(rng, 0, config, C - offset, size),
                    sample_raw_camera(rng, 1, config, C + offset, size))
        except DegenerateGeometryError:
            continue  # this centre suits no tilt of the range: draw another
    raise DegenerateGeometryError("sample_rig: no camera centre of the configured ranges works")


def fit_width_matrix(from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """(3, 3) map of a uniform resize by the width ratio, centred vertically."""
    scale = to_size[0] / from_size[0]
    A = crop_scale_matrix(0.0, 0.0, scale)
    A[1, 2] += (to_size[1] - from_size[1] * scale) / 2
    return A


def sample_crop(rng: np.random.Generator, raw: Camera, config: PoseConfig,
                court: CourtSpec = FIBA) -> np.ndarray:
    """(3, 3) challenge crop raw → 960×540 view around a random court point.

    Raises:
        DegenerateGeometryError: the raw frame shows no part of the far sideline.
    """
    span = visible_sideline_x_range(raw, court)
    if span is None:
        raise DegenerateGeometryError("sample_crop: the raw camera does not see the far sideline")
    point = np.array([rng.uniform(*span), rng.uniform(*config.view_y_cm)])
    return crop_matrix(raw, point, rng.uniform(*config.px_per_m), CHALLENGE_SIZE)


class PoseSampler:
    """Random views as a pure function of (seed, epoch, index).

    Frame ``index`` is camera ``index % 2`` of instant ``index // 2``: both cameras of an
    instant share one rig (and, in the renderer, one scene). The ranges of
    :class:`PoseConfig` are a FIBA arena's; for another ``court`` the rigs are
    :func:`recentred`.
    """

    def __init__(self, seed: int = 0, size: tuple[int, int] = CHALLENGE_SIZE,
                 config: PoseConfig = PoseConfig(), court: CourtSpec = FIBA):
        self.seed, self.size, self.config, self.court = int(seed), tuple(size), config, court
        self._last_rig: tuple | None = None

    def rig(self, instant: int, epoch: int = 0) -> tuple[Camera, Camera]:
        """The two raw cameras of ``instant`` (the last one is kept: frames come in pairs)."""
        key = (int(instant), int(epoch))
        if self._last_rig is None or self._last_rig[0] != key:
            rig = sample_rig(stream_rng(self.seed, "rig", epoch, instant), self.config)
            rig = tuple(recentred(camera, self.court) for camera in rig)
            self._last_rig = (key, rig)
        return self._last_rig[1]

    def view(self, index: int, epoch: int = 0) -> View:
        instant, cam = divmod(int(index), 2)
        raw = self.rig(instant, epoch)[cam]
        rng = stream_rng(self.seed, "crop", epoch, index)
        A = fit_width_matrix(CHALLENGE_SIZE, self.size) @ sample_crop(rng, raw, self.config,
                                                                      self.court)
        return View(raw.transformed(A, self.size), raw, A, instant, cam)


class PosePool:
    """Real view cameras (any challenge-format JSON), optionally multiplied.

    ``flip`` mirrors a view with probability 0.5 (``Camera.flipped``); ``rezoom`` re-crops it
    around the floor point under a random image location at ``rezoom``× (range) its px/m,
    kept inside the challenge's 40–120 px/m. Views keep the pool's order: frame ``index`` is
    pool view ``index % len(pool)``.
    """

    def __init__(self, cameras: list[Camera], size: tuple[int, int] = CHALLENGE_SIZE,
                 seed: int = 0, flip: bool = False, rezoom: tuple[float, float] | None = None,
                 config: PoseConfig = PoseConfig(), court: CourtSpec = FIBA,
                 source_court: CourtSpec = FIBA):
        if not cameras:
            raise InputError("pose pool: no cameras")
        cameras = [recentred(c, court, source_court) for c in cameras]
        self.cameras, self.size, self.seed = list(cameras), tuple(size), int(seed)
        self.flip, self.rezoom, self.config, self.court = flip, rezoom, config, court

    @classmethod
    def from_file(cls, path, **kwargs) -> "PosePool":
        """Read a challenge ground-truth JSON (``read_ground_truth``) as a pose pool."""
        _, cameras = read_ground_truth(path)
        return cls(cameras, **kwargs)

    def __len__(self) -> int:
        return len(self.cameras)

    def view(self, index: int, epoch: int = 0) -> View:
        camera = self.cameras[int(index) % len(self.cameras)]
        base_size = camera.image_size or CHALLENGE_SIZE
        rng = stream_rng(self.seed, "pool", epoch, index)
        if self.flip and rng.uniform() < 0.5:
            camera = camera.flipped(self.court.length_cm, base_size[0])
        if self.rezoom is not None:
            camera = self._rezoomed(camera, base_size, rng)
        kc = sample_lens_kc(rng, self.config.lens_probability, self.config.k1_range)
        if np.any(kc != 0) and not camera.has_distortion:
            camera = Camera(K=camera.K, R=camera.R, T=camera.T, kc=kc, image_size=camera.image_size)
        A = fit_width_matrix(base_size, self.size)
        return View(camera.transformed(A, self.size), None, None, int(index) // 2, int(index) % 2)

    def _rezoomed(self, camera: Camera, size, rng) -> Camera:
        w, h = size
        pixel = np.array([[rng.uniform(0.3, 0.7) * w, rng.uniform(0.4, 0.8) * h]])
        floor, ok = camera.image_to_floor(pixel)
        if not ok[0]:
            return camera
        try:
            ppm = px_per_m_at(camera, floor[0]) * rng.uniform(*self.rezoom)
            A = crop_matrix(camera, floor[0], float(np.clip(ppm, *self.config.px_per_m)), size)
        except DegenerateGeometryError:
            return camera
        return camera.transformed(A, size)
