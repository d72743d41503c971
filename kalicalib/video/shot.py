"""One camera centre per shot; per frame only pan, tilt, roll and focal length, smoothed.

A broadcast camera turns and zooms on a fixed head: within a shot ``P_t = K_t R_t [I | −C]``
with one centre C, square pixels and the principal point at the image centre. C is fitted to
the shot's keyframes jointly (robust least squares); then each frame's floor homography
gives ``K_t R_t ∝ H_t A(C)⁻¹`` in closed form (H&Z §8.4.2: A maps court (x, y, 1) to the
ray X − C), its rotation (relative to the shot's first frame, as a rotation vector) and log
focal length are smoothed — offline by a Rauch–Tung–Striebel smoother (a forward Kalman
filter and a backward pass), online by the forward filter alone with a bounded lag.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..camera import Camera
from ..errors import DegenerateGeometryError, KalicalibError, check_config
from ..homography import _nearest_rotation, homography_to_camera
from .anchor import _to_court, _to_court_many, frame_grid_px


@dataclass(frozen=True)
class ShotConfig:
    centre_loss_px: float = 2.0  # soft-L1 scale of the joint centre fit
    measurement_deg: float = 0.03  # per-frame noise of the fused rotation …
    measurement_log_focal: float = 0.0008  # … and of log focal length
    acceleration_deg: float = 0.03  # the head's angular acceleration per frame² (1 σ)
    acceleration_log_focal: float = 0.0008  # zoom acceleration per frame² (1 σ)
    lag_frames: int = 8  # online mode: frames of look-ahead before a frame is output
    freeze_after_keyframes: int = 5  # online mode: the centre stops moving once this many agree
    tolerance_cm: float = 25.0  # a frame the shot camera misses by more keeps its own camera

    def __post_init__(self):
        check_config([(self.measurement_deg > 0 and self.acceleration_deg > 0,
                       "noise levels must be > 0"),
                      (self.lag_frames >= 0, f"lag_frames must be ≥ 0, got {self.lag_frames}")],
                     "ShotConfig")


def principal_point_px(image_size: tuple[int, int]) -> np.ndarray:
    return np.array([(image_size[0] - 1) / 2, (image_size[1] - 1) / 2])


def _ray_matrix(C: np.ndarray) -> np.ndarray:
    """A with A (x, y, 1)ᵀ = (x, y, 0) − C: court floor point → ray from the centre."""
    return np.array([[1.0, 0, -C[0]], [0, 1.0, -C[1]], [0, 0, -C[2]]])


def rotation_and_focal(H: np.ndarray, C: np.ndarray, image_size) -> tuple[np.ndarray, float]:
    """(R, f px) of the square-pixel, centred camera at ``C`` nearest to floor homography H."""
    Rs, fs = rotations_and_focals(H[None], C, image_size)
    return Rs[0], float(fs[0])


def rotations_and_focals(Hs: np.ndarray, C: np.ndarray, image_size
                         ) -> tuple[np.ndarray, np.ndarray]:
    """((F, 3, 3) R, (F,) f px) for (F, 3, 3) floor homographies, all at centre ``C``.

    ``T_pp⁻¹ H A⁻¹ = s diag(f, f, 1) R``: the rows' norms give f, the nearest rotation R;
    then :func:`_align` fits both to H's floor grid.
    """
    Hs = np.asarray(Hs, float)
    cx, cy = principal_point_px(image_size)
    to_centred = np.array([[1.0, 0, -cx], [0, 1.0, -cy], [0, 0, 1.0]])
    M = to_centred @ Hs @ np.linalg.inv(_ray_matrix(C))
    norms = np.linalg.norm(M, axis=2)
    if (norms[:, 2] < 1e-12).any():
        raise DegenerateGeometryError("shot camera: a homography has no finite focal length")
    f = 0.5 * (norms[:, 0] + norms[:, 1]) / norms[:, 2]
    M = M / norms[:, 2, None, None]
    M[:, :2] /= f[:, None, None]
    # H is known up to scale, sign included: det R = +1 fixes it
    M *= np.where(np.linalg.det(M) < 0, -1.0, 1.0)[:, None, None]
    return _align(Hs, C, image_size, _nearest_rotation(M), f)


def _align(Hs, C, image_size, R0, f0, iterations: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Newton on each frame's (rotation, log f) so the camera reprojects its H's floor
    grid best (the closed form above is exact only for an H the centre explains exactly).
    A frame with fewer than 3 grid points on the floor, or whose normal equations are
    singular or not finite (a degenerate homography), keeps its last estimate."""
    px, pp = frame_grid_px(image_size, (4, 3)), principal_point_px(image_size)
    court = _to_court_many(Hs, px)  # (F, N, 2)
    ok = np.isfinite(court).all(axis=2)
    solvable = ok.sum(axis=1) >= 3
    X = np.concatenate([np.where(ok[..., None], court, 0.0), np.zeros(ok.shape + (1,))], 2)
    weight = np.repeat(ok, 2, axis=1)[:, None, :].astype(float)  # (F, 1, 2N)
    x = np.column_stack([np.zeros((len(Hs), 3)), np.log(f0)])
    probes = np.vstack([np.zeros(4), 1e-6 * np.eye(4)])  # x and its 4 finite differences

    def residuals(xs):  # (F, 5, 4) parameter sets → (F, 5, 2N), one rotation call
        Rs = Rotation.from_rotvec(xs[..., :3].reshape(-1, 3)).as_matrix().reshape(
            xs.shape[:2] + (3, 3)) @ R0[:, None]
        Xc = np.einsum("fkij,fnj->fkni", Rs, X - C)
        proj = np.exp(xs[..., 3])[..., None, None] * Xc[..., :2] / np.maximum(
            Xc[..., 2:3], 1e-6)
        return (proj + pp - px).reshape(xs.shape[:2] + (-1,)) * weight

    for _ in range(iterations):
        r = residuals(x[:, None] + probes)
        J = np.swapaxes((r[:, 1:] - r[:, :1]) / 1e-6, 1, 2)  # (F, 2N, 4)
        JtJ = np.swapaxes(J, 1, 2) @ J
        good = solvable & np.isfinite(JtJ).all(axis=(1, 2))
        good[good] = np.linalg.matrix_rank(JtJ[good]) == 4
        JtJ[~good] = np.eye(4)
        step = np.linalg.solve(JtJ, np.swapaxes(J, 1, 2) @ r[:, 0, :, None])[..., 0]
        x = x - np.where(good[:, None], np.nan_to_num(step), 0.0)
    return Rotation.from_rotvec(x[:, :3]).as_matrix() @ R0, np.exp(x[:, 3])


def shot_camera(R: np.ndarray, f: float, C: np.ndarray, image_size) -> Camera:
    cx, cy = principal_point_px(image_size)
    K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    return Camera(K=K, R=R, T=-R @ C, image_size=image_size)


def fit_centre(homographies: list[np.ndarray], weights, image_size,
               config_scale: float = 2.0) -> np.ndarray:
    """One camera centre (3,) cm for keyframe floor homographies of one fixed-head camera.

    Starts from the median of the keyframes' own floor-exact cameras; then C and every
    keyframe's rotation and focal length are fitted to the keyframes' floor pixels (soft-L1).
    Raises KalicalibError when no keyframe gives a camera.
    """
    if not homographies:
        raise DegenerateGeometryError("shot: no keyframe")
    starts = []
    for H in homographies:
        try:
            starts.append(homography_to_camera(H, image_size).C)
        except KalicalibError:
            starts.append(np.full(3, np.nan))
    starts = np.array(starts)
    good = np.isfinite(starts).all(axis=1)
    if not good.any():
        raise DegenerateGeometryError("shot: no keyframe homography gives a camera")
    C0 = np.median(starts[good], axis=0)
    if len(homographies) < 2:
        return C0
    px = frame_grid_px(image_size, (4, 3))
    Xs, uvs, owner, sws, x0 = [], [], [], [], [C0]
    for i, (H, w) in enumerate(zip(homographies, weights)):
        court = _to_court(H, px)
        ok = np.isfinite(court).all(axis=1)
        R, f = rotation_and_focal(H, C0, image_size)
        Xs.append(np.column_stack([court[ok], np.zeros(ok.sum())]))
        uvs.append(px[ok])
        owner += [i] * int(ok.sum())
        sws += [np.sqrt(max(w, 1e-3))] * int(ok.sum())
        x0.append(np.r_[Rotation.from_matrix(R).as_rotvec(), np.log(f)])
    X, uv, owner = np.concatenate(Xs), np.concatenate(uvs), np.asarray(owner)
    sw, pp, n = np.asarray(sws)[:, None], principal_point_px(image_size), len(homographies)

    def residuals(x):
        per = x[3:].reshape(n, 4)
        Rs = Rotation.from_rotvec(per[:, :3]).as_matrix()[owner]  # (N, 3, 3)
        Xc = np.einsum("nij,nj->ni", Rs, X - x[:3])
        proj = np.exp(per[owner, 3])[:, None] * Xc[:, :2] / np.maximum(Xc[:, 2:3], 1e-6) + pp
        return (sw * (proj - uv)).ravel()

    sparsity = np.zeros((2 * len(X), 3 + 4 * n), bool)  # C, and each keyframe's own 4
    sparsity[:, :3] = True
    rows = np.arange(len(X))
    for j in range(4):
        sparsity[2 * rows, 3 + 4 * owner + j] = True
        sparsity[2 * rows + 1, 3 + 4 * owner + j] = True
    fit = least_squares(residuals, np.concatenate(x0), loss="soft_l1", f_scale=config_scale,
                        x_scale="jac", max_nfev=100, jac_sparsity=sparsity)
    C = fit.x[:3]
    return C if np.isfinite(C).all() and C[2] < 0 else C0


def to_parameters(Rs: list[np.ndarray], fs, R_ref: np.ndarray) -> np.ndarray:
    """(n, 4): rotation vector of R_t R_refᵀ (rad) and log focal length."""
    rot = Rotation.from_matrix(np.stack(Rs) @ R_ref.T).as_rotvec()
    return np.column_stack([rot, np.log(np.asarray(fs, float))])


def from_parameters(params: np.ndarray, R_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`to_parameters`: ((n, 3, 3) rotations, (n,) focal lengths)."""
    return Rotation.from_rotvec(params[:, :3]).as_matrix() @ R_ref, np.exp(params[:, 3])


def _noise(config: ShotConfig) -> tuple[np.ndarray, np.ndarray]:
    d = np.deg2rad
    q = np.array([d(config.acceleration_deg)] * 3 + [config.acceleration_log_focal]) ** 2
    r = np.array([d(config.measurement_deg)] * 3 + [config.measurement_log_focal]) ** 2
    return q, r


class ConstantVelocityFilter:
    """Kalman filter, one constant-velocity model per parameter (dt = 1 frame).

    ``update(z)`` takes an (D,) measurement (NaN: none this frame) and returns the filtered
    (D,) value; ``history`` keeps what the backward pass of :func:`smooth` needs.
    """

    F = np.array([[1.0, 1.0], [0.0, 1.0]])

    def __init__(self, q: np.ndarray, r: np.ndarray, keep_history: bool = False):
        self.q, self.r = q, r
        self.Q = q[:, None, None] * np.array([[0.25, 0.5], [0.5, 1.0]])
        self.x = None  # (D, 2)
        self.P = None  # (D, 2, 2)
        self.history = [] if keep_history else None

    def update(self, z: np.ndarray) -> np.ndarray:
        if self.x is None:
            self.x = np.column_stack([z, np.zeros_like(z)])
            self.P = np.stack([np.diag([ri, 100 * qi]) for ri, qi in zip(self.r, self.q)])
            x_pred, P_pred = self.x.copy(), self.P.copy()
        else:
            x_pred = self.x @ self.F.T
            P_pred = self.F @ self.P @ self.F.T + self.Q
            self.x, self.P = x_pred.copy(), P_pred.copy()
            seen = np.isfinite(z)
            S = P_pred[:, 0, 0] + self.r
            K = P_pred[:, :, 0] / S[:, None]  # (D, 2)
            innovation = np.where(seen, z - x_pred[:, 0], 0.0)
            self.x = x_pred + K * innovation[:, None] * seen[:, None]
            I_KH = np.eye(2)[None] - K[:, :, None] * np.array([1.0, 0.0])[None, None, :]
            self.P = np.where(seen[:, None, None], I_KH @ P_pred, P_pred)
        if self.history is not None:
            self.history.append((self.x.copy(), self.P.copy(), x_pred, P_pred))
        return self.x[:, 0].copy()


def smooth(params: np.ndarray, config: ShotConfig = ShotConfig()) -> np.ndarray:
    """Offline two-pass (Rauch–Tung–Striebel) smoothing of (n, D) parameters; NaN rows are
    gaps filled by the model."""
    return _smooth_with(params, *_noise(config))


def _smooth_with(params: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    kf = ConstantVelocityFilter(q, r, keep_history=True)
    for z in params:
        kf.update(z)
    xs = [h[0] for h in kf.history]
    Ps = [h[1] for h in kf.history]
    out = [xs[-1]]
    x_next, P_next = xs[-1], Ps[-1]
    for t in range(len(params) - 2, -1, -1):
        x_pred, P_pred = kf.history[t + 1][2], kf.history[t + 1][3]
        G = Ps[t] @ kf.F.T @ np.linalg.inv(P_pred)
        x_s = xs[t] + (G @ (x_next - x_pred)[:, :, None])[:, :, 0]
        P_s = Ps[t] + G @ (P_next - P_pred) @ np.transpose(G, (0, 2, 1))
        out.append(x_s)
        x_next, P_next = x_s, P_s
    return np.stack(out[::-1])[:, :, 0]


def smooth_homographies(Hs: list[np.ndarray], image_size, measurement_cm: float = 20.0,
                        acceleration_cm: float = 2.0) -> list[np.ndarray]:
    """The baseline the shot camera is measured against: smooth homographies directly.

    Each H is represented by the court positions (cm) of four image points (the corners of
    the lower 60 % of the image); those 8 numbers are smoothed with the same two-pass
    constant-velocity smoother and H is rebuilt from them.
    """
    px = frame_grid_px(image_size, (2, 2)).astype(np.float32)
    corners = np.stack([_to_court(H, px).ravel() for H in Hs])
    q, r = np.full(8, acceleration_cm ** 2), np.full(8, measurement_cm ** 2)
    smoothed = _smooth_with(corners, q, r) if np.isfinite(corners).all() else corners
    return [cv2.getPerspectiveTransform(c.reshape(4, 2).astype(np.float32), px)
            for c in smoothed]
