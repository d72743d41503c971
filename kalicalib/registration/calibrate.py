"""Floor homography + image evidence → the full camera K, R, T with each parameter's provenance.

A floor homography fixes 8 of a square-pixel camera's 9 parameters
(:class:`~kalicalib.homography.PlanarCameras`); the ninth — where the principal point sits on
its line — needs something else:

- ``centre`` / a given point (full broadcast frames): the floor-exact member whose principal
  point is nearest it (optionally, ``joint_refinement``: the point held exactly, f in closed
  form by :func:`~kalicalib.homography.focal_from_homography`, then f, R, C refined);
- ``free`` (challenge-style crops, principal point anywhere): points off the floor choose the
  member, which leaves the floor — and so the official metric — untouched: the rim keypoints
  (optional, weighted by their scores), then the painted backboard frames and rims of the
  image (:mod:`.backboards`), finished by one fit of the whole camera to them and the floor's
  lines (:mod:`.camerafit`). Without them, or when they disagree, the documented assumption:
  the principal point nearest the image centre.

Every estimate records its source and, where the solver gives one, a standard error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..camera import Camera
from ..challenge import CHALLENGE_SIZE
from ..errors import DegenerateGeometryError, InputError, KalicalibError, check_config
from ..homography import PlanarCameras, focal_from_homography, pose_from_homography
from .backboards import finish, scan
from .camerafit import covariance, refine_fixed
from .refine import LineSearch

PRINCIPAL_POINT_MODES = ("auto", "centre", "free")


@dataclass(frozen=True)
class CameraConfig:
    """How the camera beyond the floor homography is estimated.

    Attributes:
        principal_point: ``"auto"`` (``free`` for 960×540 images — the challenge's crops,
            whose principal points lie anywhere — ``centre`` for every other size, i.e. full
            frames), ``"centre"``, ``"free"``, or ``(u, v)`` px of the original image.
        rim_keypoints: in ``free`` mode, fit the principal point to the rim keypoints
            (weighted by their scores). Off by default: the bundled model's rim keypoints
            are 21 px (median, at 960 wide) from the true rims, and on 48 crops of real
            poses they moved the principal point further from the truth than the centre
            assumption (median 140 vs 90 px); exact rims bring it to 11.5 px.
        backboards: in ``free`` mode, align the painted backboards and rims of the image
            (:mod:`.offfloor`; held-out crops with a rim, all defaults: 90 → 27 px median for
            the first bundled model, 88 → 20 px for the oracle).
        min_rim_score: rim keypoints below this peak probability are not used.
        max_rim_residual_px: a rim keypoint further than this (at 960 wide) from every
            camera of the family disagrees with the floor and is not used.
        min_evidence_gain: the off-floor image evidence must beat the rim-keypoint (or
            assumed) camera's by this share of aligned samples to replace it, unless that
            camera is itself aligned by ``finish_aligned_above`` (a share; above 1: never):
            then the evidence is in view and real, and the scan's best member is finished on it.
        prior_per_1000px: alignment docked per 1000 px of principal-point move (a weak
            prior toward the starting point against chance alignments far away).
        search_px: how far from the centre assumption the principal point is searched; on
            the 260 public real views the assumption is at most 429 px off (median 138).
        joint_refinement: with a known principal point, hold it exactly and refine f, R, C
            jointly on the floor keypoints and line samples after the closed form. Off by
            default: on 30 hold-out full frames it moved the floor (official metric median
            0.35 → 0.58 cm) and the camera centre (3.4 → 5.9 cm) away from the truth,
            against the floor-exact camera whose principal point is nearest the given one.
        joint_backboards: in ``free`` mode, once the backboards chose the member, fit the
            whole camera to them and the floor's line samples together
            (:func:`.camerafit.fit_free`: they may then correct the floor where its own lines
            pin it weakly) and keep the member nearest that fit's principal point, so the
            floor stays exact; on the 25 pool crops with a rim, bundled model: principal
            point 20.0 → 16.4 px, focal 0.61 → 0.53 % (held-out: 34.6 → 32.4 px, 0.94 →
            0.84 %; docs/MODEL.md).
    """

    principal_point: str | tuple = "auto"
    rim_keypoints: bool = False
    backboards: bool = True
    min_rim_score: float = 0.5
    max_rim_residual_px: float = 12.0
    min_evidence_gain: float = 0.1
    finish_aligned_above: float = 0.5
    prior_per_1000px: float = 0.1
    search_px: float = 500.0
    joint_refinement: bool = False
    joint_backboards: bool = True

    def __post_init__(self):
        pp = self.principal_point
        fixed = not isinstance(pp, str) and np.shape(pp) == (2,) and np.all(np.isfinite(pp))
        check_config([
            (pp in PRINCIPAL_POINT_MODES or fixed,
             f"principal_point must be one of {PRINCIPAL_POINT_MODES} or (u, v), got {pp!r}"),
            (0 <= self.min_rim_score <= 1, f"min_rim_score must be in [0, 1], got "
                                           f"{self.min_rim_score}"),
            (self.max_rim_residual_px > 0, f"max_rim_residual_px must be positive, got "
                                           f"{self.max_rim_residual_px}"),
            (self.finish_aligned_above >= 0, f"finish_aligned_above must be ≥ 0, got "
                                             f"{self.finish_aligned_above}"),
        ], "camera config")


def parse_principal_point(text: str) -> str | tuple[float, float]:
    """``"centre"``, ``"free"``, ``"auto"`` or ``"U,V"`` (px) → a ``principal_point`` value."""
    if text in PRINCIPAL_POINT_MODES:
        return text
    try:
        u, v = (float(s) for s in text.split(","))
    except ValueError:
        raise InputError(f"--principal-point: expected centre, free, auto or U,V in px, got "
                         f"{text!r}") from None
    if not (np.isfinite(u) and np.isfinite(v)):
        raise InputError(f"--principal-point: U,V must be finite, got {text!r}")
    return (u, v)


def resolve_mode(principal_point, image_size) -> str | np.ndarray:
    """``"free"`` or a (2,) fixed principal point px for an image of ``image_size``."""
    if isinstance(principal_point, str):
        if principal_point == "auto":
            principal_point = "free" if tuple(image_size) == CHALLENGE_SIZE else "centre"
        if principal_point == "free":
            return "free"
        w, h = image_size
        return np.array([(w - 1) / 2, (h - 1) / 2])
    return np.asarray(principal_point, float)


@dataclass
class Observations:
    """What the camera is fitted to, in pixels of the original image.

    ``floor_cm`` (N, 2) / ``floor_px`` (N, 2): the homography's inlier keypoints;
    ``rims_cm`` (R, 3) / ``rims_px`` (R, 2) / ``rim_scores`` (R,): detected rim keypoints;
    ``lines_cm`` (M, 2) / ``lines_px`` (M, 2) / ``lines_normal`` (M, 2): painted-line samples
    and the ridge found for each along its unit image normal (from the line refinement).
    With lens distortion, floor and line pixels are undistorted (as the homography), rim
    pixels are as detected.
    """

    floor_cm: np.ndarray
    floor_px: np.ndarray
    rims_cm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rims_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    rim_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lines_cm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    lines_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    lines_normal: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


def _entry(value, source: str, std=None) -> dict:
    as_list = (lambda x: np.asarray(x, float).round(6).tolist())
    return {"value": as_list(value), "source": source,
            "std": None if std is None else as_list(std)}


def estimate_camera(H: np.ndarray, image_size, obs: Observations,
                    config: CameraConfig = CameraConfig(),
                    search: LineSearch | None = None, k1: float = 0.0,
                    camera_box_cm=None, scan_near_px=None) -> tuple[Camera, dict]:
    """The camera of a floor homography, by ``config.principal_point`` → (camera, provenance).

    Args:
        H: (3, 3) court cm → image px floor homography (pinhole, distortion removed).
        image_size: (W, H) px.
        obs: the keypoints and line samples the homography was fitted to.
        search: the ridge search of the image (:class:`.refine.LineSearch`); with it,
            ``free`` mode also aligns the painted backboards and rims (:mod:`.offfloor`).
        k1: the lens's radial distortion (``H`` and ``obs`` are already undistorted); the
            camera carries it, and the backboards are scored through it.
        camera_box_cm: ((x0, x1), (y0, y1), (z0, z1)) the camera centre must lie in, or None.
        scan_near_px: (2,) a principal point px the backboards already gave (before the lens
            was known): ``free`` mode then scores the member nearest it alone, and aligns it.
    Returns:
        the camera and a provenance mapping ``{"focal_px", "principal_point_px",
        "camera_centre_cm"}``, each ``{"value", "source", "std"}``.
    Raises:
        DegenerateGeometryError: no camera above the floor fits ``H``.
    """
    mode = resolve_mode(config.principal_point, image_size)
    family = PlanarCameras(H, image_size, obs.floor_px if len(obs.floor_px) else None)
    if isinstance(mode, str):
        return _free(family, obs, config, search, camera_box_cm, k1, scan_near_px)
    camera, provenance = _fixed(family, mode, obs, config)
    return with_k1(camera, k1), provenance


def with_k1(camera: Camera, k1: float) -> Camera:
    """``camera`` with radial distortion k1 (the other coefficients zero)."""
    if not k1:
        return camera
    return Camera.built(camera.K, camera.R, camera.T, camera.image_size,
                        np.array([k1, 0, 0, 0, 0.0]))


def _fixed(family: PlanarCameras, pp: np.ndarray, obs: Observations, config: CameraConfig):
    """The principal point is known: by default the floor-exact member nearest it (the
    official metric unchanged); with ``joint_refinement`` exactly it, f in closed form, then
    f, R, C refined."""
    centred = np.allclose(pp, [(family.image_size[0] - 1) / 2, (family.image_size[1] - 1) / 2])
    pp_source = "assumed: the image centre" if centred else "given by the user"
    nearest = family.camera(family.nearest(pp))
    moved = float(np.linalg.norm(nearest.K[:2, 2] - pp))
    floor_exact = (nearest, {
        "focal_px": _entry(nearest.K[0, 0], "estimated: floor homography"),
        "principal_point_px": _entry(nearest.K[:2, 2], f"{pp_source}, held at the floor-exact "
                                                       f"camera nearest it ({moved:.1f} px away)"),
        "camera_centre_cm": _entry(nearest.C, "estimated: floor homography")})
    if not config.joint_refinement:
        return floor_exact
    try:
        f0 = focal_from_homography(family.H, pp)
        K0 = np.array([[f0, 0, pp[0]], [0, f0, pp[1]], [0, 0, 1.0]])
        camera = pose_from_homography(family.H, K0, family.image_size, family.visible_px)
    except KalicalibError:  # the floor does not fit this principal point at all
        return floor_exact
    std_f, std_C, how = None, None, "closed form"
    if len(obs.floor_px) + len(obs.lines_px) >= 6:
        camera, std_f, std_C = refine_fixed(camera, obs)
        how = "closed form + joint refinement on the floor keypoints and line samples"
    return camera, {
        "focal_px": _entry(camera.K[0, 0], f"estimated: floor homography ({how})", std_f),
        "principal_point_px": _entry(camera.K[:2, 2], pp_source),
        "camera_centre_cm": _entry(camera.C, "estimated: floor homography", std_C)}


def _free(family: PlanarCameras, obs: Observations, config: CameraConfig, search, box,
          k1: float, scan_near_px=None) -> tuple[Camera, dict]:
    t_centre = family.nearest()
    assumption = "assumed: nearest the image centre on the floor's principal-point line"
    t, source, std_t = t_centre, f"{assumption} (nothing off the floor used)", None
    if config.rim_keypoints:
        t, source, std_t = _from_rims(family, obs, config, t_centre, assumption, k1)
    found = None
    if config.backboards and search is not None:
        near = None if scan_near_px is None else family.nearest(scan_near_px)
        found = scan(family, search, t, config, box, k1, near)
        if found is None and source.endswith("(nothing off the floor used)"):
            source = f"{assumption} (no backboard or rim aligned in view)"
    if found is None:
        return _released(family, t, source, std_t, k1)
    chosen = family.camera(found.t)
    best_t, std, joint, after = finish(family, found, chosen, box,
                                       obs if config.joint_backboards else None)
    line = (f"estimated: the backboard and rim lines of the image (alignment "
            f"{found.base:.2f} → {after:.2f})")
    if joint is not None:
        return _from_joint(family, *joint, f"{line}, then the whole camera on them and the "
                                           f"floor's lines")
    return _released(family, best_t, line, std, k1, chosen if best_t == found.t else None)


def _released(family: PlanarCameras, t: float, source: str, std_t, k1: float,
              camera: Camera | None = None):
    """The member at ``t`` (``camera``, when already built) with k1, its provenance, σ
    propagated from σ_t along the line."""
    camera = family.camera(t) if camera is None else camera
    std_pp = std_f = None
    if std_t is not None:  # first-order propagation along the line
        dt = 1e-4 * (family.hi - family.lo)
        ta, tb = max(t - dt, family.lo + dt), min(t + dt, family.hi - dt)
        a, b = family.intrinsics([ta, tb])
        std_pp = np.abs(b[:2, 2] - a[:2, 2]) / (tb - ta) * std_t
        std_f = abs(b[0, 0] - a[0, 0]) / (tb - ta) * std_t
    return with_k1(camera, k1), {
        "focal_px": _entry(camera.K[0, 0], "estimated: floor homography and " + (
            "the assumed principal point" if source.startswith("assumed")
            else "the principal point"), std_f),
        "principal_point_px": _entry(camera.K[:2, 2], source, std_pp),
        "camera_centre_cm": _entry(camera.C, "estimated: floor homography and the principal "
                                             "point")}


def _from_joint(family: PlanarCameras, fitted: Camera, cov, source: str):
    """The floor-exact member nearest the principal point of :func:`.camerafit.fit_free`'s
    camera (its square pixels would cost the floor what the real cameras' aspect and skew
    give it), σ from the fit's covariance."""
    camera = family.camera(family.nearest(fitted.K[:2, 2]))
    moved = float(np.linalg.norm(camera.K[:2, 2] - fitted.K[:2, 2]))
    std = (lambda i: None) if cov is None else (lambda i: np.sqrt(np.diag(cov)[i]))
    return camera, {
        "focal_px": _entry(camera.K[0, 0], "estimated: floor homography and the principal point",
                           None if cov is None else camera.K[0, 0] * std(0)),
        "principal_point_px": _entry(camera.K[:2, 2], f"{source} (held at the floor-exact camera "
                                                      f"nearest it, {moved:.1f} px away)",
                                     std(slice(1, 3))),
        "camera_centre_cm": _entry(camera.C, "estimated: floor homography and the principal "
                                             "point", std(slice(6, 9)))}


def _rim_residuals(family: PlanarCameras, t: float, X: np.ndarray, px: np.ndarray,
                   w: np.ndarray, k1: float) -> np.ndarray:
    try:
        uv, ok = with_k1(family.camera(t), k1).world_to_image(X)  # rims are as detected
    except DegenerateGeometryError:
        return np.full(2 * len(X), 1e6)
    d = np.where(ok[:, None], uv - px, 1e6)
    return (w[:, None] * d).ravel()


def _from_rims(family, obs, config, t_centre, assumption, k1):
    """t fitted to the rim keypoints (1-D least squares along the family), with its σ."""
    use = np.isfinite(obs.rims_px).all(1) & (obs.rim_scores >= config.min_rim_score)
    if not use.any():
        return t_centre, f"{assumption} (no rim in view)", None
    X, px, w = obs.rims_cm[use], obs.rims_px[use], np.sqrt(obs.rim_scores[use])
    scale = family.image_size[0] / CHALLENGE_SIZE[0]
    margin = 1e-3 * (family.hi - family.lo)
    ts = np.linspace(family.lo + margin, family.hi - margin, 201)
    costs = [np.sum(_rim_residuals(family, t, X, px, w, k1) ** 2) for t in ts]
    k = int(np.argmin(costs))
    lo, hi = ts[max(k - 1, 0)], ts[min(k + 1, len(ts) - 1)]
    fit = least_squares(lambda p: _rim_residuals(family, float(p[0]), X, px, w, k1), [ts[k]],
                        bounds=([lo], [hi + 1e-12]), method="trf")
    t = float(fit.x[0])
    worst = float(np.max(np.linalg.norm(fit.fun.reshape(-1, 2) / w[:, None], axis=1))) / scale
    if worst > config.max_rim_residual_px:
        return t_centre, (f"{assumption} (the rim keypoints disagree with the floor by "
                          f"{worst:.0f} px)"), None
    cov = covariance(fit.jac, fit.fun, 1)
    std = None if cov is None else float(np.sqrt(cov[0, 0]))
    return t, f"estimated: {int(use.sum())} rim keypoint(s) off the floor", std
