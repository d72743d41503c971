"""Registration: softmax heatmaps → keypoints → RANSAC homography → camera (§3.1, §4.2).

:func:`register_heatmaps` turns the network's probabilities for one image into a
:class:`Registration`: both floor homographies, a metric-exact camera, the keypoints with
their scores and inlier mask, a confidence and a status. When the keypoints do not give a
plausible homography the mean training camera is returned (status ``"fallback"`` with the
reason), so ``Registration.camera`` is never None.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera
from .challenge import camera_to_entry
from .court import FEET_CM, KeypointGrid, PAPER_GRID
from .errors import InputError, KalicalibError, as_array, check_config
from .heatmaps import HEATMAP_STRIDE, heatmap_to_image_px
from .homography import apply_homography, estimate_homography, homography_to_camera
from .keypoints import Keypoints, decode_keypoints

# The challenge baseline's constant camera for 960×540 views (DeepSportRadar challenge kit,
# the mean of the training calibrations; it scores 489.13 cm on the validation split).
MEAN_P_960x540 = np.array([
    [1.94421059e+03, -2.34553735e+02, 1.61330395e+02, -1.89485410e+06],
    [-1.72322461e+01, 5.88543639e+02, 1.93678628e+03, 2.69150981e+05],
    [4.89042879e-02, -8.25861073e-01, 4.17496411e-01, 2.73299170e+03],
])
REFERENCE_SIZE = (960, 540)
UNITS_CM = {"cm": 1.0, "m": 100.0, "ft": FEET_CM}


@dataclass(frozen=True)
class RegistrationConfig:
    """Post-processing settings.

    Attributes:
        decoder: ``"argmax"`` (official code) or ``"channel"`` (paper), see :mod:`keypoints`.
        min_score: peak probability below which a keypoint channel counts as not detected.
        drop_border_keypoints: ignore keypoints whose blob the heatmap border cuts (their
            centre of mass is biased inward) unless fewer than ``min_points`` would remain.
        ransac_threshold_px: RANSAC reprojection threshold at a 960 px wide image; scaled
            with the image width.
        min_points: fewest grid keypoints for a homography.
        min_distance_cm, max_distance_cm: plausible floor distance between the
            back-projections of (W/4, H/2) and (3W/4, H/2).
        refine_threshold_px: threshold (at 960 px wide) of a second RANSAC pass over the
            first pass's inliers; 0 (default) keeps the paper's single pass. With exact
            keypoints plus 30 % outliers an 8 px pass halves the error (2.1 → 1.2 cm), but
            with the bundled 480×272 model (one heatmap cell = 8 px at 960 wide) it raised
            the mean error on a tuning set of 120 sampled frames from 64 to 85 cm.
        camera_box_cm: ((x0, x1), (y0, y1), (z0, z1)) the camera centre must lie in, or
            None. A wrong keypoint labelling can still pass the floor-distance check while
            implying a camera on the far side, under the floor or kilometres away; on the
            held-out set every such fit scored worse than the mean camera. The default box
            holds broadcast main cameras with margin (the 344 public calibrations lie in
            x 1376–1502, y 2417–4257, z −1593…−598 cm): beyond the near sideline, 3–40 m up.
    """

    decoder: str = "argmax"
    min_score: float = 0.1
    drop_border_keypoints: bool = True
    ransac_threshold_px: float = 35.0
    min_points: int = 4
    min_distance_cm: float = 100.0
    max_distance_cm: float = 1800.0
    refine_threshold_px: float = 0.0
    camera_box_cm: tuple | None = ((-1000.0, 3800.0), (1600.0, 8000.0), (-4000.0, -300.0))

    def __post_init__(self):
        from .keypoints import DECODERS

        checks = [
            (self.decoder in DECODERS, f"decoder must be one of {DECODERS}, got {self.decoder!r}"),
            (0 <= self.min_score <= 1, f"min_score must be in [0, 1], got {self.min_score}"),
            (self.ransac_threshold_px > 0,
             f"ransac_threshold_px must be positive, got {self.ransac_threshold_px}"),
            (self.min_points >= 4, f"min_points must be ≥ 4, got {self.min_points}"),
            (0 <= self.min_distance_cm < self.max_distance_cm,
             f"need 0 ≤ min_distance_cm < max_distance_cm, got {self.min_distance_cm}, "
             f"{self.max_distance_cm}"),
            (self.refine_threshold_px >= 0,
             f"refine_threshold_px must be ≥ 0, got {self.refine_threshold_px}"),
            (self.camera_box_cm is None or (np.shape(self.camera_box_cm) == (3, 2) and all(
                lo < hi for lo, hi in self.camera_box_cm)),
             f"camera_box_cm must be ((x0, x1), (y0, y1), (z0, z1)) with lo < hi or None, got "
             f"{self.camera_box_cm}"),
        ]
        check_config(checks, "registration config")


def mean_camera(image_size=REFERENCE_SIZE) -> Camera:
    """The constant fallback camera, rescaled from 960×540 to ``image_size`` (W, H)."""
    return Camera.from_projection(MEAN_P_960x540, REFERENCE_SIZE).resized(image_size)


def _at_size(camera: Camera, image_size) -> Camera:
    """``camera`` for the same view at ``image_size`` (a camera without a size is 960×540)."""
    if camera.image_size is None:
        camera = Camera(camera.K, camera.R, camera.T, camera.kc, REFERENCE_SIZE)
    return camera.resized(image_size)


def input_to_image_px(points_px, input_size, image_size) -> np.ndarray:
    """(N, 2) pixels of the resized network input → pixels of the original image."""
    sx = image_size[0] / input_size[0]
    sy = image_size[1] / input_size[1]
    pts = np.asarray(points_px, float)
    return np.column_stack([(pts[:, 0] + 0.5) * sx - 0.5, (pts[:, 1] + 0.5) * sy - 0.5])


@dataclass
class Registration:
    """The registration of one image (pixels of the original image, court cm).

    Attributes:
        status: ``"ok"`` or ``"fallback"``; ``reason`` says why a fallback happened.
        camera: K, R, T (P = K [R | T]) — the fitted camera or the fallback camera.
        homography_court_to_image: (3, 3) court (x, y, 1) cm → image (u, v, 1) px.
        homography_image_to_court: (3, 3) its inverse.
        keypoints_px: (K, 2) decoded keypoints (grid, then rims), NaN where not detected.
        scores: (K,) keypoint scores in [0, 1].
        used: (K,) keypoints given to RANSAC; inliers: (K,) its inliers.
        reprojection_error_px: RMS inlier residual of the fitted homography (NaN if none).
        confidence: in [0, 1], 0 for a fallback: mean inlier score × inlier fraction ×
            min(1, inliers / 8) × (1 − RMS residual / RANSAC threshold); a heuristic.
        distance_cm: the plausibility distance (NaN if no homography).
        timings_ms: time spent per stage.
    """

    status: str
    reason: str
    camera: Camera
    homography_court_to_image: np.ndarray
    homography_image_to_court: np.ndarray
    image_size: tuple[int, int]
    keypoints_px: np.ndarray
    scores: np.ndarray
    used: np.ndarray
    inliers: np.ndarray
    reprojection_error_px: float
    confidence: float
    distance_cm: float = float("nan")
    timings_ms: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def image_to_court(self, points_px, unit: str = "cm") -> np.ndarray:
        """Floor positions of image points, e.g. players' feet.

        Args:
            points_px: (N, 2) pixels (u, v) of the original image.
            unit: ``"cm"``, ``"m"`` or ``"ft"``.
        Returns:
            (N, 2) court (x, y) in ``unit``; NaN for points at or above the horizon.
        """
        scale = _unit_scale(unit)
        xy, valid = self.camera.image_to_floor(as_array(points_px, (None, 2), "points_px"))
        xy[~valid] = np.nan
        return xy / scale

    def court_to_image(self, points, unit: str = "cm") -> np.ndarray:
        """Pixels of court points: (N, 2) floor (x, y) or (N, 3) (x, y, z) in ``unit``.

        z points down (a ball 1 m above the floor has z = -1 m). Returns (N, 2) px, NaN for
        points behind the camera.
        """
        pts = np.asarray(points, float)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise InputError(f"points: expected shape (N, 2) or (N, 3), got {pts.shape}")
        pts = as_array(pts, (None, pts.shape[1]), "points") * _unit_scale(unit)
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        return self.camera.world_to_image(pts)[0]

    def to_dict(self) -> dict:
        """JSON-ready summary: status, camera (challenge entry), homographies, keypoints."""
        keypoints = [
            {"index": int(k), "u": _num(u), "v": _num(v), "score": float(s),
             "used": bool(used), "inlier": bool(inl)}
            for k, ((u, v), s, used, inl) in enumerate(
                zip(self.keypoints_px, self.scores, self.used, self.inliers))
            if np.isfinite(u)
        ]
        return {
            "status": self.status, "reason": self.reason, "confidence": float(self.confidence),
            "image_size": list(self.image_size),
            "camera": camera_to_entry(self.camera),
            "homography_court_to_image": self.homography_court_to_image.tolist(),
            "homography_image_to_court": self.homography_image_to_court.tolist(),
            "reprojection_error_px": _num(self.reprojection_error_px),
            "n_used": int(self.used.sum()), "n_inliers": int(self.inliers.sum()),
            "distance_cm": _num(self.distance_cm),
            "keypoints": keypoints,
            "timings_ms": {k: float(v) for k, v in self.timings_ms.items()},
        }


def _num(x) -> float | None:
    return float(x) if np.isfinite(x) else None


def _unit_scale(unit: str) -> float:
    if unit not in UNITS_CM:
        raise InputError(f"unit: must be one of {sorted(UNITS_CM)}, got {unit!r}")
    return UNITS_CM[unit]


def _normalized(H: np.ndarray) -> np.ndarray:
    return H / (H[2, 2] if abs(H[2, 2]) > 1e-12 else np.abs(H).max())


def plausibility_distance_cm(H_image_to_court: np.ndarray, image_size) -> float:
    """Floor distance between the back-projections of (W/4, H/2) and (3W/4, H/2)."""
    w, h = image_size
    a, b = apply_homography(H_image_to_court, np.array([[w / 4, h / 2], [3 * w / 4, h / 2]]))
    d = float(np.linalg.norm(a - b))
    return d if np.isfinite(d) else float("inf")


def register_heatmaps(probs, grid: KeypointGrid = PAPER_GRID, image_size=REFERENCE_SIZE,
                      config: RegistrationConfig = RegistrationConfig(),
                      fallback_camera: Camera | None = None,
                      stride: int = HEATMAP_STRIDE) -> Registration:
    """Register one image from its softmax heatmaps.

    Args:
        probs: (C, h, w) softmax probabilities, C = ``grid.n_channels`` (background last),
            at 1/``stride`` of the network input (input size = (w·stride, h·stride)).
        grid: the keypoint grid the channels follow.
        image_size: (W, H) of the original image; keypoints are rescaled to it.
        fallback_camera: returned when registration fails; default the mean camera.
    """
    t0 = time.perf_counter()
    p = as_array(probs, (None, None, None), "heatmaps", dtype=np.float32)
    if p.shape[0] != grid.n_channels:
        raise InputError(f"heatmaps: {p.shape[0]} channels, the grid needs {grid.n_channels}")
    w, h = (int(round(s)) for s in as_array(image_size, (2,), "image_size"))
    if w <= 0 or h <= 0:
        raise InputError(f"image_size: must be positive, got {w}x{h}")
    input_size = (p.shape[2] * stride, p.shape[1] * stride)
    kp = decode_keypoints(p, grid.n_keypoints, config.decoder, config.min_score)
    points_px = input_to_image_px(heatmap_to_image_px(kp.points_hm, stride), input_size, (w, h))
    t1 = time.perf_counter()
    used, fit = _fit_any(points_px, kp, grid, (w, h), config)
    state = _State(kp, points_px, used, t0, t1, time.perf_counter(), fit.camera_ms)
    if fit.reason:
        return _fallback(state, fit, (w, h), fallback_camera)
    threshold = config.ransac_threshold_px * w / REFERENCE_SIZE[0]
    n_in, n_used = int(fit.inliers.sum()), int(used.sum())
    confidence = (float(kp.scores[fit.inliers].mean()) * n_in / n_used * min(1.0, n_in / 8)
                  * max(0.0, 1.0 - fit.rmse / threshold))
    return Registration(
        "ok", "", fit.camera, fit.H, _normalized(np.linalg.inv(fit.H)), (w, h), points_px,
        kp.scores, used, fit.inliers, fit.rmse, float(np.clip(confidence, 0, 1)),
        fit.distance, state.timings())


@dataclass
class _Fit:
    """Outcome of one fitting attempt; ``reason`` is empty when it succeeded."""

    reason: str
    H: np.ndarray | None = None
    inliers: np.ndarray | None = None
    rmse: float = float("nan")
    distance: float = float("nan")
    camera: Camera | None = None
    camera_ms: float = 0.0


@dataclass
class _State:
    kp: Keypoints
    points_px: np.ndarray
    used: np.ndarray
    t0: float  # start, keypoints decoded, fit done (perf_counter s)
    t1: float
    t2: float
    camera_ms: float  # part of the fit spent on the camera

    def timings(self) -> dict:
        return {"keypoints": 1e3 * (self.t1 - self.t0),
                "homography": 1e3 * (self.t2 - self.t1) - self.camera_ms,
                "camera": self.camera_ms}


def _candidate_sets(kp: Keypoints, grid: KeypointGrid,
                    config: RegistrationConfig) -> list[np.ndarray]:
    """(K,) masks of grid keypoints to try in turn (rims never: they are off the floor).

    First without the border-cut keypoints (biased), then, if that fit fails or too few
    remain, with every detected keypoint.
    """
    detected = kp.detected.copy()
    detected[grid.n_grid:] = False
    complete = detected & ~kp.touches_border
    if (config.drop_border_keypoints and complete.sum() >= config.min_points
            and complete.sum() < detected.sum()):
        return [complete, detected]
    return [detected]


def _fit_any(points_px, kp, grid, image_size, config) -> tuple[np.ndarray, _Fit]:
    """Try the candidate keypoint sets in turn → (the set used, its fit)."""
    for used in _candidate_sets(kp, grid, config):
        fit = _fit(points_px, used, grid, image_size, config)
        if not fit.reason:
            break
    return used, fit


def _residuals_px(H, grid, points_px, mask) -> np.ndarray:
    return np.linalg.norm(apply_homography(H, grid.grid_points_cm[mask[: grid.n_grid]])
                          - points_px[mask], axis=1)


def _refine(H, inliers, grid, points_px, config, image_width):
    """Second, tighter RANSAC pass over the first pass's inliers.

    The 35 px threshold lets wrong keypoints that land near their true place into the
    consensus, and OpenCV's final fit bends toward them. A pass at ``refine_threshold_px``
    drops them; its result is kept when at least ``min_points + 1`` inliers remain (any 4
    points fit a homography exactly, so 4 prove nothing).
    """
    idx = np.flatnonzero(inliers)
    if config.refine_threshold_px <= 0 or len(idx) <= config.min_points:
        return H, inliers
    threshold = config.refine_threshold_px * image_width / REFERENCE_SIZE[0]
    try:
        H2, mask = estimate_homography(grid.grid_points_cm[idx], points_px[idx], threshold)
    except KalicalibError:
        return H, inliers
    if mask.sum() < config.min_points + 1:
        return H, inliers
    refined = np.zeros_like(inliers)
    refined[idx[mask]] = True
    return H2, refined


def _fit(points_px, used, grid, image_size, config) -> _Fit:
    """RANSAC homography, plausibility check, camera."""
    n = int(used.sum())
    if n < config.min_points:
        return _Fit(f"{n} grid keypoints detected, at least {config.min_points} needed")
    idx = np.flatnonzero(used)
    threshold = config.ransac_threshold_px * image_size[0] / REFERENCE_SIZE[0]
    try:
        H, mask = estimate_homography(grid.grid_points_cm[idx], points_px[idx], threshold)
    except KalicalibError as exc:
        return _Fit(f"homography: {exc}")
    inliers = np.zeros(len(points_px), bool)
    inliers[idx[mask]] = True
    if inliers.sum() < config.min_points:
        return _Fit(f"homography: only {int(inliers.sum())} RANSAC inliers", H, inliers)
    H, inliers = _refine(H, inliers, grid, points_px, config, image_size[0])
    rmse = float(np.sqrt(np.mean(_residuals_px(H, grid, points_px, inliers) ** 2)))
    distance = plausibility_distance_cm(_normalized(np.linalg.inv(H)), image_size)
    if not config.min_distance_cm <= distance <= config.max_distance_cm:
        return _Fit(f"implausible homography: (W/4, H/2) and (3W/4, H/2) are {distance:.0f} "
                    f"cm apart on the floor, outside [{config.min_distance_cm:.0f}, "
                    f"{config.max_distance_cm:.0f}] cm", H, inliers, rmse, distance)
    t0 = time.perf_counter()
    try:
        camera = homography_to_camera(H, image_size, visible_px=points_px[inliers])
    except KalicalibError as exc:
        return _Fit(f"camera: {exc}", H, inliers, rmse, distance)
    camera_ms = 1e3 * (time.perf_counter() - t0)
    if config.camera_box_cm is not None:
        box = np.asarray(config.camera_box_cm, float)
        if not np.all((box[:, 0] <= camera.C) & (camera.C <= box[:, 1])):
            x, y, z = camera.C
            return _Fit(f"implausible camera: centre ({x:.0f}, {y:.0f}, {z:.0f}) cm outside "
                        f"camera_box_cm", H, inliers, rmse, distance, None, camera_ms)
    return _Fit("", H, inliers, rmse, distance, camera, camera_ms)


def _fallback(state: _State, fit: _Fit, image_size, fallback_camera) -> Registration:
    camera = _at_size(fallback_camera, image_size) if fallback_camera is not None \
        else mean_camera(image_size)
    H = _normalized(camera.floor_homography)
    inliers = fit.inliers if fit.inliers is not None else np.zeros(len(state.points_px), bool)
    return Registration(
        "fallback", fit.reason, camera, H, _normalized(np.linalg.inv(H)), tuple(image_size),
        state.points_px, state.kp.scores, state.used, inliers, fit.rmse, 0.0, fit.distance,
        state.timings())


# ---------------------------------------------------------------------------------- Registrar
ONNX_META_KEY = "kalicalib_meta"


def default_weights_path():
    """The release model bundled in the package, ``kalicalib/assets/model.pt``."""
    from pathlib import Path

    path = Path(__file__).resolve().parent / "assets" / "model.pt"
    if not path.is_file():
        raise InputError(f"no weights given and no bundled model at {path}: pass --weights "
                         "(a checkpoint .pt or an exported .onnx)")
    return path


class _TorchBackend:
    """Eager PyTorch network: (B, 3, H, W) float32 → (B, C, H/4, W/4) logits."""

    def __init__(self, model, device: str = "cpu"):
        import torch

        if device.startswith("cuda") and not torch.cuda.is_available():
            raise InputError(f"device: {device!r} asked for, but torch sees no CUDA device")
        self.torch = torch
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        with self.torch.inference_mode():
            x = self.torch.from_numpy(batch).to(self.device)
            return self.model(x).float().cpu().numpy()


class _OnnxBackend:
    """An exported network run by onnxruntime."""

    def __init__(self, path, device: str = "cpu"):
        import onnxruntime as ort

        providers = ["CPUExecutionProvider"]
        if device.startswith("cuda"):
            if "CUDAExecutionProvider" not in ort.get_available_providers():
                raise InputError(f"device: {device!r} asked for, but onnxruntime has no CUDA "
                                 "provider (install onnxruntime-gpu)")
            providers.insert(0, "CUDAExecutionProvider")
        options = ort.SessionOptions()
        # idle worker threads would otherwise spin and slow the post-processing down
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(path), options, providers=providers)
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(f"{path}: not a readable ONNX model ({str(exc)[:200]})") from None
        self.input_name = self.session.get_inputs()[0].name
        meta = self.session.get_modelmeta().custom_metadata_map
        if ONNX_META_KEY not in meta:
            raise InputError(f"{path}: ONNX model has no {ONNX_META_KEY!r} metadata "
                             "(export it with `kalicalib export`)")
        import json

        self.meta = json.loads(meta[ONNX_META_KEY])

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        return self.session.run(None, {self.input_name: batch})[0]


class Registrar:
    """Image → :class:`Registration` with a trained network.

    Preprocessing: resize to the network's ``input_size``, BGR → RGB, ImageNet
    normalisation; keypoints are mapped back to the original image size.
    """

    def __init__(self, network, grid: KeypointGrid, input_size,
                 config: RegistrationConfig = RegistrationConfig(),
                 fallback_camera: Camera | None = None, imagenet_normalize: bool = True):
        """``network``: a callable (B, 3, H, W) float32 → (B, C, H/4, W/4) logits."""
        self.network = network
        self.imagenet_normalize = imagenet_normalize
        self.grid = grid
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.config = config
        self.fallback_camera = fallback_camera

    @classmethod
    def from_meta(cls, network, meta: dict, config: RegistrationConfig = RegistrationConfig(),
                  where: str = "checkpoint") -> "Registrar":
        """Build from a network and checkpoint ``meta`` (grid, input_size, optional
        mean_camera and normalize: ``"imagenet"`` (default) or ``"none"``)."""
        from .challenge import camera_from_entry
        from .court import COURTS, CourtSpec

        grid_kwargs = dict(meta.get("grid") or {})
        try:
            court = grid_kwargs.get("court", "fiba")
            if isinstance(court, str):
                grid_kwargs["court"] = COURTS[court]
            elif isinstance(court, dict):
                grid_kwargs["court"] = CourtSpec(**court)
            grid = KeypointGrid(**grid_kwargs)
        except (TypeError, ValueError, KeyError) as exc:
            raise InputError(f"{where}: bad grid meta ({exc})") from None
        fallback = None
        if meta.get("mean_camera"):
            fallback = camera_from_entry(meta["mean_camera"], f"{where}: mean_camera")
        normalize = meta.get("normalize", "imagenet")
        if normalize not in ("imagenet", "none"):
            raise InputError(f"{where}: normalize must be 'imagenet' or 'none', got {normalize!r}")
        return cls(network, grid, meta["input_size"], config, fallback, normalize == "imagenet")

    @classmethod
    def from_checkpoint(cls, path=None, device: str = "cpu", backend: str | None = None,
                        config: RegistrationConfig = RegistrationConfig()) -> "Registrar":
        """Load a checkpoint (``.pt``) or an exported ``.onnx`` file (default: bundled model).

        ``backend`` is ``"torch"`` or ``"onnx"``; by default it follows the file suffix.
        """
        from pathlib import Path

        path = Path(path) if path is not None else default_weights_path()
        if not path.is_file():
            raise InputError(f"{path}: weights not found")
        backend = backend or ("onnx" if path.suffix.lower() == ".onnx" else "torch")
        if backend == "onnx":
            if path.suffix.lower() != ".onnx":
                raise InputError(f"{path}: the onnx backend needs an .onnx file "
                                 "(make one with `kalicalib export`)")
            net = _OnnxBackend(path, device)
            return cls.from_meta(net, net.meta, config, str(path))
        if backend != "torch":
            raise InputError(f"backend: must be 'torch' or 'onnx', got {backend!r}")
        if path.suffix.lower() == ".onnx":
            raise InputError(f"{path}: an ONNX file needs --backend onnx")
        from .model import load_checkpoint

        model, meta = load_checkpoint(path, map_location="cpu")
        return cls.from_meta(_TorchBackend(model, device), meta, config, str(path))

    def preprocess(self, images) -> np.ndarray:
        """List of (H, W, 3) BGR uint8 images → (B, 3, h, w) float32 network input."""
        import cv2

        from .datasets.augment import normalize_rgb

        batch = []
        w, h = self.input_size
        for i, image in enumerate(images):
            image = np.asarray(image)
            if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
                raise InputError(f"image {i}: expected (H, W, 3) uint8 BGR, got "
                                 f"{image.shape} {image.dtype}")
            interp = cv2.INTER_AREA if image.shape[1] > w else cv2.INTER_LINEAR
            resized = cv2.resize(image, (w, h), interpolation=interp)
            batch.append(normalize_rgb(cv2.cvtColor(resized, cv2.COLOR_BGR2RGB),
                                       self.imagenet_normalize))
        return np.stack(batch).astype(np.float32, copy=False)

    def register(self, image_bgr) -> Registration:
        """Register one (H, W, 3) BGR uint8 image."""
        return self.register_batch([image_bgr])[0]

    def register_batch(self, images) -> list[Registration]:
        """Register a list of BGR images (sizes may differ) in one network call."""
        from .keypoints import softmax

        if len(images) == 0:
            return []
        t0 = time.perf_counter()
        x = self.preprocess(images)
        t1 = time.perf_counter()
        logits = np.asarray(self.network(x))
        t2 = time.perf_counter()
        w, h = self.input_size
        expected = (len(images), self.grid.n_channels, h // HEATMAP_STRIDE, w // HEATMAP_STRIDE)
        if logits.shape != expected:
            raise InputError(f"network: output shape {logits.shape}, expected {expected} for "
                             f"{w}x{h} inputs")
        out = []
        for image, lg in zip(images, logits):
            t3 = time.perf_counter()
            probs = softmax(lg, axis=0)
            t4 = time.perf_counter()
            reg = register_heatmaps(probs, self.grid, (image.shape[1], image.shape[0]),
                                    self.config, self.fallback_camera)
            reg.timings_ms = {"preprocess": 1e3 * (t1 - t0) / len(images),
                              "network": 1e3 * (t2 - t1) / len(images),
                              "softmax": 1e3 * (t4 - t3), **reg.timings_ms}
            out.append(reg)
        return out
