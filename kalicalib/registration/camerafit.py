"""Least-squares fits of the whole square-pixel camera (f, principal point, R, C) to image evidence.

- :func:`refine_fixed`: the principal point held (a full frame's centre or a given point);
  f, R, C on the floor keypoints and the line samples (trf, soft-L1).
- :func:`fit_free`: everything free, on the floor's line samples and the ridges of the
  backboards and rims (:class:`~.offfloor.OffFloor`). A floor homography leaves one parameter
  of the camera open and the backboard scan picks it; inside this fit the backboards may also
  correct the floor where its own lines pin it down weakly (a tight crop sees few lines), which
  moves the principal point they imply. (:mod:`.calibrate` then keeps the floor-exact camera
  nearest that point: square pixels cannot hold the real cameras' floors exactly.)

The residual of a sample is its projection's distance along the line's image normal to the
ridge found for it (point-to-line, as :mod:`.linefit`); Gauss–Newton with Huber weights (H&Z
§A6.8, iteratively reweighted), the Jacobian analytic (H&Z §A6.2: rotation as a left
increment, ∂(R(X − C))/∂ω = −[R(X − C)]ₓ).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..camera import Camera
from ..challenge import CHALLENGE_SIZE

MIN_LINE_SAMPLES = 20  # fit_free needs the floor's own evidence beside the backboards
MAX_FLOOR_MOVE_PX = 1.0  # fit_free is refused when it moves the floor's line samples more (rms)
HUBER_PX = 1.0
CONVERGED_PX = 0.01


def _project_params(params: np.ndarray, pp: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(N, 2) px of world points (N, 3) for params (log f, rotation vector (3), centre (3))."""
    R, _ = cv2.Rodrigues(params[1:4])
    Xc = (X - params[4:7]) @ R.T
    return np.exp(params[0]) * Xc[:, :2] / Xc[:, 2:3] + pp


def refine_fixed(camera: Camera, obs, soft_px: float = 1.0):
    """Joint least squares of f, R, C with the principal point held → (camera, σ_f, σ_C).

    ``obs``: the :class:`~.calibrate.Observations` (floor keypoints, line samples).
    """
    scale = camera.image_size[0] / CHALLENGE_SIZE[0]
    pp = camera.K[:2, 2]
    floor = np.column_stack([obs.floor_cm, np.zeros(len(obs.floor_cm))])
    lines = np.column_stack([obs.lines_cm, np.zeros(len(obs.lines_cm))])
    # the line samples are the precise evidence; keypoints (8 px heatmap cells) a weak prior
    w_kp = 1.0 if len(lines) == 0 else np.sqrt(0.05 * len(lines) / max(len(floor), 1))

    def residuals(p):
        r = [w_kp * (_project_params(p, pp, floor) - obs.floor_px).ravel() / scale]
        if len(lines):
            d = _project_params(p, pp, lines) - obs.lines_px
            r.append(np.sum(d * obs.lines_normal, axis=1) / scale)
        return np.concatenate(r)

    p0 = np.concatenate([[np.log(camera.K[0, 0])], cv2.Rodrigues(camera.R)[0].ravel(), camera.C])
    fit = least_squares(residuals, p0, loss="soft_l1", f_scale=soft_px, method="trf",
                        x_scale=np.r_[1e-2, 1e-3, 1e-3, 1e-3, 10.0, 10.0, 10.0], max_nfev=50)
    R, _ = cv2.Rodrigues(fit.x[1:4])
    f = float(np.exp(fit.x[0]))
    K = np.array([[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1.0]])
    refined = Camera(K=K, R=R, T=-R @ fit.x[4:7], image_size=camera.image_size)
    if refined.C[2] >= 0 or not np.isfinite(fit.cost):
        return camera, None, None
    cov = covariance(fit.jac, fit.fun, len(p0))
    if cov is None:
        return refined, None, None
    return refined, f * np.sqrt(cov[0, 0]), np.sqrt(np.diag(cov)[4:7])


def covariance(J: np.ndarray, r: np.ndarray, n: int) -> np.ndarray | None:
    """Gauss–Newton covariance s² (JᵀJ)⁻¹ of a least-squares fit, or None if singular."""
    dof = len(r) - n
    if dof <= 0:
        return None
    try:
        return np.linalg.inv(J.T @ J) * float(r @ r) / dof
    except np.linalg.LinAlgError:
        return None


def project(f: float, pp: np.ndarray, R: np.ndarray, C: np.ndarray, X: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of world points X (N, 3) cm → (uv (N, 2) px; NaN behind the camera,
    depth (N,) cm)."""
    Xc = (X - C) @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = f * Xc[:, :2] / Xc[:, 2:3] + pp
    return np.where(Xc[:, 2:3] > 0, uv, np.nan), Xc[:, 2]


def project_with_jacobian(f: float, pp: np.ndarray, R: np.ndarray, C: np.ndarray,
                          X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pinhole projection of world points X (N, 3) cm → (uv (N, 2) px, depth (N,), ∂u (N, 9),
    ∂v (N, 9)), the derivatives with respect to (log f, u₀, v₀, ω (3), C (3)), ω the left
    increment of R."""
    Xc = (X - C) @ R.T
    z = Xc[:, 2]
    a, b = Xc[:, 0] / z, Xc[:, 1] / z
    fa, fb, fz = f * a, f * b, f / z
    uv = np.column_stack([fa + pp[0], fb + pp[1]])
    Ju, Jv = np.empty((len(X), 9)), np.empty((len(X), 9))
    Ju[:, 0], Ju[:, 1], Ju[:, 2] = fa, 1.0, 0.0
    Jv[:, 0], Jv[:, 1], Jv[:, 2] = fb, 0.0, 1.0
    # ∂u/∂ω = Xc × ∂u/∂Xc with ∂u/∂Xc = (f/z, 0, −f a/z), and likewise v, written out
    Ju[:, 3], Ju[:, 4], Ju[:, 5] = -fa * b, f + fa * a, -fb
    Jv[:, 3], Jv[:, 4], Jv[:, 5] = -f - fb * b, fb * a, fa
    # ∂u/∂C = −(∂u/∂Xc) R
    Ju[:, 6:9] = -fz[:, None] * (R[0][None] - a[:, None] * R[2][None])
    Jv[:, 6:9] = -fz[:, None] * (R[1][None] - b[:, None] * R[2][None])
    return uv, z, Ju, Jv


def fit_free(camera: Camera, lines_cm: np.ndarray, lines_px: np.ndarray,
             lines_normal: np.ndarray, evidence, rounds: int = 4,
             radius_px: float = 3.0) -> tuple[Camera, np.ndarray | None] | None:
    """The whole camera fitted to the floor's line samples and the backboards' ridges.

    Args:
        camera: (pinhole) the start, e.g. the backboard scan's best member of the floor's family.
        lines_cm: (M, 2) floor points of the line samples; ``lines_px`` (M, 2) the ridge found
            for each and ``lines_normal`` (M, 2) its unit image normal (the line refinement's).
        evidence: the image's :class:`~.offfloor.OffFloor`; each round searches the ridge of
            every backboard and rim sample within ±``radius_px`` (at 960 wide) of its
            projection.
    Returns:
        (camera, (9, 9) Gauss–Newton covariance of (log f, u₀, v₀, ω, C) or None: it treats
        the samples as independent, so it is too narrow, see ``calibrate.EVIDENCE_STD_SCALE``),
        or None when too few
        samples find a ridge, the fit leaves the camera below the floor, or it moves the
        floor's line samples by more than ``MAX_FLOOR_MOVE_PX`` rms (the lines' own evidence
        allows no more).
    """
    if len(lines_cm) < MIN_LINE_SAMPLES:
        return None
    scale = camera.image_size[0] / CHALLENGE_SIZE[0]
    f, pp, R, C = float(camera.K[0, 0]), camera.K[:2, 2].astype(float), camera.R, camera.C
    lines = np.column_stack([lines_cm, np.zeros(len(lines_cm))])
    start = project(f, pp, R, C, lines)[0]
    for _ in range(rounds):
        found = evidence.ridge_targets(project(f, pp, R, C, evidence.X)[0], radius_px * scale)
        if found is None:
            return None
        index, targets, normals = found
        uv_l, _, lu, lv = project_with_jacobian(f, pp, R, C, lines)
        uv_b, _, bu, bv = project_with_jacobian(f, pp, R, C, evidence.X[index])
        r = np.concatenate([np.sum((uv_l - lines_px) * lines_normal, axis=1),
                            np.sum((uv_b - targets) * normals, axis=1)]) / scale
        J = np.vstack([lines_normal[:, :1] * lu + lines_normal[:, 1:] * lv,
                       normals[:, :1] * bu + normals[:, 1:] * bv]) / scale
        if not np.all(np.isfinite(r)):
            return None
        w = np.sqrt(np.minimum(1.0, HUBER_PX / np.maximum(np.abs(r), 1e-12)))  # √ IRLS weight
        column = np.linalg.norm(w[:, None] * J, axis=0)
        column[column == 0] = 1.0
        A = w[:, None] * J / column
        try:  # the normal equations of the column-scaled system: 9 × 9, well conditioned
            step = np.linalg.solve(A.T @ A, A.T @ (-w * r)) / column
        except np.linalg.LinAlgError:
            step = np.linalg.lstsq(A, -w * r, rcond=None)[0] / column
        f, pp = f * float(np.exp(step[0])), pp + step[1:3]
        R, C = cv2.Rodrigues(step[3:6])[0] @ R, C + step[6:9]
        if np.median(np.abs(J @ step)) < CONVERGED_PX:
            break
    moved = project(f, pp, R, C, lines)[0] - start
    rms = float(np.sqrt(np.mean(np.sum(moved * moved, axis=1))))
    if not rms <= MAX_FLOOR_MOVE_PX * scale:  # NaN too: a line sample went behind the camera
        return None
    K = np.array([[f, 0, pp[0]], [0, f, pp[1]], [0, 0, 1.0]])
    fitted = Camera.built(K, R, -R @ C, camera.image_size)  # R: a product of rotations
    if fitted.C[2] >= 0:
        return None
    return fitted, covariance(w[:, None] * J, w * r, 9)  # the last round's system


__all__ = ["covariance", "fit_free", "project", "project_with_jacobian", "refine_fixed"]
