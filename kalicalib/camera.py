"""Pinhole camera with OpenCV lens distortion, in the DeepSportRadar conventions.

``P = K [R | T]``; world→camera ``X_c = R X + T``; camera z forward, x right, y down;
centre ``C = -Rᵀ T``. World units are cm and +z points down, so a camera above the floor has
``C[2] < 0``. Pixel coordinates follow OpenCV: ``(u, v)`` = (column, row), the centre of
pixel (i, j) at integer coordinates (j, i). Distortion ``kc = (k1, k2, p1, p2, k3)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .errors import DegenerateGeometryError, InputError, as_array

_ROTATION_TOL = 1e-4
_MIN_DISTORTION_SLOPE = 0.25
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def _rotation_error(R: np.ndarray) -> float:
    return float(max(np.abs(R @ R.T - np.eye(3)).max(), abs(np.linalg.det(R) - 1.0)))


@dataclass(frozen=True)
class Camera:
    """A calibrated camera.

    Args:
        K: (3, 3) intrinsics, ``K[2, 2] == 1``, positive focal lengths.
        R: (3, 3) world→camera rotation, proper (det +1).
        T: (3,) world→camera translation, cm.
        kc: (5,) OpenCV distortion (k1, k2, p1, p2, k3); zeros = none.
        image_size: (width, height) in px the intrinsics refer to, or None.
    """

    K: np.ndarray
    R: np.ndarray
    T: np.ndarray
    kc: np.ndarray = field(default_factory=lambda: np.zeros(5))
    image_size: tuple[int, int] | None = None

    def __post_init__(self):
        K = as_array(self.K, (3, 3), "K")
        if abs(K[2, 2]) < 1e-12 or np.any(K[2, :2] != 0):
            raise InputError(f"K: last row must be [0, 0, k] with k != 0, got {K[2].tolist()}")
        K = K / K[2, 2]
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"K: focal lengths must be positive, got fx={K[0,0]:g} fy={K[1,1]:g}")
        R = as_array(self.R, (3, 3), "R")
        if _rotation_error(R) > _ROTATION_TOL:
            raise InputError(f"R: not a proper rotation (error {_rotation_error(R):.2e})")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "T", as_array(self.T, (3,), "T"))
        object.__setattr__(self, "kc", as_array(self.kc, (5,), "kc"))
        if self.image_size is not None:
            w, h = (int(round(float(s))) for s in self.image_size)
            if w <= 0 or h <= 0:
                raise InputError(f"image_size: must be positive, got {self.image_size}")
            object.__setattr__(self, "image_size", (w, h))

    # ------------------------------------------------------------------ construction
    @classmethod
    def built(cls, K: np.ndarray, R: np.ndarray, T: np.ndarray, image_size,
              kc: np.ndarray | None = None) -> "Camera":
        """A camera from values this package computed and knows valid — float arrays, K
        with positive focal lengths and ``K[2] = (0, 0, 1)``, R a proper rotation, kc (5,)
        or None for none — without the checks of the constructor (a tenth of a millisecond,
        paid per hypothesis)."""
        camera = object.__new__(cls)
        for name, value in (("K", K), ("R", R), ("T", T),
                            ("kc", np.zeros(5) if kc is None else kc),
                            ("image_size", tuple(int(round(float(v))) for v in image_size))):
            object.__setattr__(camera, name, value)
        return camera

    @classmethod
    def from_projection(cls, P, image_size=None) -> "Camera":
        """Decompose a (3, 4) projection matrix into K, R, T (RQ decomposition, H&Z §6.2.4)."""
        P = as_array(P, (3, 4), "P")
        M = P[:, :3]
        if abs(np.linalg.det(M)) <= 1e-12 * np.abs(M).max() ** 3:  # an all-zero P too
            raise DegenerateGeometryError("P: its left 3×3 block is singular (camera at infinity)")
        if np.linalg.det(M) < 0:  # P is defined up to scale, including sign
            P = -P
            M = -M
        K, R = _rq(M)  # M = K R exactly; K[2, 2] is P's scale
        T = np.linalg.solve(K, P[:, 3])
        return cls(K=K, R=R, T=T, image_size=image_size)

    @classmethod
    def look_at(cls, centre_cm, target_cm, focal_px: float, image_size: tuple[int, int],
                roll_deg: float = 0.0, principal_point=None) -> "Camera":
        """A camera at ``centre_cm`` looking at ``target_cm``, image x roughly along +x world.

        ``roll_deg`` rotates the image about the optical axis. The principal point defaults to
        the image centre ((W - 1) / 2, (H - 1) / 2).
        """
        centre = as_array(centre_cm, (3,), "centre_cm")
        forward = as_array(target_cm, (3,), "target_cm") - centre
        if np.linalg.norm(forward) < 1e-9:
            raise DegenerateGeometryError("look_at: target equals the camera centre")
        z = forward / np.linalg.norm(forward)
        down = np.array([0.0, 0.0, 1.0])  # +z world is down
        x = np.cross(down, z)  # image right
        if np.linalg.norm(x) < 1e-9:
            raise DegenerateGeometryError("look_at: the camera looks straight up or down")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        roll = np.deg2rad(roll_deg)
        Rz = np.array([[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1]])
        R = Rz @ R
        w, h = image_size
        cx, cy = ((w - 1) / 2, (h - 1) / 2) if principal_point is None else principal_point
        K = np.array([[focal_px, 0, cx], [0, focal_px, cy], [0, 0, 1.0]])
        return cls(K=K, R=R, T=-R @ centre, image_size=image_size)

    # ------------------------------------------------------------------ derived quantities
    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix K [R | T]."""
        return self.K @ np.column_stack([self.R, self.T])

    @property
    def C(self) -> np.ndarray:
        """(3,) camera centre in world cm."""
        return -self.R.T @ self.T

    @property
    def floor_homography(self) -> np.ndarray:
        """(3, 3) court (x, y, 1) on z = 0 → image (u, v, 1), lens distortion ignored."""
        return self.P[:, [0, 1, 3]]

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.kc != 0))

    # ------------------------------------------------------------------ projection
    def world_to_image(self, points_cm) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels.

        Args:
            points_cm: (N, 3) world points in cm.
        Returns:
            ``(points_px, valid)``: (N, 2) pixels and an (N,) mask of points strictly in front
            of the camera and, with distortion, inside the radius where the polynomial lens
            model is invertible (beyond it, far points would fold back into the image).
            Invalid points have NaN pixels: use the mask.
        """
        X = as_array(points_cm, (None, 3), "points_cm")
        Xc = X @ self.R.T + self.T
        valid = Xc[:, 2] > 1e-6
        out = np.full((len(X), 2), np.nan)
        normalized = np.zeros((len(X), 2))
        normalized[valid] = Xc[valid, :2] / Xc[valid, 2:3]
        if self.has_distortion:
            r2 = np.sum(normalized ** 2, axis=1)
            k1, k2, _, _, k3 = self.kc
            # d/dr [r (1 + k1 r² + k2 r⁴ + k3 r⁶)] must stay well above 0: there the lens
            # model is monotonic and its inverse (undistortion) well conditioned
            slope = 1 + 3 * k1 * r2 + 5 * k2 * r2 ** 2 + 7 * k3 * r2 ** 3
            valid &= slope > _MIN_DISTORTION_SLOPE
        if valid.any():
            out[valid] = self._normalized_to_pixels(normalized[valid])
        return out, valid

    def court_to_image(self, points_cm) -> tuple[np.ndarray, np.ndarray]:
        """Project floor points (N, 2) in cm (z = 0); see :meth:`world_to_image`."""
        xy = as_array(points_cm, (None, 2), "points_cm")
        return self.world_to_image(np.column_stack([xy, np.zeros(len(xy))]))

    def _normalized_to_pixels(self, normalized: np.ndarray) -> np.ndarray:
        if not self.has_distortion:
            return normalized @ self.K[:2, :2].T + self.K[:2, 2]
        pts = np.column_stack([normalized, np.ones(len(normalized))])
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.kc)
        return uv.reshape(-1, 2)

    def pixels_to_rays(self, points_px) -> np.ndarray:
        """(N, 2) pixels → (N, 3) unnormalised ray directions in world coordinates."""
        uv = as_array(points_px, (None, 2), "points_px")
        if self.has_distortion:
            normalized = _undistort(uv.reshape(-1, 1, 2), self.K, self.kc).reshape(-1, 2)
        else:
            normalized = (uv - self.K[:2, 2]) @ np.linalg.inv(self.K[:2, :2]).T
        rays_cam = np.column_stack([normalized, np.ones(len(uv))])
        return rays_cam @ self.R  # Rᵀ applied to each row

    def undistort_px(self, points_px) -> np.ndarray:
        """(N, 2) pixels of this (distorted) image → the pixels the same camera without lens
        distortion would see (pinhole, same K)."""
        uv = as_array(points_px, (None, 2), "points_px")
        if not self.has_distortion or len(uv) == 0:
            return uv.copy()
        normalized = _undistort(uv.reshape(-1, 1, 2), self.K, self.kc).reshape(-1, 2)
        return normalized @ self.K[:2, :2].T + self.K[:2, 2]

    def image_to_plane(self, points_px, z_cm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Back-project pixels onto the horizontal plane ``z = z_cm``.

        Args:
            points_px: (N, 2) pixels.
            z_cm: plane height in world z (negative is above the floor).
        Returns:
            ``(points_cm, valid)``: (N, 3) world points and an (N,) mask; rays parallel to
            the plane or meeting it behind the camera (at or above the horizon) are not
            valid and have NaN coordinates.
        Raises:
            DegenerateGeometryError: the camera centre lies on the plane.
        """
        C = self.C
        if abs(C[2] - z_cm) < 1e-6:
            raise DegenerateGeometryError(f"camera centre lies on the plane z = {z_cm} cm")
        rays = self.pixels_to_rays(points_px)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z_cm - C[2]) / rays[:, 2]
        valid = np.isfinite(s) & (s > 0) & (np.abs(rays[:, 2]) > 1e-9)
        out = np.full((len(rays), 3), np.nan)
        out[valid] = C + s[valid, None] * rays[valid]
        out[valid, 2] = z_cm
        return out, valid

    def image_to_floor(self, points_px) -> tuple[np.ndarray, np.ndarray]:
        """Back-project pixels onto the floor; returns ((N, 2) court cm, (N,) valid)."""
        pts, valid = self.image_to_plane(points_px, 0.0)
        return pts[:, :2], valid

    # ------------------------------------------------------------------ image transforms
    def transformed(self, A, image_size=None) -> "Camera":
        """The camera after the image is warped by the affine pixel map ``A`` (3, 3).

        With ``cv2.warpAffine(img, A[:2], size)`` the new intrinsics are ``A K``; exact with
        distortion too, which acts before K. ``A`` may scale and translate, not rotate.
        """
        A = as_array(A, (3, 3), "A")
        if not (np.allclose(A[2], [0, 0, 1]) and abs(A[0, 1]) < 1e-12 and abs(A[1, 0]) < 1e-12
                and A[0, 0] > 0 and A[1, 1] > 0):
            raise InputError(f"A: expected a positive scale + translation, got {A.tolist()}")
        return Camera(K=A @ self.K, R=self.R, T=self.T, kc=self.kc, image_size=image_size)

    def cropped(self, x0_px: float, y0_px: float, image_size=None) -> "Camera":
        """The camera of the sub-image whose top-left pixel is (x0, y0) of this one."""
        return self.transformed(crop_scale_matrix(x0_px, y0_px, 1.0), image_size)

    def scaled(self, scale: float, image_size=None) -> "Camera":
        """The camera of this image resized by ``scale`` (``cv2.resize``'s pixel-centre model)."""
        if image_size is None and self.image_size is not None:
            image_size = (round(self.image_size[0] * scale), round(self.image_size[1] * scale))
        return self.transformed(crop_scale_matrix(0.0, 0.0, scale), image_size)

    def resized(self, image_size: tuple[int, int]) -> "Camera":
        """The camera of this image resized to ``image_size`` (W, H), per-axis scales."""
        if self.image_size is None:
            raise InputError("resized: the camera has no image_size")
        if tuple(self.image_size) == tuple(image_size):
            return self
        return self.transformed(resize_matrix(self.image_size, image_size), tuple(image_size))

    def flipped(self, court_length_cm: float, image_width: int | None = None) -> "Camera":
        """The camera that sees the mirrored image (``cv2.flip(img, 1)``) of the mirrored court.

        Mirroring both the image (u → W − 1 − u) and the court (x → L − x) keeps K positive
        and R proper: ``K' = [[fx, 0, W − 1 − cx], ...]``, ``R' = S R S``, ``T' = S (R l + T)``
        with ``S = diag(−1, 1, 1)`` and ``l = (L, 0, 0)``.
        """
        width = image_width if image_width is not None else (self.image_size or (None,))[0]
        if width is None:
            raise InputError("flipped: image_width is required when the camera has no image_size")
        S = np.diag([-1.0, 1.0, 1.0])
        K = self.K.copy()
        K[0, 2] = (width - 1) - K[0, 2]
        K[0, 1] = -K[0, 1]
        kc = self.kc.copy()
        kc[3] = -kc[3]  # tangential p2 multiplies x; mirroring x flips its sign
        T = S @ (self.R @ np.array([court_length_cm, 0.0, 0.0]) + self.T)
        return Camera(K=K, R=S @ self.R @ S, T=T, kc=kc, image_size=self.image_size)

    def without_distortion(self) -> "Camera":
        return Camera(K=self.K, R=self.R, T=self.T, image_size=self.image_size)


def _undistort(points, K, kc):
    """cv2.undistortPoints iterated to convergence (OpenCV 4 names it undistortPointsIter)."""
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(points, K, kc, None, None, _UNDISTORT_CRITERIA)
    return cv2.undistortPoints(points, K, kc, None, None, None, _UNDISTORT_CRITERIA)


def crop_scale_matrix(x0_px: float, y0_px: float, scale: float) -> np.ndarray:
    """(3, 3) pixel map of "crop at (x0, y0), then resize by ``scale``".

    Uses the pixel-centre model of ``cv2.resize``: ``u' = s (u − x0 + 0.5) − 0.5``.
    """
    offset = 0.5 * scale - 0.5
    return np.array([
        [scale, 0.0, offset - scale * x0_px],
        [0.0, scale, offset - scale * y0_px],
        [0.0, 0.0, 1.0],
    ])


def resize_matrix(from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """(3, 3) pixel map of resizing a (W, H) image to ``to_size``, per-axis scales.

    ``cv2.resize``'s pixel-centre model: ``u' = s_x (u + 0.5) − 0.5``, ``s_x = W' / W``.
    """
    sx, sy = to_size[0] / from_size[0], to_size[1] / from_size[1]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def resize_points(points_px, from_size: tuple[int, int], to_size: tuple[int, int]) -> np.ndarray:
    """(N, 2) pixels of a (W, H) image → pixels of that image resized to ``to_size``
    (:func:`resize_matrix`); NaN rows stay NaN."""
    A = resize_matrix(from_size, to_size)
    return np.asarray(points_px, float) @ A[:2, :2].T + A[:2, 2]


def _rq(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M = K R with K upper triangular (positive diagonal) and R a proper rotation."""
    _, K, R, *_ = cv2.RQDecomp3x3(M)
    signs = np.diag(np.sign(np.diag(K)))
    K, R = K @ signs, signs @ R
    if np.linalg.det(R) < 0:  # only possible when det(M) < 0, excluded by the caller
        raise DegenerateGeometryError("P: decomposes into an improper rotation")
    return K, R
