"""Keypoints → homography → camera: RANSAC, plausibility checks, the metric-exact camera.

:func:`fit_keypoints` tries the candidate keypoint sets in turn (first without the keypoints
the heatmap border cuts) and returns the first fit that passes every check: enough RANSAC
inliers, a plausible floor scale, a camera that :func:`~kalicalib.homography.homography_to_camera`
can build, whose centre lies in ``camera_box_cm`` and whose field of view is not absurd.
Pixel thresholds are given at a 960 px wide image and scale with the image width.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..challenge import CHALLENGE_SIZE
from ..court import KeypointGrid
from ..errors import KalicalibError, check_config
from ..homography import (apply_homography, estimate_homography, homography_to_camera,
                          normalized_homography)
from .backboards import centre_in_box
from .calibrate import CameraConfig
from .keypoints import DECODERS, Keypoints
from .lens import LensConfig
from .refine import RefineConfig
from .search import SearchConfig


@dataclass(frozen=True)
class RegistrationConfig:
    """Post-processing settings.

    Attributes:
        decoder: ``"argmax"`` (official code) or ``"channel"`` (paper), see :mod:`.keypoints`.
        min_score: peak probability below which a keypoint channel counts as not detected.
        drop_border_keypoints: ignore keypoints whose blob the heatmap border cuts (their
            centre of mass is biased inward) unless fewer than ``min_points`` would remain.
        ransac_threshold_px: RANSAC reprojection threshold at a 960 px wide image; scaled
            with the image width.
        min_points: fewest grid keypoints for a homography.
        min_distance_cm, max_distance_cm: plausible floor distance between the
            back-projections of (W/4, H/2) and (3W/4, H/2).
        max_evidence_distance_cm: the farthest that distance may be for a fit that only
            the image evidence admits (voting's ``min_evidence``). The 260 public real
            views reach 1723 cm, one real view tilted toward the stands 3080 cm; a wrong fit
            of a retrained model reached 23 776 cm (a camera 5 m up, 189 m off in the
            metric) with its lines found, so beyond this a fit is never plausible. Taken
            as ``max_distance_cm`` where that is larger.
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
        refine_lines: refine the fit against the painted lines of the image
            (:mod:`.refine`, settings in ``refine``); needs the image, so it runs in
            :class:`~kalicalib.registration.Registrar`, not from heatmaps alone.
        voting: fit several hypotheses (point sets × ``voting_thresholds_px``) and keep the
            one the painted lines support best (:mod:`.vote`), instead of the first that
            passes; a hypothesis failing only the floor-distance check needs an alignment
            ``min_evidence`` above that of the same fit moved off the lines (and, with
            ``refine_lines``, a refinement that raises it). Needs the image.
        second_opinion_below: when a registration falls back or its confidence is below
            this, :class:`~kalicalib.registration.Registrar` also registers the mirrored
            image (the network's misreadings of a mirrored view are partly independent) and
            keeps the more confident of the two; 0: never. On the two tuning sets of hold-out
            looks (pool poses re-zoomed 0.8–1.25 and 1.4–2.2, 192 frames each) 0.2 asked on
            4 % and 25 % of the frames and lowered their means 14.0 → 12.4 and 97.1 → 86.2 cm.
        mean_on_fallback: when the image and its mirror both fall back, the second opinion
            also registers the mean of the two readings (one more post-processing, no
            network pass) and keeps it if it is not a fallback. On the four tuning sets:
            fallbacks 16 → 12 of 768, the means equal or lower (102: 59.7 → 57.5, 103:
            21.8 → 20.7, 104: 37.5 → 31.7 cm). Asking for the mean on every unsure frame
            lowered the hold-out-look means more but raised a training-look one 21.8 → 29.2
            cm, so it is only the last try.
        last_try_ransac_px: when every second opinion (the mirror, the mean) falls back
            too, each of the three readings is registered once more with this looser RANSAC
            threshold added to ``voting_thresholds_px`` (as the primary fit), and the most
            confident one that is not a fallback is kept; 0: never. On the four tuning sets
            it turned 5 of the 12 remaining fallbacks ok (means 57.5 → 53.0 and 31.7 → 29.7
            cm on the tight sets, the others unchanged); a lower keypoint score, the border
            keypoints or a wider field of view turned none or made a mean worse.
        rescue_below: an adapted model's registration that falls back or whose confidence
            is below this is also registered by its starting weights (its *rescue*,
            :class:`~kalicalib.registration.Registrar`); theirs is kept when the adapted one
            fell back or the painted lines support theirs better (line alignment). 0: only
            the fallbacks. Chosen on the four tuning sets (``benchmarks/tune_rescue.py``,
            docs/ADAPT.md): with four adapted models, 0.5 asked on 35 % of the frames and
            scored 5.58 against 6.29 for the fallbacks only; 0.6 asks on 49 % and scored
            5.53, 0.7 on 64 % and 5.51 (within 1 %: the one asking less wins); judging by
            confidence instead gave back hold-out gains. No effect without a rescue.
        mirror_average: test-time augmentation: the network reads every image and its
            mirror, and the mean of the two heatmaps is registered; the second opinion then
            compares an unsure result with each reading alone. A second network call per
            batch, twice the network's time; on the same tuning sets 14.0 → 8.4 and 97.1 → 69.8
            cm with the second opinion. Off by default (``kalicalib predict --tta``).
        max_horizontal_fov_deg: the widest plausible horizontal field of view of the camera
            the checks build (the floor-exact one nearest the image centre). The tuning
            sets' true cameras stay under 89°, real crops under 60° (fx ≥ 828 px at 960);
            a wrong fit that nothing else caught was a camera 3 m up with f = 24 px (174°),
            92.5 m off in the metric.
        camera: how the full camera (focal length, principal point) is estimated beyond
            the floor homography (:mod:`.calibrate`).
        lens: the radial distortion k1 from the painted straight lines (:mod:`.lens`).
        search: the likelihood chooser and its global search (:mod:`.choose`,
            :mod:`.search`); ``SearchConfig(enabled=False)`` (``--no-search``) keeps
            voting's choice alone. Needs voting and the image.
    """

    decoder: str = "argmax"
    min_score: float = 0.1
    drop_border_keypoints: bool = True
    ransac_threshold_px: float = 35.0
    min_points: int = 4
    min_distance_cm: float = 100.0
    max_distance_cm: float = 1800.0
    max_evidence_distance_cm: float = 5400.0
    refine_threshold_px: float = 0.0
    camera_box_cm: tuple | None = ((-1000.0, 3800.0), (1600.0, 8000.0), (-4000.0, -300.0))
    max_horizontal_fov_deg: float = 135.0
    refine_lines: bool = True
    refine: RefineConfig = RefineConfig()
    voting: bool = True
    voting_thresholds_px: tuple[float, ...] = (35.0, 15.0)
    min_evidence: float = 0.25
    second_opinion_below: float = 0.2
    mean_on_fallback: bool = True
    last_try_ransac_px: float = 60.0
    rescue_below: float = 0.6
    mirror_average: bool = False
    camera: CameraConfig = CameraConfig()
    lens: LensConfig = LensConfig()
    search: SearchConfig = SearchConfig()

    def __post_init__(self):
        checks = [
            (self.decoder in DECODERS, f"decoder must be one of {DECODERS}, got {self.decoder!r}"),
            (0 <= self.min_score <= 1, f"min_score must be in [0, 1], got {self.min_score}"),
            (self.ransac_threshold_px > 0,
             f"ransac_threshold_px must be positive, got {self.ransac_threshold_px}"),
            (self.min_points >= 4, f"min_points must be ≥ 4, got {self.min_points}"),
            (0 <= self.min_distance_cm < self.max_distance_cm,
             f"need 0 ≤ min_distance_cm < max_distance_cm, got {self.min_distance_cm}, "
             f"{self.max_distance_cm}"),
            (0 < self.max_horizontal_fov_deg < 180,
             f"max_horizontal_fov_deg must be in (0, 180), got {self.max_horizontal_fov_deg}"),
            (0 <= self.second_opinion_below <= 1,
             f"second_opinion_below must be in [0, 1], got {self.second_opinion_below}"),
            (self.last_try_ransac_px >= 0,
             f"last_try_ransac_px must be ≥ 0, got {self.last_try_ransac_px}"),
            (0 <= self.rescue_below <= 1,
             f"rescue_below must be in [0, 1], got {self.rescue_below}"),
            (self.refine_threshold_px >= 0,
             f"refine_threshold_px must be ≥ 0, got {self.refine_threshold_px}"),
            (self.camera_box_cm is None or (np.shape(self.camera_box_cm) == (3, 2) and all(
                lo < hi for lo, hi in self.camera_box_cm)),
             f"camera_box_cm must be ((x0, x1), (y0, y1), (z0, z1)) with lo < hi or None, got "
             f"{self.camera_box_cm}"),
        ]
        check_config(checks, "registration config")


def plausibility_distance_cm(H_image_to_court: np.ndarray, image_size) -> float:
    """Floor distance between the back-projections of (W/4, H/2) and (3W/4, H/2)."""
    w, h = image_size
    a, b = apply_homography(H_image_to_court, np.array([[w / 4, h / 2], [3 * w / 4, h / 2]]))
    d = float(np.linalg.norm(a - b))
    return d if np.isfinite(d) else float("inf")


@dataclass
class Fit:
    """Outcome of one fitting attempt; ``reason`` is empty when it succeeded.

    ``camera_ms`` is the part of the fit spent building the camera.
    """

    reason: str
    H: np.ndarray | None = None
    inliers: np.ndarray | None = None
    rmse: float = float("nan")
    distance: float = float("nan")
    camera: Camera | None = None
    camera_ms: float = 0.0
    distance_ok: bool = True  # False: passed every check but the floor-distance one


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


def fit_keypoints(points_px: np.ndarray, kp: Keypoints, grid: KeypointGrid, image_size,
                  config: RegistrationConfig) -> tuple[np.ndarray, Fit]:
    """Try the candidate keypoint sets in turn → (the set used, its fit).

    Args:
        points_px: (K, 2) keypoints in pixels of the original image (NaN if not detected).
        kp: the decoded keypoints (scores, detection and border flags).
        image_size: (W, H) of the original image.
    """
    for used in _candidate_sets(kp, grid, config):
        fit = fit_set(points_px, used, grid, image_size, config)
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
    threshold = config.refine_threshold_px * image_width / CHALLENGE_SIZE[0]
    try:
        H2, mask = estimate_homography(grid.grid_points_cm[idx], points_px[idx], threshold)
    except KalicalibError:
        return H, inliers
    if mask.sum() < config.min_points + 1:
        return H, inliers
    refined = np.zeros_like(inliers)
    refined[idx[mask]] = True
    return H2, refined


def fit_set(points_px, used, grid, image_size, config, soft_distance: bool = False,
            max_iters: int = 2000) -> Fit:
    """RANSAC homography of the keypoints ``used``, plausibility checks, camera.

    ``soft_distance``: a fit failing only the floor-distance check keeps its camera, with
    ``distance_ok`` False, for the image evidence to judge (:mod:`.vote`). ``max_iters``
    bounds the RANSAC iterations.
    """
    n = int(used.sum())
    if n < config.min_points:
        return Fit(f"{n} grid keypoints detected, at least {config.min_points} needed")
    idx = np.flatnonzero(used)
    threshold = config.ransac_threshold_px * image_size[0] / CHALLENGE_SIZE[0]
    try:
        H, mask = estimate_homography(grid.grid_points_cm[idx], points_px[idx], threshold,
                                      max_iters=max_iters)
    except KalicalibError as exc:
        return Fit(f"homography: {exc}")
    inliers = np.zeros(len(points_px), bool)
    inliers[idx[mask]] = True
    if inliers.sum() < config.min_points:
        return Fit(f"homography: only {int(inliers.sum())} RANSAC inliers", H, inliers)
    H, inliers = _refine(H, inliers, grid, points_px, config, image_size[0])
    rmse = float(np.sqrt(np.mean(_residuals_px(H, grid, points_px, inliers) ** 2)))
    reason, camera, distance, camera_ms = check_homography(H, image_size, config,
                                                           points_px[inliers], soft_distance)
    distance_ok = config.min_distance_cm <= distance <= config.max_distance_cm
    return Fit(reason, H, inliers, rmse, distance, camera, camera_ms, distance_ok)


def check_homography(H: np.ndarray, image_size, config: RegistrationConfig,
                     visible_px: np.ndarray, soft_distance: bool = False
                     ) -> tuple[str, Camera | None, float, float]:
    """The plausibility checks of a court→image homography and the camera it implies.

    Returns ``(reason, camera, floor distance cm, camera ms)``; ``reason`` is empty and
    ``camera`` set when every check passes (with ``soft_distance``, the floor distance need
    only stay below ``max_evidence_distance_cm``). ``visible_px`` (N, 2) are pixels known to
    show the floor.
    """
    distance = plausibility_distance_cm(normalized_homography(np.linalg.inv(H)), image_size)
    high = max(config.max_evidence_distance_cm, config.max_distance_cm) if soft_distance \
        else config.max_distance_cm
    if distance > high or (not soft_distance and distance < config.min_distance_cm):
        return (f"implausible homography: (W/4, H/2) and (3W/4, H/2) are {distance:.0f} cm "
                f"apart on the floor, outside [{config.min_distance_cm:.0f}, {high:.0f}] cm",
                None, distance, 0.0)
    t0 = time.perf_counter()
    try:
        camera = homography_to_camera(H, image_size, visible_px=visible_px)
    except KalicalibError as exc:
        return f"camera: {exc}", None, distance, 0.0
    camera_ms = 1e3 * (time.perf_counter() - t0)
    if not centre_in_box(camera.C, config.camera_box_cm):
        x, y, z = camera.C
        return (f"implausible camera: centre ({x:.0f}, {y:.0f}, {z:.0f}) cm outside "
                f"camera_box_cm", None, distance, camera_ms)
    fov = float(np.degrees(2 * np.arctan2(image_size[0] / 2, camera.K[0, 0])))
    if fov > config.max_horizontal_fov_deg:
        return (f"implausible camera: focal length {camera.K[0, 0]:.0f} px, a {fov:.0f}° "
                f"horizontal field of view (at most {config.max_horizontal_fov_deg:g}°)",
                None, distance, camera_ms)
    return "", camera, distance, camera_ms
